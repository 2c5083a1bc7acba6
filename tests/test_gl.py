"""The shader loader: every shader compiles under every supported set of defines."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from elasticgl.gpu import passes

from elasticgl.gpu.gl import ShaderError, load_program, preprocess, release
from elasticgl.resources import shader_dir

pytestmark = pytest.mark.gl


@pytest.mark.parametrize(("from_texture", "positions"), list(itertools.product([0, 1], [0, 1])))
def test_warp_shader_compiles_under_every_define_set(gl, from_texture, positions):
    program = load_program(
        gl.ctx,
        "fullscreen.vert",
        "warp.frag",
        {
            "MAX_CONTROLS": gl.capacity,
            "FIELD_FROM_TEXTURE": from_texture,
            "OUTPUT_POSITIONS": positions,
        },
    )
    assert "Controls" in program
    release(gl.ctx, program)


@pytest.mark.parametrize("capacity", [1, 64])
def test_field_shader_compiles(gl, capacity):
    release(
        gl.ctx, load_program(gl.ctx, "field_splat.vert", "field.frag", {"MAX_CONTROLS": capacity})
    )


#: How a shader that implements no equation says so (it only shows or copies pixels).
DISPLAY_ONLY = "(display only: no docs/method.md equation)"


def test_every_shader_starts_with_version_and_cites_an_existing_section(method_citations):
    sections, cited = method_citations
    render_passes = "".join(
        (Path(passes.__file__).parent / f"{name}.py").read_text() for name in ("warp", "detail")
    )
    paths = sorted(shader_dir().glob("*"))
    assert {"warp.frag", "controls.glsl", "imgui.frag"} <= {p.name for p in paths}
    for path in paths:
        text = path.read_text()
        if path.suffix in (".frag", ".vert"):
            assert text.startswith("#version 330 core\n"), path.name
        labels = cited(text)
        missing = [label for label in labels if label not in sections]
        assert not missing, f"{path.name} cites docs/method.md {missing}, which it does not have"
        if DISPLAY_ONLY in text:
            assert not labels, f"{path.name} is marked display only but cites {labels}"
            # a display-only shader is never part of a render: the warp and detail passes
            # do not load it
            assert f'"{path.name}"' not in render_passes, path.name
        else:
            assert labels, f"{path.name} cites no docs/method.md section and is not {DISPLAY_ONLY}"


def test_unknown_define_is_rejected(gl):
    with pytest.raises(ShaderError, match="unknown define 'MAX_CONTROL'"):
        load_program(gl.ctx, "fullscreen.vert", "field.frag", {"MAX_CONTROL": 4})


def test_includes_and_line_directives(tmp_path):
    (tmp_path / "lib.glsl").write_text("float twice(float x) { return 2.0 * x; }\n")
    (tmp_path / "main.frag").write_text('#version 330 core\n#include "lib.glsl"\nout vec4 c;\n')
    source = preprocess("main.frag", directory=tmp_path)
    assert source.files == ("main.frag", "lib.glsl")
    assert "#line 1 1" in source.text and "#line 3 0" in source.text
    assert "twice" in source.text
    assert source.explain("0:12(3): error: x") == "main.frag:12:3: error: x"


def test_missing_include_and_cycle(tmp_path):
    (tmp_path / "a.frag").write_text('#version 330 core\n#include "b.glsl"\n')
    with pytest.raises(ShaderError, match=r"b.glsl: cannot read"):
        preprocess("a.frag", directory=tmp_path)
    (tmp_path / "b.glsl").write_text('#include "a.frag"\n')
    with pytest.raises(ShaderError, match="include cycle"):
        preprocess("a.frag", directory=tmp_path)


def test_compile_error_names_file_and_line(gl, tmp_path):
    for name in ("fullscreen.vert",):
        (tmp_path / name).write_text((shader_dir() / name).read_text())
    (tmp_path / "bad.frag").write_text(
        "#version 330 core\nout vec4 c;\nvoid main() {\n  c = vec4(undefined_thing);\n}\n"
    )
    with pytest.raises(ShaderError, match=r"bad.frag.*bad.frag:4"):
        load_program(gl.ctx, "fullscreen.vert", "bad.frag", directory=tmp_path)


def test_vertex_errors_name_the_vertex_file(gl, tmp_path):
    (tmp_path / "bad.vert").write_text("#version 330 core\nvoid main() { gl_Position = nope; }\n")
    (tmp_path / "ok.frag").write_text(
        "#version 330 core\nout vec4 c;\nvoid main() { c = vec4(1); }\n"
    )
    with pytest.raises(ShaderError, match=r"^bad\.vert: .*bad\.vert:2"):
        load_program(gl.ctx, "bad.vert", "ok.frag", directory=tmp_path)


def test_nvidia_style_locations_are_explained(tmp_path):
    (tmp_path / "a.frag").write_text("#version 330 core\n")
    source = preprocess("a.frag", directory=tmp_path)
    assert source.explain("0(7) : error C1008: undefined variable") == (
        "a.frag:7: error C1008: undefined variable"
    )

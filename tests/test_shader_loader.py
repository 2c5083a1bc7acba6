"""The shader loader: every shader compiles under every supported set of defines."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from elasticgl.core.controls import NEWTON_TOLERANCE
from elasticgl.gpu.context import release
from elasticgl.gpu.shader_loader import (
    ProgramSet,
    ShaderError,
    load_program,
    preprocess,
    set_uniform,
    shader_files,
)
from elasticgl.core.mouths import MAX_MOUTHS
from elasticgl.gpu import passes
from elasticgl.gpu.passes import copy, creases, detail, detail_ratio, warp
from elasticgl.resources import shader_dir

pytestmark = pytest.mark.gl


@pytest.mark.parametrize(
    ("from_texture", "positions", "mobility", "mouth", "sheet_grid"),
    list(itertools.product([0, 1], [0, 1], [0, 1], [0, 1], [0, 1])),
)
def test_warp_shader_compiles_under_every_define_set(
    gl, from_texture, positions, mobility, mouth, sheet_grid
):
    program = load_program(
        gl.ctx,
        "fullscreen.vert",
        "warp.frag",
        {
            "MAX_CONTROLS": gl.capacity,
            "FIELD_FROM_TEXTURE": from_texture,
            "OUTPUT_POSITIONS": positions,
            "NEWTON_TOLERANCE": NEWTON_TOLERANCE,
            "MOBILITY": mobility,
            "MOUTH": mouth,
            "MAX_MOUTHS": MAX_MOUTHS if sheet_grid == 0 else 1,
            "SHEET_GRID": sheet_grid,
            "MOUTH_SIDE": 0,  # the one-sheet programs are in VARIANTS (the test below)
        },
    )
    assert "Controls" in program
    # the mouths' seams, jaws and interiors are one std140 block of MAX_MOUTHS faces
    assert ("Mouths" in program) == bool(mouth)
    release(gl.ctx, program)


@pytest.mark.parametrize("capacity", [1, 64])
def test_field_shader_compiles(gl, capacity):
    release(
        gl.ctx, load_program(gl.ctx, "field_splat.vert", "field.frag", {"MAX_CONTROLS": capacity})
    )


def _supported_programs(capacity: int) -> dict[str, tuple[str, str, dict]]:
    """Every (vertex, fragment, defines) a pass compiles, by the passes' own tables."""
    programs = {f"warp {key}": warp.variant_source(key, capacity) for key in warp.VARIANTS}
    programs |= {f"detail {key}": source for key, source in detail.VARIANTS.items()}
    programs |= {f"copy {key}": source for key, source in copy.VARIANTS.items()}
    programs |= {f"ratio {key}": source for key, source in detail_ratio.VARIANTS.items()}
    programs |= {
        f"creases {key}": creases.variant_source(key, capacity) for key in creases.VARIANTS
    }
    # the preview window's passes (apps/preview/window.py): no defines
    programs["present"] = ("fullscreen.vert", "present.frag", {})
    programs["imgui"] = ("imgui.vert", "imgui.frag", {})
    return programs


def test_every_shader_compiles_under_every_supported_define_set(gl):
    used = set()
    for label, (vertex, fragment, defines) in _supported_programs(gl.capacity).items():
        program = load_program(gl.ctx, vertex, fragment, defines)
        try:
            assert program.extra.uniforms, label  # the loader read its uniforms
        finally:
            release(gl.ctx, program)
        for stage in (vertex, fragment):
            used.update(shader_files(stage)[0])
    # a new shader file must be added to a pass's table (and so to this test)
    assert used == {path.name for path in shader_dir().iterdir()}


def requires(name: str) -> frozenset[str]:
    return shader_files(name)[1]


def test_warp_and_detail_shaders_declare_their_defines():
    assert requires("warp.frag") == {
        "MAX_CONTROLS",
        "FIELD_FROM_TEXTURE",
        "OUTPUT_POSITIONS",
        "NEWTON_TOLERANCE",
        "MOBILITY",
        "MOUTH",
        "MAX_MOUTHS",
        "SHEET_GRID",
        "MOUTH_SIDE",
    }
    assert requires("sheet_fields.frag") == {
        "MAX_CONTROLS",
        "MOUTH",
        "MAX_MOUTHS",
        "SHEET_GRID",
        "NEWTON_TOLERANCE",
    }
    assert requires("detail_blend.frag") == {"HAS_COARSER", "FINAL"}
    assert requires("field.frag") == {"MAX_CONTROLS"}
    assert requires("present.frag") == frozenset()


def test_a_missing_define_fails_before_compiling(gl):
    with pytest.raises(ShaderError, match=r"^warp\.frag: missing define 'OUTPUT_POSITIONS'"):
        load_program(
            gl.ctx,
            "fullscreen.vert",
            "warp.frag",
            {
                "MAX_CONTROLS": 4,
                "FIELD_FROM_TEXTURE": 1,
                "NEWTON_TOLERANCE": NEWTON_TOLERANCE,
                "MOBILITY": 0,
                "MOUTH": 0,
                "MAX_MOUTHS": MAX_MOUTHS,
                "MOUTH_SIDE": 0,
            },
        )
    with pytest.raises(ShaderError, match=r"missing define 'MAX_CONTROLS' \(required by controls"):
        load_program(gl.ctx, "field_splat.vert", "field.frag")
    with pytest.raises(ShaderError, match=r"^detail_blend\.frag: missing define 'HAS_COARSER'"):
        preprocess("detail_blend.frag", {"FINAL": 1})


def test_an_undeclared_name_in_an_if_is_an_error(tmp_path):
    (tmp_path / "a.frag").write_text(
        "#version 330 core\n// requires: FLAG\n#if FLAG && OTHER\n#endif\n"
    )
    with pytest.raises(ShaderError, match=r"a\.frag:3: #if uses 'OTHER'"):
        preprocess("a.frag", {"FLAG": 1}, directory=tmp_path)
    # declared in the file, or #define'd in it, or a GL_ name: fine
    (tmp_path / "b.frag").write_text(
        "#version 330 core\n// requires: FLAG, OTHER\n#define LOCAL 1\n"
        "#if FLAG && OTHER && LOCAL && defined(GL_core_profile)\n#endif\n"
    )
    source = preprocess("b.frag", {"FLAG": 1, "OTHER": 0}, directory=tmp_path)
    assert "#define FLAG 1\n#define OTHER 0\n#line 2 0" in source.text
    assert source.requires == {"FLAG", "OTHER"}


def test_set_uniform_raises_for_an_undeclared_name_and_skips_a_removed_one(gl, tmp_path):
    (tmp_path / "fullscreen.vert").write_text((shader_dir() / "fullscreen.vert").read_text())
    (tmp_path / "u.frag").write_text(
        "#version 330 core\nuniform float used;\nuniform vec2 unused, also_unused[2];\n"
        "out vec4 c;\nvoid main() { c = vec4(used); }\n"
    )
    program = load_program(gl.ctx, "fullscreen.vert", "u.frag", directory=tmp_path)
    try:
        assert program.extra.uniforms == {"used", "unused", "also_unused"}
        assert "unused" not in program  # the compiler removed it ...
        set_uniform(program, "unused", (1.0, 2.0))  # ... so setting it is skipped
        set_uniform(program, "used", 0.25)
        assert program["used"].value == 0.25
        with pytest.raises(ShaderError, match=r"u\.frag: no uniform 'usde' is declared"):
            set_uniform(program, "usde", 0.5)
    finally:
        release(gl.ctx, program)
    bare = gl.ctx.program(
        vertex_shader=preprocess("fullscreen.vert").text,
        fragment_shader="#version 330 core\nout vec4 c;\nvoid main() { c = vec4(1); }\n",
    )
    with pytest.raises(TypeError, match="load_program"):
        set_uniform(bare, "x", 1)
    release(gl.ctx, bare)


def test_program_set_reloads_all_or_none(gl, tmp_path):
    (tmp_path / "fullscreen.vert").write_text((shader_dir() / "fullscreen.vert").read_text())
    (tmp_path / "v.frag").write_text(
        "#version 330 core\n// requires: VALUE\nout vec4 c;\nvoid main() { c = vec4(VALUE); }\n"
    )
    programs = ProgramSet(
        gl.ctx,
        lambda key: ("fullscreen.vert", "v.frag", {"VALUE": key}),
        keys=[0.25],
        directory=tmp_path,
    )
    try:
        programs.vao(0.5)  # compiled on first use
        assert programs.keys() == [0.25, 0.5]
        old = programs.programs()
        (tmp_path / "v.frag").write_text("#version 330 core\nvoid main() { nope; }\n")
        with pytest.raises(ShaderError):
            programs.reload()
        assert programs.programs() == old  # the last good ones stay
        assert all(type(p.mglo).__name__ != "InvalidObject" for p in old)
        (tmp_path / "v.frag").write_text(
            "#version 330 core\n// requires: VALUE\nout vec4 c;\n"
            "void main() { c = vec4(VALUE * 2.0); }\n"
        )
        programs.reload()
        assert all(a is not b for a, b in zip(programs.programs(), old, strict=True))
        assert all(type(p.mglo).__name__ == "InvalidObject" for p in old)  # released
    finally:
        programs.release()
    assert programs.keys() == []
    programs.release()  # twice is fine


#: How a shader that implements no equation says so (it only shows or copies pixels).
DISPLAY_ONLY = "(display only: no docs/method.md equation)"


def test_every_shader_starts_with_version_and_cites_an_existing_section(method_citations):
    sections, cited = method_citations
    render_passes = "".join(
        (Path(passes.__file__).parent / f"{name}.py").read_text()
        for name in ("warp", "detail", "detail_ratio")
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


def test_the_newton_tolerance_comes_from_python_only():
    """core.controls.NEWTON_TOLERANCE is the one truth: injected, never written in GLSL."""
    source = preprocess(
        "warp.frag",
        {
            "MAX_CONTROLS": 4,
            "FIELD_FROM_TEXTURE": 1,
            "OUTPUT_POSITIONS": 0,
            "NEWTON_TOLERANCE": NEWTON_TOLERANCE,
            "MOBILITY": 0,
            "MOUTH": 0,
            "MAX_MOUTHS": MAX_MOUTHS,
            "SHEET_GRID": 0,
            "MOUTH_SIDE": 0,
        },
    )
    assert f"#define NEWTON_TOLERANCE {NEWTON_TOLERANCE!r}" in source.text
    assert "1e-3" not in (shader_dir() / "warp.frag").read_text()
    assert "1e-3" not in (shader_dir() / "mouth.glsl").read_text()

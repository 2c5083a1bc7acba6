"""The layout's import rules: every module outside the GPU and window code imports without GL."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import elasticgl

#: The GPU package and the preview's glfw shell and ImGui panel; the preview's editing model
#: (model, editor) is checked as GL-free like everything else.
GL_PACKAGES = ("elasticgl.gpu", "elasticgl.apps.preview.window", "elasticgl.apps.preview.panel")


def _library_modules() -> list[str]:
    names = []
    for info in pkgutil.walk_packages(elasticgl.__path__, "elasticgl."):
        if info.name == "elasticgl.__main__" or info.name.startswith(GL_PACKAGES):
            continue
        names.append(info.name)
    return names


def test_the_layout_has_its_subpackages():
    names = {info.name for info in pkgutil.walk_packages(elasticgl.__path__, "elasticgl.")}
    for package in ("core", "io", "face", "gpu", "apps", "apps.cli", "apps.preview"):
        assert f"elasticgl.{package}" in names


def test_non_gpu_modules_do_not_load_moderngl_or_glfw():
    modules = _library_modules()
    assert "elasticgl.core.reference" in modules and "elasticgl.animate" in modules
    assert "elasticgl.apps.preview.model" in modules and "elasticgl.apps.preview.editor" in modules
    code = (
        "import importlib, sys\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
        "loaded = sorted(m for m in ('moderngl', 'glfw', 'imgui_bundle') if m in sys.modules)\n"
        "print(','.join(loaded))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"GL modules loaded by a non-GPU module: {out.stdout}"


def test_core_imports_nothing_but_numpy():
    code = (
        "import sys\n"
        "import elasticgl.core.controls, elasticgl.core.folds, elasticgl.core.grid\n"
        "import elasticgl.core.reference\n"
        "bad = sorted(m for m in ('PIL', 'moderngl', 'elasticgl.io', 'elasticgl.face')"
        " if m in sys.modules)\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"core pulled in: {out.stdout}"

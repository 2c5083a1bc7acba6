"""Where the shaders, presets and bundled sample data live.

In an installed wheel, ``shaders/`` and ``presets/`` are copied into the package
(see ``[tool.hatch.build.targets.wheel.force-include]`` in ``pyproject.toml``); in a
source checkout they sit beside the package at the repository's top level.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent


def _find(name: str) -> Path:
    for candidate in (_PACKAGE_DIR / name, _PACKAGE_DIR.parent / name):
        if candidate.is_dir():
            return candidate
    raise RuntimeError(
        f"elasticgl is installed without its {name}/ folder (looked in {_PACKAGE_DIR} "
        f"and {_PACKAGE_DIR.parent}); reinstall it with 'pip install elasticgl'"
    )


def shader_dir() -> Path:
    """The folder holding the GLSL files."""
    return _find("shaders")


def preset_dir() -> Path:
    """The folder holding the bundled expression presets (TOML)."""
    return _find("presets")


def data_dir() -> Path:
    """The folder holding bundled sample images, their landmarks and example scenes."""
    return _PACKAGE_DIR / "data"

"""elasticgl: facial expressions by Gaussian elastic forces, rendered on the GPU.

Implements H. Merrikhi and H. Ebrahimnezhad, "Synthesis of human facial expressions based
on the distribution of elastic force applied by control points", Signal and Data
Processing, 2019, with the extensions listed in docs/method.md.

The public names below are imported on first use (PEP 562), so ``import elasticgl`` loads
neither moderngl nor the face code until something asks for them.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

__version__ = "0.1.0"

#: public name -> the module that defines it
_EXPORTS = {
    "ControlVector": "elasticgl.core.controls",
    "FoldReport": "elasticgl.core.folds",
    "find_folds": "elasticgl.core.folds",
    "UserError": "elasticgl.errors",
    "FitResult": "elasticgl.face.fit",
    "fit": "elasticgl.face.fit",
    "PlacedExpression": "elasticgl.face.presets",
    "Preset": "elasticgl.face.presets",
    "combine": "elasticgl.face.presets",
    "list_presets": "elasticgl.face.presets",
    "load_preset": "elasticgl.face.presets",
    "Renderer": "elasticgl.gpu.renderer",
}

__all__ = [
    "ControlVector",
    "FitResult",
    "FoldReport",
    "PlacedExpression",
    "Preset",
    "Renderer",
    "UserError",
    "combine",
    "find_folds",
    "fit",
    "list_presets",
    "load_preset",
]

if TYPE_CHECKING:
    from elasticgl.core.controls import ControlVector
    from elasticgl.core.folds import FoldReport, find_folds
    from elasticgl.errors import UserError
    from elasticgl.face.fit import FitResult, fit
    from elasticgl.face.presets import PlacedExpression, Preset, combine, list_presets, load_preset
    from elasticgl.gpu.renderer import Renderer


def __getattr__(name: str) -> object:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'elasticgl' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})

"""elasticgl: facial expressions by Gaussian elastic forces, rendered on the GPU.

Implements H. Merrikhi and H. Ebrahimnezhad, "Synthesis of human facial expressions based
on the distribution of elastic force applied by control points", Signal and Data
Processing, 2019, with the extensions listed in METHOD.md.
"""

from __future__ import annotations

from .controls import ControlVector, FoldReport, find_folds
from .errors import UserError
from .fit import FitResult, fit  # eager: a lazy attribute would be shadowed by the module
from .presets import PlacedExpression, Preset, combine, list_presets, load_preset

__version__ = "0.1.0"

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


def __getattr__(name: str) -> object:
    # Renderer pulls in moderngl; import it lazily so `import elasticgl` stays light.
    if name == "Renderer":
        from .renderer import Renderer

        return Renderer
    raise AttributeError(f"module 'elasticgl' has no attribute {name!r}")

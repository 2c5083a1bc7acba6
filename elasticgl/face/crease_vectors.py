"""Per-vector crease strength (issue 23; docs/method.md E7): ``creases = S`` on a vector.

The crease layer folds skin where the warp's *summed* field compresses it, so a vector's
own share of a crease is its share of the motion there. A vector's crease strength
``c_i`` (``creases = S`` on its ``[[vector]]`` table, default 1) therefore scales the
layer where that vector moves the skin:

    c(y) = sum_i c_i |d_i(y)| / sum_i |d_i(y)|       (1 where nothing moves, < 1e-3 px)

at each skin point ``y`` of the neutral image, ``d_i`` the vector's displacement. The
crease map's fold and bulge weights (``w``, ``b``) are multiplied by ``c``; with every
``c_i = 1`` the map is not touched. ``c`` is a ratio of displacements, so it does not
change when every ``d0`` is scaled by the same intensity: an animation's creases still
deepen smoothly with ``d0(t)``, by the same map.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from elasticgl.core.controls import ControlVector
from elasticgl.core.reference import displacement

#: Below this summed motion (pixels) a point takes ``c = 1`` (it does not fold anyway).
STILL = 1e-3


def vector_crease_weights(
    shape: tuple[int, int],
    vectors: Sequence[tuple[ControlVector, float]],
    *,
    where: np.ndarray | None = None,
) -> np.ndarray:
    """``c(y)`` at the pixel centres of an image of ``shape`` (see the module docstring).

    Parameters
    ----------
    shape
        (H, W) of the neutral image.
    vectors
        ``(control vector in pixels, its crease strength >= 0)`` pairs.
    where
        Optional bool (H, W): compute only there (elsewhere 1), e.g. the crease map's
        support.

    Returns
    -------
    float32 ndarray (H, W).
    """
    height, width = shape
    out = np.ones((height, width), np.float32)
    if not vectors or all(c == 1.0 for _, c in vectors):
        return out
    pick = np.ones((height, width), bool) if where is None else np.asarray(where, bool)
    rows, cols = np.nonzero(pick)
    if len(rows) == 0:
        return out
    points = np.stack([cols + 0.5, rows + 0.5], axis=-1).astype(np.float64)
    total = np.zeros(len(points))
    weighted = np.zeros(len(points))
    with np.errstate(under="ignore"):  # far from a vector its push underflows to 0
        for control, strength in vectors:
            if control.d0 == 0.0:
                continue
            size = np.hypot(*displacement(points, [control]).T)
            total += size
            weighted += float(strength) * size
    moving = total > STILL
    values = np.ones(len(points))
    values[moving] = weighted[moving] / total[moving]
    out[rows, cols] = values
    return out

"""Detail regions: feathered polygons, their masks, and the checks of detail values
(docs/method.md 4.5). NumPy only."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from elasticgl.core.grid import DETAIL_MODES, DetailMode, pixel_centres


#: Feather radius in pixels when neither the region nor ``[detail]`` gives one: wide
#: enough that no edge of the region shows in the bundled smile scene (looked at in
#: docs/images/detail_triptych.png), narrow enough to keep the detail where it is put.
DEFAULT_FEATHER = 12.0


#: Polygons with less area than this (square pixels) are degenerate.
MIN_POLYGON_AREA = 1.0


#: The strongest detail: the pass adds ``strength x`` the source's bands in place of the
#: target's; past 4x the added bands clip to black or white instead of adding folds.
MAX_DETAIL_STRENGTH = 4.0


#: Default detail mode: luminance only, so a photo of another person adds no skin colour.
DEFAULT_MODE: DetailMode = "luma"


def _points(value: Any, *, minimum: int) -> np.ndarray:
    """``value`` as a float64 (K, 2) array of finite points, K >= minimum; else ValueError."""
    if isinstance(value, np.ndarray):
        array = np.asarray(value, dtype=np.float64)
    else:
        if not isinstance(value, (list, tuple)) or not all(
            isinstance(p, (list, tuple))
            and len(p) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in p)
            for p in value
        ):
            raise ValueError(f"must be a list of [x, y] points, got {value!r}")
        array = np.array(value, dtype=np.float64).reshape(-1, 2)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"must be a list of [x, y] points, got shape {array.shape}")
    if len(array) < minimum:
        raise ValueError(f"needs at least {minimum} points, got {len(array)}")
    if not np.all(np.isfinite(array)):
        raise ValueError("must be finite numbers")
    array.setflags(write=False)
    return array


def _levels(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"must be an integer >= 1, got {value!r}")
    if value < 1:
        raise ValueError(f"must be >= 1, got {value!r}")
    return int(value)


def _first_level(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"must be an integer >= 0, got {value!r}")
    if value < 0:
        raise ValueError(f"must be >= 0, got {value!r}")
    return int(value)


def _mode(value: Any) -> str:
    if value not in DETAIL_MODES:
        raise ValueError(f"must be one of {', '.join(map(repr, DETAIL_MODES))}, got {value!r}")
    return str(value)


def _nonnegative(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"must be a number >= 0, got {value!r}")
    number = float(value)
    if not math.isfinite(number) or number < 0:
        raise ValueError(f"must be finite and >= 0, got {value!r}")
    return number


def polygon_area(polygon: np.ndarray) -> float:
    """Unsigned shoelace area of a (K, 2) polygon, square pixels."""
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


@dataclass(frozen=True, eq=False)
class Region:
    """A detail region: a polygon in target pixels with a feathered edge.

    Parameters
    ----------
    polygon
        (K, 2) vertices (x, y) in target pixel coordinates, K >= 3, not self-overlapping
        (inside is decided by the even-odd rule).
    feather
        Half-width of the soft edge in pixels: the mask is 0.5 on the polygon's outline and
        ramps smoothly to 1 at ``feather`` px inside and to 0 at ``feather`` px outside.
        0 gives a hard edge.
    """

    polygon: np.ndarray
    feather: float = DEFAULT_FEATHER

    def __post_init__(self) -> None:
        polygon = _points(self.polygon, minimum=3)
        area = polygon_area(polygon)
        if area < MIN_POLYGON_AREA:
            raise ValueError(
                f"is degenerate: area {area:.3g} px^2 (its points lie on a line or coincide)"
            )
        object.__setattr__(self, "polygon", polygon)
        object.__setattr__(self, "feather", _nonnegative(self.feather))


def _signed_distance(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Distance from ``points`` (N, 2) to the polygon's outline; positive inside (even-odd)."""
    px, py = points[:, 0], points[:, 1]
    inside = np.zeros(len(points), dtype=bool)
    distance = np.full(len(points), np.inf)
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        edge = b - a
        length2 = float(edge @ edge)
        if length2 > 0:
            t = np.clip(((px - a[0]) * edge[0] + (py - a[1]) * edge[1]) / length2, 0.0, 1.0)
        else:
            t = np.zeros(len(points))
        dx = px - (a[0] + t * edge[0])
        dy = py - (a[1] + t * edge[1])
        distance = np.minimum(distance, np.hypot(dx, dy))
        # even-odd crossing test of a ray towards +x
        straddles = (a[1] > py) != (b[1] > py)
        x_cross = a[0] + (py - a[1]) * edge[0] / np.where(straddles, edge[1], 1.0)
        inside ^= straddles & (px < x_cross)
    return np.where(inside, distance, -distance)


def rasterize_mask(shape: tuple[int, int], regions: Sequence[Region]) -> np.ndarray:
    """The detail mask of ``regions`` on an image of ``shape = (H, W)``.

    Each region is evaluated at pixel centres as ``smoothstep(-f, f, signed distance)``
    (f = its feather; a hard inside test when f = 0); overlapping regions take the maximum.

    Returns
    -------
    float32 ndarray (H, W) in [0, 1].
    """
    height, width = shape
    mask = np.zeros((height, width), dtype=np.float64)
    for region in regions:
        f = region.feather
        lo = np.floor(region.polygon.min(axis=0) - f - 1).astype(int)
        hi = np.ceil(region.polygon.max(axis=0) + f + 1).astype(int)
        x0, y0 = max(lo[0], 0), max(lo[1], 0)
        x1, y1 = min(hi[0], width), min(hi[1], height)
        if x0 >= x1 or y0 >= y1:
            continue
        centres = pixel_centres((y1 - y0, x1 - x0)) + np.array([x0, y0])
        sd = _signed_distance(centres.reshape(-1, 2), region.polygon).reshape(y1 - y0, x1 - x0)
        if f > 0:
            t = np.clip((sd + f) / (2 * f), 0.0, 1.0)
            value = t * t * (3.0 - 2.0 * t)
        else:
            value = (sd > 0).astype(np.float64)
        mask[y0:y1, x0:x1] = np.maximum(mask[y0:y1, x0:x1], value)
    return mask.astype(np.float32)


def _support_box(mask: np.ndarray, *, margin: int, grid: int = 1) -> tuple[slice, slice] | None:
    """(rows, columns) of the nonzero pixels of ``mask`` grown by ``margin``, its start on
    multiples of ``grid``, clipped to the mask; None if the mask is all 0."""
    rows = np.flatnonzero(np.any(mask > 0, axis=1))
    cols = np.flatnonzero(np.any(mask > 0, axis=0))
    if len(rows) == 0:
        return None
    height, width = mask.shape
    r0 = max(int(rows[0]) - margin, 0) // grid * grid
    c0 = max(int(cols[0]) - margin, 0) // grid * grid
    return (
        slice(r0, min(int(rows[-1]) + 1 + margin, height)),
        slice(c0, min(int(cols[-1]) + 1 + margin, width)),
    )

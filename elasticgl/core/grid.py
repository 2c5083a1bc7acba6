"""Pixel grids and pyramid shapes: the conventions the GPU passes, the reference and the
detail alignment share (docs/method.md section 2: pixel centres at (i + 0.5, j + 0.5))."""

from __future__ import annotations

from typing import Literal, TypeAlias, get_args

import numpy as np

#: How the detail pass blends: every RGB channel, or luma only (chroma kept), docs/method.md 4.5.
DetailMode: TypeAlias = Literal["rgb", "luma"]
DETAIL_MODES: tuple[DetailMode, ...] = get_args(DetailMode)


def pixel_centres(shape: tuple[int, int]) -> np.ndarray:
    """Pixel-centre positions of an image of ``shape = (H, W)``: ndarray (H, W, 2)."""
    height, width = shape
    xs = np.arange(width) + 0.5
    ys = np.arange(height) + 0.5
    return np.stack(np.meshgrid(xs, ys), axis=-1)


def inside_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """bool (...): which ``points`` (..., 2) lie inside the closed ``polygon`` (K, 2), by the
    even-odd rule (a ray towards +x crosses its outline an odd number of times)."""
    pts = np.asarray(points, dtype=np.float64)
    px, py = pts[..., 0], pts[..., 1]
    poly = np.asarray(polygon, dtype=np.float64)
    inside: np.ndarray = np.zeros(px.shape, dtype=bool)
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        straddles = (a[1] > py) != (b[1] > py)
        x_cross = a[0] + (py - a[1]) * (b[0] - a[0]) / np.where(straddles, b[1] - a[1], 1.0)
        inside ^= straddles & (px < x_cross)
    return inside


def pyramid_shapes(shape: tuple[int, int], levels: int) -> list[tuple[int, int]]:
    """(H, W) of pyramid levels 0..levels: each side halves, rounding up."""
    height, width = shape
    shapes = [(height, width)]
    for _ in range(levels):
        height, width = (height + 1) // 2, (width + 1) // 2
        shapes.append((height, width))
    return shapes


def max_levels(shape: tuple[int, int]) -> int:
    """The most detail levels an image of ``shape = (H, W)`` has.

    Every blended level ``l < levels`` must be at least 2 pixels on each side (a 1-pixel
    level has no reflect-101 border and nothing to expand into); the residual
    ``G_levels`` may be 1 pixel. That is ``ceil(log2(min(H, W)))``: 9 for 512, 6 for 37.
    """
    side = min(shape)
    levels = 0
    while side >= 2:
        levels += 1
        side = (side + 1) // 2
    return levels

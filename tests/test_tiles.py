"""Tiles within the vectors' reach (elasticgl.core.tiles, docs/method.md 4.2)."""

from __future__ import annotations

import numpy as np

from elasticgl.core import grid, reference
from elasticgl.core.controls import ControlVector
from elasticgl.core.tiles import moving_tiles, reach_margin, tile_rects


def paint(rects: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """How many rectangles cover each pixel centre."""
    count = np.zeros(shape, dtype=int)
    for x0, y0, x1, y1, _ in rects.astype(int):
        count[y0:y1, x0:x1] += 1
    return count


def test_every_pixel_the_field_reaches_is_on_a_moving_tile():
    shape = (150, 230)  # not a multiple of the tile
    controls = [
        ControlVector(40, 30, 6, 5, angle=20),
        ControlVector(200, 120, 4, 3, angle=200, sigma_q=9),  # the wider sigma counts
        ControlVector(120, 75, 30, 0.0, angle=0),  # d0 = 0 moves nothing
    ]
    mask = moving_tiles(controls, shape[1], shape[0], margin=reach_margin(None), tile=16)
    assert mask.shape == (10, 15)
    assert 0 < mask.mean() < 0.5  # a test that could fail: most tiles are copies
    rects = tile_rects(mask, shape[1], shape[0], 16)
    moving = paint(rects[rects[:, 4] == 1], shape).astype(bool)
    # the reference has no cutoff: where it moves a pixel by more than float32 noise, the
    # warp must run (beyond the cutoff it is below 3.7e-6 d0)
    d = reference.displacement(grid.pixel_centres(shape).reshape(-1, 2), controls)
    reached = (np.linalg.norm(d, axis=1) > 1e-4 * 5).reshape(shape)
    assert reached.any()
    assert moving[reached].all()
    assert not moving[np.hypot(*(grid.pixel_centres(shape) - (120, 75)).T).T < 20].all()


def test_rects_cover_the_image_once_moving_first():
    rng = np.random.default_rng(3)
    for shape in [(64, 64), (70, 101), (33, 5)]:
        mask = rng.random((-(-shape[0] // 16), -(-shape[1] // 16))) < 0.4
        rects = tile_rects(mask, shape[1], shape[0], 16)
        np.testing.assert_array_equal(paint(rects, shape), 1)
        flags = rects[:, 4]
        assert (np.diff(flags) <= 0).all()  # moving (1) first
        moving = paint(rects[flags == 1], shape).astype(bool)
        np.testing.assert_array_equal(
            moving, np.kron(mask, np.ones((16, 16), bool))[: shape[0], : shape[1]]
        )
        assert len(rects) <= mask.size


def test_the_grid_margin_grows_with_the_step():
    assert reach_margin(None) == 1.0
    assert reach_margin(4.0) > 4.0 * np.sqrt(2)

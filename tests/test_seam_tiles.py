"""Which two-sided tiles need which sheet (elasticgl.core.seam_tiles): against the NumPy
sheets' inverses, every pixel that needs the lower sheet is in a tile that solves it, a
lower-only tile is wholly the lower sheet's, and the GPU's classed render is the general
path's, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from elasticgl.core import mouth
from elasticgl.core.controls import DEFAULT_NEWTON_STEPS, ControlVector
from elasticgl.core.mouth import JawDrop, MouthInterior, MouthLayer, MouthSeam
from elasticgl.core.mouths import mouth_region
from elasticgl.core.seam_tiles import BOTH, LOWER, NONE, UPPER, seam_tile_sides

SHAPE = (224, 224)
TILE = 32


def interior() -> MouthInterior:
    """A flat dark interior over the image (its colour does not matter here)."""
    crop = np.zeros((SHAPE[0] + 2, SHAPE[1] + 2, 4), np.float32)
    crop[1:-1, 1:-1] = (0.2, 0.1, 0.1, 1.0)
    return MouthInterior((-1.0, -1.0), crop, crop, (0.3, 0.1, 0.1))


def big_drop(drop: float = 22.0) -> MouthLayer:
    """A mouth 64 px wide at (112, 92), the upper lip raised 9 px, the lower lip pulled
    down and the jaw dropping ``drop`` px (a surprise's AU27: the lower face lands far
    below its neutral place)."""
    theta = np.radians(5.0)
    seam = MouthSeam(
        centre=(112.0, 92.0),
        axis=(float(np.cos(theta)), float(np.sin(theta))),
        half=32.0,
        upper=(1.0, 0.5, -5.0, 0.0, 0.8),
        lower=(1.0, 0.5, -5.0, 0.0, 0.8),
        iod=80.0,
    )
    upper = (ControlVector(110.0, 86.0, 9.0, 9.0, angle=90.0),)
    lower = (ControlVector(114.0, 100.0, 6.0, 8.0, angle=270.0, sigma_q=14.0),)
    jaw = JawDrop((112.0, 60.0), 80.0, (114.0, 160.0), drop, max(72.0, 2.5 * drop))
    return MouthLayer(seam, upper, lower, jaw, interior())


def both() -> list[ControlVector]:
    """A cheek lifted and a mouth corner pulled out: they move both sides."""
    return [
        ControlVector(70.0, 80.0, 8.0, 10.0, angle=200.0),
        ControlVector(150.0, 84.0, 7.0, 9.0, angle=-20.0, sigma_q=12.0),
    ]


def ramp(shape: tuple[int, int] = SHAPE) -> np.ndarray:
    """A mobility falling from 1 on the left to 0.4 on the right (|grad m| < 1 / 300)."""
    xs = np.arange(shape[1]) + 0.5
    return np.tile(1.0 - 0.6 * xs / shape[1], (shape[0], 1)).astype(np.float32)


def who_needs_what(
    lay: MouthLayer, mobility: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel, from the NumPy sheets' inverses: whether the face owns ``y_U``, the
    upper and lower coverages, and ``|y_L - x|``."""
    x = mouth.pixel_centres(SHAPE).reshape(-1, 2)
    sides = {}
    for side in ("upper", "lower"):
        y = mouth.inverse_sheet(
            SHAPE, both(), lay, side, iterations=DEFAULT_NEWTON_STEPS, mobility=mobility
        ).reshape(-1, 2)
        _, jac = mouth.sheet(y, both(), lay, side, mobility=mobility)
        sides[side] = (y, mouth.coverage(y, jac, lay.seam, side))
    (yu, cu), (yl, cl) = sides["upper"], sides["lower"]
    t, _ = lay.seam.frame(yu)
    x0, y0, x1, y1 = mouth_region(lay)
    owned = (np.abs(t) < 1.0) & (yu[:, 0] >= x0) & (yu[:, 0] <= x1)
    owned &= (yu[:, 1] >= y0) & (yu[:, 1] <= y1)
    return owned, cu, cl, np.hypot(*(yl - x).T)


def classes(lay: MouthLayer, mobility: np.ndarray | None) -> np.ndarray:
    """Each pixel's tile class, (H * W,)."""
    height, width = SHAPE
    two = mouth.mouth_tiles(lay, width, height, margin=2.0, tile=TILE)
    sides, tile = seam_tile_sides(lay, both(), two, width, height, tile=TILE, mobility=mobility)
    assert tile < TILE  # split finer than the warp's tiles
    return np.kron(sides, np.ones((tile, tile), np.int8))[:height, :width].ravel()


@pytest.mark.parametrize("masked", [False, True])
def test_no_pixel_that_needs_the_lower_sheet_is_left_to_the_upper_alone(masked):
    lay = big_drop()
    mobility = ramp() if masked else None
    assert not mouth.find_side_folds(both(), lay, SHAPE, mobility=mobility).folds
    cls = classes(lay, mobility)
    owned, cu, cl, travel = who_needs_what(lay, mobility)
    needs_lower = owned & (cu < 1.0)  # where the general path solves the lower sheet
    # the case has teeth: the lower face lands far from where it was, and the classes
    # leave most of the tiles to one sheet
    assert travel[needs_lower].max() > 15.0
    assert (cls == UPPER).sum() > 2 * (cls == BOTH).sum() > 0 and (cls == LOWER).sum() > 1000
    assert np.all(cls[needs_lower] != NONE)
    assert not np.any(needs_lower & (cls == UPPER)), np.flatnonzero(needs_lower & (cls == UPPER))
    # a lower-only pixel is wholly the lower sheet's: the upper covers none of it
    lower_only = cls == LOWER
    assert np.all(owned[lower_only]) and np.all(cu[lower_only] == 0.0)
    assert np.all(cl[lower_only] == 1.0)


def test_outside_the_two_sided_tiles_nothing_is_classed():
    lay = big_drop()
    two = np.zeros((7, 7), bool)
    sides, tile = seam_tile_sides(lay, both(), two, 224, 224, tile=TILE)
    assert sides.shape == (14, 14) and tile == 16 and not sides.any()


@pytest.fixture
def warp_pass(gl):
    """The session renderer's warp pass; its classes and mobility are reset after."""
    yield gl.pipeline.warp_pass
    gl.pipeline.warp_pass.seam_sides = True
    gl.pipeline.warp_pass.set_mobility(None)


@pytest.mark.gl
@pytest.mark.parametrize("masked", [False, True])
def test_the_classed_render_is_the_general_paths_bit_for_bit(
    gl, warp_pass, rng, smooth_image, masked
):
    image = smooth_image(rng, SHAPE)
    lay = big_drop()
    mobility = ramp() if masked else None
    warp_pass.seam_sides = False
    general = gl.render(image, both(), mouth=lay, mobility=mobility)
    assert warp_pass._mouth_split[1:] == (0, 0)
    warp_pass.seam_sides = True
    classed = gl.render(image, both(), mouth=lay, mobility=mobility)
    _, upper_only, lower_only = warp_pass._mouth_split
    assert upper_only > 0 and lower_only > 0, warp_pass._mouth_split
    assert gl.pipeline.unconverged()[0] == 0
    assert np.array_equal(classed, general)
    # and both are the two-sided warp of the reference (tests/test_mouth.py's tolerance)
    ref = 255.0 * mouth.warp(image, both(), lay, mobility=mobility)
    diff = np.abs(classed.astype(np.float64) - ref).max(axis=2)
    assert diff.max() <= 0.1 * 255 + 2.0 and (diff > 2.0).mean() < 0.005, diff.max()

"""The mouth layer's side fields on their grid (elasticgl.gpu.sheet_grid): the nodes hold
the NumPy side fields, bilinear interpolation stays within the budget, the two-sided warp
that samples them matches the reference and the per-pixel sum, and a drag re-evaluates
nothing."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from elasticgl.core import mouth, reference
from elasticgl.core.controls import ControlVector
from elasticgl.core.mouth import JawDrop, MouthInterior, MouthLayer, MouthSeam
from elasticgl.gpu.sheet_grid import HEADROOM, SHEET_TOLERANCE, _with_amounts, sheet_step

SHAPE = (160, 176)


def layer(rng: np.random.Generator, *, drop: float = 7.0) -> MouthLayer:
    """tests/test_mouth.py's layer: a mouth 36 px wide at (56, 44), upper lip up, lower
    lip down, the jaw dropping ``drop`` px, a smooth random interior."""
    theta = np.radians(4.0)
    seam = MouthSeam(
        centre=(56.0, 44.0),
        axis=(float(np.cos(theta)), float(-np.sin(theta))),
        half=18.0,
        upper=(0.6, 0.3, -3.0, 0.0, 0.4),
        lower=(0.6, 0.3, -3.0, 0.0, 0.4),
        iod=48.0,
    )
    upper = (ControlVector(52.0, 38.0, 7.0, 3.0, angle=95.0),)
    lower = (ControlVector(60.0, 50.0, 8.0, 2.5, angle=265.0, sigma_q=10.0),)
    jaw = JawDrop((56.0, 18.0), 46.0, (57.0, 78.0), drop, max(24.0, 2.5 * drop))
    crops = rng.uniform(0.2, 0.8, (2, SHAPE[0] + 2, SHAPE[1] + 2, 4)).astype(np.float32)
    crops[..., :3] *= crops[..., 3:4]
    inside = MouthInterior((-1.0, -1.0), crops[0], crops[1], (0.45, 0.12, 0.1))
    return MouthLayer(seam, upper, lower, jaw if drop > 0 else None, inside)


def both() -> list[ControlVector]:
    """Vectors that move both sides: a cheek and the mouth corner."""
    return [
        ControlVector(36.0, 44.0, 9.0, 4.0, angle=140.0),
        ControlVector(80.0, 30.0, 12.0, 5.0, angle=60.0, sigma_q=8.0),
    ]


def side_fields(points: np.ndarray, lay: mouth.MouthLayer) -> np.ndarray:
    """(N, 12): d_u, J_u and delta = d_l + d_j - d_u, J_delta, as the grid's textures hold
    them: (d_u, J_u[0]), (J_u[1], delta), (J_delta[0], J_delta[1]); J[j] = dd/dx_j."""
    du = reference.displacement(points, lay.upper)
    ju = reference.jacobian(points, lay.upper)
    dl = reference.displacement(points, lay.lower)
    jl = reference.jacobian(points, lay.lower)
    if lay.jaw is not None and lay.jaw.drop > 0:
        dj, jj = mouth.jaw_field(points, lay.seam, lay.jaw)
        dl, jl = dl + dj, jl + jj
    delta, jd = dl - du, jl - ju
    return np.concatenate([du, ju[:, :, 0], ju[:, :, 1], delta, jd[:, :, 0], jd[:, :, 1]], axis=1)


def nodes(grid: tuple[float, float, float, int, int]) -> np.ndarray:
    x0, y0, step, columns, rows = grid
    xs, ys = np.meshgrid(x0 + step * np.arange(columns), y0 + step * np.arange(rows))
    return np.stack([xs.ravel(), ys.ravel()], axis=1)


def bilinear(values: np.ndarray, grid, points: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    """values (rows, columns, C) sampled at points as warp.frag's side_fields does."""
    x0, y0, step, columns, rows = grid
    node = np.clip((points - (x0, y0)) / step, 0.0, (columns - 1, rows - 1))
    base = np.minimum(np.floor(node).astype(int), (columns - 2, rows - 2))
    w = node - base
    i, j = base[:, 0], base[:, 1]
    top = values[j, i] * (1 - w[:, :1]) + values[j, i + 1] * w[:, :1]
    bottom = values[j + 1, i] * (1 - w[:, :1]) + values[j + 1, i + 1] * w[:, :1]
    return top * (1 - w[:, 1:]) + bottom * w[:, 1:]


@pytest.fixture
def grid_pass(gl):
    """The session renderer's warp pass; its side-field grid is switched back on after."""
    yield gl.pipeline.warp_pass
    gl.pipeline.warp_pass.sheet_grid = True


@pytest.mark.gl
def test_the_grid_nodes_hold_the_side_fields(gl, grid_pass, rng, smooth_image):
    lay = layer(rng)
    gl.render(smooth_image(rng, SHAPE), both(), mouth=lay, field_step="auto")
    grid = grid_pass.sheets.grid
    assert grid is not None, "the test layer's side fields are gentle enough for the grid"
    held = grid_pass.sheets.read().reshape(-1, 12)
    want = side_fields(nodes(grid), lay)
    np.testing.assert_allclose(held, want, atol=2e-5 * max(1.0, np.abs(want).max()))
    border = np.zeros((grid[4], grid[3]), bool)
    border[[0, -1], :] = border[:, [0, -1]] = True
    assert np.all(held.reshape(grid[4], grid[3], 12)[border] == 0.0)  # covers the support


@pytest.mark.parametrize("seed", range(4))
def test_bilinear_side_fields_stay_within_the_budget(seed):
    """The spacing's bound holds: the interpolated d_u and delta are within SHEET_TOLERANCE
    px of the exact ones, on random jaw drops and scaled layers."""
    rng = np.random.default_rng(seed)
    lay = layer(rng, drop=float(rng.uniform(0, 12)))
    lay = lay.scaled([1.0, 0.5, 0.75, 1.0][seed])
    step = sheet_step(lay)
    assert step is not None
    box = mouth.support_box(lay, 2.0 * step)
    assert box is not None
    columns = int(np.ceil((box[2] - box[0]) / step)) + 1
    rows = int(np.ceil((box[3] - box[1]) / step)) + 1
    grid = (box[0], box[1], step, columns, rows)
    values = side_fields(nodes(grid), lay).reshape(rows, columns, 12)
    pts = np.stack([rng.uniform(box[0], box[2], 20000), rng.uniform(box[1], box[3], 20000)], axis=1)
    got = bilinear(values, grid, pts)
    exact = side_fields(pts, lay)
    for part in (slice(0, 2), slice(6, 8)):  # d_u, delta
        error = np.linalg.norm(got[:, part] - exact[:, part], axis=1).max()
        assert error <= SHEET_TOLERANCE, error


def test_a_layer_too_sharp_for_the_grid_is_summed_per_pixel(rng):
    lay = layer(rng)
    sharp = dataclasses.replace(lay, upper=(ControlVector(52.0, 38.0, 1.2, 3.0, angle=95.0),))
    assert sheet_step(lay) is not None
    assert sheet_step(sharp) is None


@pytest.mark.gl
def test_the_grid_warp_matches_the_per_pixel_sum_and_the_reference(
    gl, grid_pass, rng, smooth_image
):
    image = smooth_image(rng, SHAPE)
    lay = layer(rng)
    grid_pass.sheet_grid = False
    summed = gl.render(image, both(), mouth=lay, field_step="auto").astype(np.float64)
    assert grid_pass.sheets.grid is None or not grid_pass.sheet_grid
    grid_pass.sheet_grid = True
    sampled = gl.render(image, both(), mouth=lay, field_step="auto").astype(np.float64)
    assert grid_pass.sheets.grid is not None
    diff = np.abs(sampled - summed).max(axis=2)
    # 0.02 px of position on an image whose gradient is below 8 levels/px: well under a
    # level, except where a pixel's coverage of the lip edge moves (up to 0.02 * 255)
    assert diff.max() <= 0.02 * 255 + 2.0, diff.max()
    assert (diff > 1.0).mean() < 0.002
    ref = 255.0 * mouth.warp(image, both(), lay)
    err = np.abs(sampled - ref).max(axis=2)
    assert err.max() <= 0.1 * 255 + 2.0 and (err > 2.0).mean() < 0.005  # test_mouth's


@pytest.mark.gl
def test_a_drag_or_an_animation_reuses_the_side_fields(gl, grid_pass, rng, smooth_image):
    image = smooth_image(rng, SHAPE)
    lay = layer(rng)
    gl.render(image, both(), mouth=lay, field_step="auto")
    count = grid_pass.sheets.evaluations
    moved = [both()[0], dataclasses.replace(both()[1], x=both()[1].x + 3.0)]
    gl.render(image, moved, mouth=lay, field_step="auto")
    assert grid_pass.sheets.evaluations == count  # the layer is the same
    # held at HEADROOM times the amounts where the grid allows it, else as they are
    headroom = HEADROOM if sheet_step(_with_amounts(lay, HEADROOM)) is not None else 1.0
    # (up to 1.3: JawDrop.scaled widens the neck beyond 24 / (2.5 * 7), another shape)
    for factor in (0.5, min(0.9 * headroom, 1.3), 0.2):  # an animation's frames: held fields
        out = gl.render(image, moved, mouth=lay.scaled(factor), field_step="auto")
        assert grid_pass.sheets.evaluations == count
        assert grid_pass.sheets.scale == pytest.approx(factor / headroom)
        np.testing.assert_allclose(
            grid_pass.sheets.read().reshape(-1, 12),
            side_fields(nodes(grid_pass.sheets.grid), lay.scaled(factor)),
            atol=2e-5 * max(1.0, 2.0 * factor * 7.0),
        )
    summed = _summed(gl, grid_pass, image, moved, lay.scaled(0.2))
    assert np.abs(out.astype(float) - summed).max() <= 0.02 * 255 + 2.0
    bigger = lay.scaled(1.2 * headroom)  # beyond the headroom: evaluated again, or summed
    gl.render(image, moved, mouth=bigger, field_step="auto")
    if sheet_step(bigger) is not None:
        assert grid_pass.sheets.evaluations == count + 1
    else:
        assert grid_pass.sheets.grid is None
        count -= 1
    other = dataclasses.replace(lay, upper=(dataclasses.replace(lay.upper[0], x=50.0),))
    gl.render(image, moved, mouth=other, field_step="auto")
    assert grid_pass.sheets.evaluations == count + 2  # another layer


def _summed(gl, grid_pass, image, controls, lay):  # type: ignore[no-untyped-def]
    """The render with the side fields summed per pixel (the grid off)."""
    grid_pass.sheet_grid = False
    try:
        return gl.render(image, controls, mouth=lay, field_step="auto").astype(float)
    finally:
        grid_pass.sheet_grid = True


def _moved(lay: MouthLayer, dx: float) -> MouthLayer:
    """``lay`` moved ``dx`` px to the right: another face's mouth beside it."""

    def move(p: tuple[float, float]) -> tuple[float, float]:
        return (p[0] + dx, p[1])

    assert lay.jaw is not None and lay.interior is not None
    return dataclasses.replace(
        lay,
        seam=dataclasses.replace(lay.seam, centre=move(lay.seam.centre)),
        upper=tuple(dataclasses.replace(c, x=c.x + dx) for c in lay.upper),
        lower=tuple(dataclasses.replace(c, x=c.x + dx) for c in lay.lower),
        jaw=dataclasses.replace(lay.jaw, origin=move(lay.jaw.origin), chin=move(lay.jaw.chin)),
        interior=dataclasses.replace(lay.interior, origin=move(lay.interior.origin)),
    )


@pytest.mark.gl
def test_one_open_mouth_samples_the_grid_and_several_sum_per_pixel(
    gl, grid_pass, rng, smooth_image
):
    """The grid holds one face's side fields: with exactly one mouth open the two-sided
    warp samples it, with two it sums each face's per pixel (docs/mouth.md); either
    matches the reference within this file's tolerances."""
    from elasticgl.core.mouths import separate, warp_faces

    height, width = SHAPE
    image = smooth_image(rng, (height, 2 * width))
    lay = layer(rng)
    faces = [lay, _moved(lay, float(width))]
    assert len(separate(faces)[0]) == 2  # both open: their regions are apart
    controls = both()
    grid_pass.sheets.forget()
    count = grid_pass.sheets.evaluations
    two = gl.render(image, controls, mouth=faces, field_step="auto").astype(np.float64)
    assert grid_pass.sheets.evaluations == count  # several faces: no grid
    one = gl.render(image, controls, mouth=faces[1], field_step="auto").astype(np.float64)
    assert grid_pass.sheets.evaluations == count + 1 and grid_pass.sheets.grid is not None
    for out, layers in ((two, faces), (one, faces[1:])):
        ref = 255.0 * warp_faces(image, controls, layers)
        err = np.abs(out - ref).max(axis=2)
        assert err.max() <= 0.1 * 255 + 2.0 and (err > 2.0).mean() < 0.005  # test_mouth's
    # the faces' own halves: the right face alone is the two faces' right half, to the
    # grid's 0.02 px (a lip edge's coverage) where the left face's vectors do not reach
    diff = np.abs(two[:, width + 40 :] - one[:, width + 40 :]).max(axis=2)
    assert diff.max() <= 0.02 * 255 + 2.0, diff.max()

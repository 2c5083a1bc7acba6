"""The crease layer (docs/method.md E7): its maths, the GPU pass against the NumPy
reference, and ``strength 0`` leaving the frame as it is."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from elasticgl.core.controls import ControlVector
from elasticgl.core.creases import CreaseShading, crease_layer, strain
from elasticgl.core.grid import pixel_centres

SHAPE = (96, 128)
LIGHT = (0.3, -0.5, float(np.sqrt(1.0 - 0.34)))


def _controls() -> list[ControlVector]:
    # two vectors whose fronts squeeze the skin between them
    return [
        ControlVector(x=60.3, y=50.2, angle=80.0, sigma=14.0, d0=9.0, sigma_q=18.0),
        ControlVector(x=75.1, y=40.7, angle=200.0, sigma=12.0, d0=7.0),
    ]


def _map(shape: tuple[int, int] = SHAPE) -> np.ndarray:
    """One crease region: a soft ellipse, its centre and a 7.3 px wavelength, folding in
    every direction but half as deep where the compression is along x, and bulging over
    its left half."""
    height, width = shape
    xy = pixel_centres(shape)
    r2 = ((xy[..., 0] - 64.0) / 40.0) ** 2 + ((xy[..., 1] - 45.0) / 30.0) ** 2
    out = np.zeros((height, width, 8), np.float32)
    out[..., 0] = np.clip(1.3 - r2, 0.0, 1.0)
    out[..., 1:3] = (64.2, 45.3)
    out[..., 3] = 1.0 / 7.3
    out[..., 4:6] = (np.pi / 2, 0.5)  # the normal along y, half selective
    # a bulge weight over the left half of the ellipse
    out[..., 6] = np.clip(1.3 - r2, 0.0, 1.0) * np.clip((70.0 - xy[..., 0]) / 20.0, 0.0, 1.0)
    out[..., 7] = r2 < 1.5  # support: a little beyond the weights (r2 < 1.3)
    return out


SHADING = CreaseShading(depth=0.6, sharpness=2.0, light=LIGHT, bulge=6.0, bulge_step=2.0)


# --------------------------------------------------------------------------- the maths


def test_strain_matches_the_svd(rng):
    forward = np.eye(2) + rng.normal(0.0, 0.3, (200, 2, 2))
    s_min, s_max, v = strain(forward)
    _, s, vt = np.linalg.svd(forward)
    np.testing.assert_allclose(s_min, s[:, 1], atol=1e-9)
    np.testing.assert_allclose(s_max, s[:, 0], atol=1e-9)
    # v is the right singular vector of s_min (up to sign): |A v| = s_min
    np.testing.assert_allclose(
        np.linalg.norm(forward @ v[..., None], axis=1)[:, 0], s_min, atol=1e-9
    )
    np.testing.assert_allclose(np.abs(np.einsum("ni,ni->n", v, vt[:, 1])), 1.0, atol=1e-7)


def test_a_uniform_squeeze_along_x_has_v_along_x():
    forward = np.array([[[0.8, 0.0], [0.0, 1.0]]])
    s_min, s_max, v = strain(forward)
    assert s_min[0] == pytest.approx(0.8) and s_max[0] == pytest.approx(1.0)
    np.testing.assert_allclose(np.abs(v[0]), [1.0, 0.0], atol=1e-12)


def test_no_compression_or_no_strength_leaves_the_frame(rng, smooth_image):
    warped = smooth_image(rng, SHAPE).astype(np.float64)
    # no vectors: nothing compresses
    np.testing.assert_array_equal(crease_layer(warped, [], _map(), SHADING), warped)
    # strength 0
    flat = crease_layer(warped, _controls(), _map(), SHADING.with_strength(0.0))
    np.testing.assert_array_equal(flat, warped)
    # an empty crease map
    np.testing.assert_array_equal(crease_layer(warped, _controls(), 0 * _map(), SHADING), warped)


def test_the_layer_grows_with_intensity_smoothly(rng):
    """No shimmer: as d0 rises the fold's change rises from 0, steadily, and the change
    between two frames is the derivative's: half the step, half the change (a flicker
    would not shrink with the step); from one frame to the next the folds keep their place
    (the same sign per pixel: they move only with the skin)."""
    grey = np.full((*SHAPE, 3), 128.0)

    def layer(s: float) -> np.ndarray:
        controls = [c.scaled(s) for c in _controls()] if s > 0 else []
        return crease_layer(grey, controls, _map(), SHADING)[..., 0] - 128.0

    def rms(a: np.ndarray) -> float:
        return float(np.sqrt(np.mean(a**2)))

    frames = [layer(s) for s in np.linspace(0.0, 1.0, 11)]
    norms = np.array([rms(f) for f in frames])
    assert norms[0] == 0.0 and np.all(np.diff(norms) > 0), norms
    for s in (0.2, 0.5, 0.8):
        full, half = rms(layer(s + 0.1) - layer(s)), rms(layer(s + 0.05) - layer(s))
        assert full == pytest.approx(2.0 * half, rel=0.25), (s, full, half)
    big = np.abs(frames[-1]) > 2.0
    same_sign = np.sign(frames[-2][big]) == np.sign(frames[-1][big])
    assert same_sign.mean() > 0.9


def test_shading_is_validated():
    with pytest.raises(ValueError, match="light"):
        CreaseShading(0.5, 1.0, (0.0, 0.0, -1.0))
    with pytest.raises(ValueError, match="depth"):
        CreaseShading(-0.5, 1.0, (0.0, 0.0, 1.0))


# --------------------------------------------------------------------------- the GPU pass


def _render(gl, image, controls, cmap, shading, field_step):
    p = gl.pipeline
    p.set_image(image)
    p.set_controls(controls)
    p.set_creases(cmap)
    p.render(field_step=field_step, creases=shading, detail=False)  # a detail another test left
    return p.read()


@pytest.mark.gl
def test_gpu_creases_match_the_reference_on_the_exact_field(gl, rng, smooth_image):
    """Tolerance 0.6 levels: the framebuffer rounds to whole levels (0.5), and float32
    against float64 in the field, the Newton step and the phase adds under 0.01 levels
    (measured 0.5000 on llvmpipe) while the layer changes pixels by up to 60 levels."""
    image = smooth_image(rng, SHAPE)
    warped = _render(gl, image, _controls(), _map(), None, None)
    out = _render(gl, image, _controls(), _map(), SHADING, None)
    reference = crease_layer(warped.astype(np.float64), _controls(), _map(), SHADING)
    assert np.abs(reference - warped).max() > 20.0  # the layer does something here
    np.testing.assert_allclose(out, reference, atol=0.6)


@pytest.mark.gl
def test_gpu_creases_on_the_field_grid_are_close(gl, rng, smooth_image):
    """On the interpolated field (4.3: d within 0.1 px, J to a few 1e-3) the skin point
    and the strain move a little, and a fold's side has slopes of several levels a pixel:
    mean error under 0.2 levels, 99.9 % of pixels within 2 levels."""
    image = smooth_image(rng, SHAPE)
    warped = _render(gl, image, _controls(), _map(), None, "auto")
    out = _render(gl, image, _controls(), _map(), SHADING, "auto")
    reference = crease_layer(warped.astype(np.float64), _controls(), _map(), SHADING)
    error = np.abs(out - reference)
    assert error.mean() < 0.2
    assert np.percentile(error, 99.9) <= 2.0


def test_profile_mean_polynomial_matches_the_bessel_function():
    """The shader's e^-K I_0(K) (Abramowitz and Stegun 9.8.1) against NumPy's I_0."""
    from elasticgl.core.creases import MAX_SHARPNESS, profile_mean

    k = np.linspace(0.0, MAX_SHARPNESS, 301)
    np.testing.assert_allclose(profile_mean(k), np.exp(-k) * np.i0(k), atol=2e-7)


def test_fold_valleys_are_never_narrower_than_the_pixel_grid_draws():
    """A fine wavelength caps the sharpness at (lambda / (2 pi AA_SIGMA))^2 (the valley's
    width in pixels stays AA_SIGMA), and a wavelength under MIN_WAVELENGTH px draws nothing."""
    from elasticgl.core.creases import AA_SIGMA, MIN_WAVELENGTH, fold_ratio

    phase = np.linspace(-0.5, 0.5, 201)
    depth_a = np.full_like(phase, 0.05)
    along = np.full_like(phase, 0.4)
    wide = dataclasses.replace(SHADING, sharpness=3.0)
    wavelength = 9.0  # (9 / (2 pi 0.9))^2 = 2.53 < 3: capped; over 2 MIN_WAVELENGTH
    capped = (wavelength / (2.0 * np.pi * AA_SIGMA)) ** 2
    got = fold_ratio(depth_a, phase, along, wide, np.full_like(phase, 1.0 / wavelength))
    want = fold_ratio(
        depth_a,
        phase,
        along,
        dataclasses.replace(SHADING, sharpness=capped),
        np.full_like(phase, 1.0 / 100.0),
    )
    np.testing.assert_allclose(got, want, atol=1e-6)
    tiny = fold_ratio(depth_a, phase, along, wide, np.full_like(phase, 1.0 / MIN_WAVELENGTH))
    np.testing.assert_array_equal(tiny, 1.0)


def test_a_side_light_cannot_engrave_a_fold():
    """However deep the fold and low the light, its shading stays within the soft bounds:
    darker by at most SHADE_LIMIT and SLOPE_LIMIT, brighter by at most their crest terms."""
    from elasticgl.core.creases import SHADE_LIMIT, SLOPE_LIMIT, fold_ratio

    low = (0.9, 0.0, float(np.sqrt(1.0 - 0.81)))
    shading = CreaseShading(depth=3.0, sharpness=2.0, light=low)
    phase = np.linspace(-0.5, 0.5, 401)
    ratio = fold_ratio(
        np.full_like(phase, 2.0),
        phase,
        np.full_like(phase, 0.9),
        shading,
        np.full_like(phase, 1.0 / 20.0),
    )
    assert ratio.min() >= (1.0 - SHADE_LIMIT) * (1.0 - SLOPE_LIMIT) - 1e-12
    assert ratio.max() <= (1.0 + SHADE_LIMIT) * (1.0 + SLOPE_LIMIT) + 1e-12
    assert ratio.min() < 0.7  # it still folds


def test_the_shade_is_warmer_in_coloured_skin_and_grey_stays_grey():
    from elasticgl.core.creases import tinted

    rgb = np.array([[120.0, 120.0, 120.0], [200.0, 120.0, 90.0]])
    factors = tinted(rgb, np.array([0.8, 0.8]))
    np.testing.assert_allclose(factors[0], 0.8)  # grey: one factor
    assert factors[1, 0] > factors[1, 1] > factors[1, 2]  # skin: red darkens least
    np.testing.assert_allclose(factors[1, 1], 0.8)


def test_a_frontally_lit_bulge_still_shades():
    """The curvature term: with the light straight on (no Lambert slope term to first
    order) a gathering bulge still lightens its top or darkens its base."""
    from elasticgl.core.creases import CURVATURE

    warped = np.full((*SHAPE, 3), 128.0)
    front = dataclasses.replace(SHADING, light=(0.0, 0.0, 1.0))
    no_folds = _map()
    no_folds[..., 0] = 0.0
    flat = crease_layer(warped, _controls(), no_folds, dataclasses.replace(front, bulge=0.0))
    np.testing.assert_array_equal(flat, warped)
    out = crease_layer(warped, _controls(), no_folds, front)
    assert np.abs(out - warped).max() > 1.0
    assert CURVATURE > 0.0


def test_a_selective_bulge_gathers_only_along_the_face_axis():
    """b < 0: the bulge's change is scaled by 1 - q + q (v . x_f)^2, so the changes with
    the axis along x and along y add up to between one and two times the plain bulge's,
    and differ from each other."""
    warped = np.full((*SHAPE, 3), 128.0)
    plain = _map()
    plain[..., 0] = 0.0  # bulges only
    selective = plain.copy()
    selective[..., 6] *= -1.0
    pos = crease_layer(warped, _controls(), plain, SHADING) - warped
    along_x = crease_layer(warped, _controls(), selective, SHADING) - warped
    along_y = (
        crease_layer(warped, _controls(), selective, dataclasses.replace(SHADING, axis=(0.0, 1.0)))
        - warped
    )
    seen = np.abs(pos) > 0.5
    assert seen.sum() > 50
    both = (along_x + along_y)[seen] / pos[seen]
    assert both.min() >= 1.0 - 1e-6 and both.max() <= 2.0 + 1e-6
    assert np.abs(along_x - along_y).max() > 0.5


@pytest.mark.gl
@pytest.mark.parametrize("field_step", [None, "auto"])
def test_strength_zero_renders_bit_identical(gl, rng, smooth_image, field_step):
    image = smooth_image(rng, SHAPE)
    p = gl.pipeline
    p.set_creases(None)
    plain = _render(gl, image, _controls(), None, None, field_step)
    zero = _render(gl, image, _controls(), _map(), SHADING.with_strength(0.0), field_step)
    none = _render(gl, image, _controls(), _map(), None, field_step)
    np.testing.assert_array_equal(zero, plain)
    np.testing.assert_array_equal(none, plain)
    p.set_creases(None)


# --------------------------------------------------------------------------- the face's map


def _hopper():
    from elasticgl.face.landmarks import bundled_faces, load_landmarks
    from elasticgl.io.images import read_image

    image_path, landmarks_path = bundled_faces()["hopper"]
    return read_image(image_path), load_landmarks(landmarks_path)


def test_crease_map_sits_on_the_face_regions():
    from elasticgl.face.creases import crease_map, fold_modulation, placed_regions
    from elasticgl.face.frame import canonical_to_image

    image, points = _hopper()
    cmap = crease_map(points, image.shape[:2])
    modulation = fold_modulation(points, image.shape[:2])
    assert 0.35 <= modulation.min() and modulation.max() <= 1.1
    assert modulation.std() > 0.05  # it does modulate
    cmap[..., 0] /= modulation
    frame = canonical_to_image(points)
    iod = frame.s

    def at(canonical):
        x, y = frame.apply(np.array([canonical]))[0]
        return cmap[int(y), int(x)]

    # between the brows, on the forehead and the nose bridge: folded; the eye, the cheek's
    # middle and the image corner: not
    for place in [(0.0, -0.6), (0.0, 0.16)]:
        assert at(place)[0] > 0.5, place
    for place in [(-0.5, 0.0), (-0.45, 0.45)]:
        assert at(place)[0] == 0.0, place
    assert cmap[0, 0, 0] == 0.0
    # inside a region the centre and wavelength are the region's own
    forehead = at((0.0, -0.6))
    assert forehead[3] == pytest.approx(1.0 / (0.13 * iod), rel=1e-5)
    assert len(placed_regions()) > 9  # mirrored twins added


def test_skin_likelihood_drops_the_hat_and_keeps_the_cheek():
    from elasticgl.face.creases import skin_likelihood
    from elasticgl.face.frame import canonical_to_image

    image, points = _hopper()
    skin = skin_likelihood(image, points)
    frame = canonical_to_image(points)
    cheek = frame.apply(np.array([[-0.45, 0.5]]))[0].astype(int)
    hat = frame.apply(np.array([[0.0, -1.2]]))[0].astype(int)
    assert skin[cheek[1], cheek[0]] > 0.9
    assert skin[hat[1], hat[0]] < 0.1


def test_light_is_estimated_from_the_face():
    """A face lit from the image's left (brighter left, darker right) gives l_x < 0."""
    from elasticgl.face.creases import (
        DEPTH,
        DEPTH_GAIN,
        MIN_SHARPNESS,
        crease_shading,
        estimate_light,
    )

    _, points = _hopper()
    height, width = 600, 512
    xs = np.arange(width)[None, :] + 0.5
    ramp = 200.0 - 0.25 * xs  # brighter to the left
    flat = np.clip(np.repeat(ramp, height, axis=0), 0, 255)
    image = np.repeat(flat[..., None], 3, axis=2).astype(np.uint8)
    lx, ly, lz = estimate_light(image, points)
    assert lx < -0.05 and abs(ly) < 0.2 * abs(lx) and lz > 0.5
    even = np.full((height, width, 3), 150, np.uint8)
    np.testing.assert_allclose(estimate_light(even, points), (0.0, 0.0, 1.0), atol=1e-9)
    # a flat, textureless face folds at the softest sharpness and depth
    shading = crease_shading(even, points)
    assert shading.sharpness == MIN_SHARPNESS and shading.depth == pytest.approx(
        DEPTH_GAIN[0] * DEPTH
    )


@pytest.mark.parametrize("name", ["hopper", "astronaut"])
def test_disgust_shortens_the_nose_along_its_length(name):
    """Issue 23: disgust's nose wrinkles come from its own strain. Its warp (AU9's nose
    vectors) shortens the bridge and the nose's sides along the nose: the 90th percentile
    of the compression ``1 - s_min`` is at least 0.18 on both (it was 0.09-0.14, against
    0.2-0.6 under anger), compressed along the bridge's fold normal, and nowhere folded."""
    from elasticgl.core.creases import warp_field
    from elasticgl.face.creases import CREASE_REGIONS, crease_map
    from elasticgl.face.landmarks import bundled_faces, load_landmarks
    from elasticgl.face.presets import load_preset
    from elasticgl.io.images import read_image

    image_path, landmarks_path = bundled_faces()[name]
    shape = read_image(image_path).shape[:2]
    points = load_landmarks(landmarks_path)
    placed = load_preset("disgust").place(points, use_detail=False)
    for label in ("nose bridge", "nose side"):
        regions = [r for r in CREASE_REGIONS if r.label == label]
        cmap = crease_map(points, shape, regions=regions)
        ys, xs = np.nonzero(cmap[..., 0] >= 0.5)
        _, jac = warp_field(np.stack([xs + 0.5, ys + 0.5], 1), placed.controls, None)
        s_min, _, v = strain(np.eye(2) + jac)
        compression = 1.0 - s_min
        assert np.percentile(compression, 90) >= 0.18, label
        assert s_min.min() > 0.3, label  # shortened, not folded over
        if label == "nose bridge":
            theta = cmap[ys, xs, 4]
            along = np.abs(v[:, 0] * np.cos(theta) + v[:, 1] * np.sin(theta))
            assert np.median(along[compression > 0.1]) >= 0.85


@pytest.mark.gl
def test_gpu_creases_match_the_reference_on_a_face(gl):
    """The bundled face, its own crease map and shading and the disgust preset: the tiles the
    pass draws miss no pixel the reference changes (same 0.6-level tolerance as above)."""
    from elasticgl.face.creases import crease_map, crease_shading
    from elasticgl.face.presets import load_preset

    image, points = _hopper()
    controls = load_preset("disgust").place(points, use_detail=False).controls
    cmap = crease_map(points, image.shape[:2], image=image)
    shading = crease_shading(image, points)
    warped = _render(gl, image, controls, cmap, None, None)
    out = _render(gl, image, controls, cmap, shading, None)
    reference = crease_layer(warped.astype(np.float64), controls, cmap, shading)
    assert np.abs(reference - warped).max() > 10.0
    np.testing.assert_allclose(out, reference, atol=0.6)
    gl.pipeline.set_creases(None)


def test_bulges_shade_where_skin_gathers_and_only_there(rng, smooth_image):
    """The bulge term changes the left half (bulge weight) and nothing on the right, and
    vanishes with B = 0."""
    warped = smooth_image(rng, SHAPE).astype(np.float64)
    flat = crease_layer(warped, _controls(), _map(), dataclasses.replace(SHADING, bulge=0.0))
    full = crease_layer(warped, _controls(), _map(), SHADING)
    change = np.abs(full - flat).max(axis=2)
    xs = pixel_centres(SHAPE)[..., 0]
    assert change[xs < 60].max() > 2.0
    assert change[xs > 71].max() == 0.0


@pytest.mark.gl
@pytest.mark.parametrize("field_step", [None, "auto"])
def test_gpu_creases_follow_the_protect_masks_field(gl, rng, smooth_image, field_step):
    """With a mobility field the warp moves skin by m d: the crease pass takes that field's
    strain (m J + d grad m^T), as the reference does; a mask that holds all skin still
    leaves no crease."""
    image = smooth_image(rng, SHAPE)
    xs = pixel_centres(SHAPE)[..., 0]
    mobility = np.clip((xs - 40.0) / 50.0, 0.0, 1.0).astype(np.float32)  # a ramp
    p = gl.pipeline
    try:
        p.warp_pass.set_mobility(mobility)
        warped = _render(gl, image, _controls(), _map(), None, field_step)
        out = _render(gl, image, _controls(), _map(), SHADING, field_step)
        reference = crease_layer(
            warped.astype(np.float64), _controls(), _map(), SHADING, mobility=mobility
        )
        error = np.abs(out - reference)
        if field_step is None:
            assert error.max() <= 0.6
        else:  # as the grid test above
            assert error.mean() < 0.2 and np.percentile(error, 99.9) <= 2.0
        p.warp_pass.set_mobility(np.zeros(SHAPE, np.float32))
        still = _render(gl, image, _controls(), _map(), None, field_step)
        np.testing.assert_array_equal(
            _render(gl, image, _controls(), _map(), SHADING, field_step), still
        )
    finally:
        p.warp_pass.set_mobility(None)
        p.set_creases(None)


def _all_corner_tiles(table, controls, tile):
    """crease_tiles as first written: the force sum at every tile corner of the image."""
    from elasticgl.core.reference import displacement
    from elasticgl.gpu.passes.creases import TILE_MARGIN

    height, width = table.shape[0] - 1, table.shape[1] - 1
    rows, columns = -(-height // tile), -(-width // tile)
    xs = np.minimum(np.arange(columns + 1) * tile, width).astype(np.float64)
    ys = np.minimum(np.arange(rows + 1) * tile, height).astype(np.float64)
    corners = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    skin = (corners - displacement(corners, controls)).reshape(rows + 1, columns + 1, 2)
    quads = np.stack([skin[:-1, :-1], skin[:-1, 1:], skin[1:, :-1], skin[1:, 1:]])
    low = np.floor(quads.min(axis=0) - TILE_MARGIN).astype(np.int64)
    high = np.ceil(quads.max(axis=0) + TILE_MARGIN).astype(np.int64)
    x0, x1 = np.clip(low[..., 0], 0, width), np.clip(high[..., 0], 0, width)
    y0, y1 = np.clip(low[..., 1], 0, height), np.clip(high[..., 1], 0, height)
    return (table[y1, x1] - table[y0, x1] - table[y1, x0] + table[y0, x0]) > 0


@pytest.mark.parametrize("seed", range(6))
def test_crease_tiles_near_the_support_only_are_the_tiles_of_every_corner(seed):
    """The crease pass's tiles, found from the corners within reach of the support's box,
    are those the force sum at every corner of the image finds."""
    from elasticgl.gpu.passes.creases import crease_tiles, summed_area

    rng = np.random.default_rng(seed)
    height, width = 150, 230
    support = np.zeros((height, width), bool)
    if seed:  # seed 0: an empty support
        top, left = rng.integers(0, height - 20), rng.integers(0, width - 30)
        support[top : top + rng.integers(5, 40), left : left + rng.integers(5, 60)] = True
    controls = [
        ControlVector(
            rng.uniform(0, width),
            rng.uniform(0, height),
            rng.uniform(6, 20),
            rng.uniform(3, 30),
            angle=rng.uniform(0, 360),
        )
        for _ in range(rng.integers(1, 6))
    ]
    table = summed_area(support)
    got = crease_tiles(table, controls, tile=16)
    assert np.array_equal(got, _all_corner_tiles(table, controls, 16))
    assert got.any() == bool(seed)


@pytest.mark.gl
@pytest.mark.parametrize("field_step", [None, "auto"])
def test_tiles_clear_of_the_bulges_shade_as_the_bulge_program_does(
    gl, rng, smooth_image, field_step
):
    """The tiles whose skin points meet no bulge weight run the program without the
    bulges: the same pixels, bit for bit, as every tile by the program with them."""
    image = smooth_image(rng, SHAPE)
    _render(gl, image, _controls(), _map(), SHADING, field_step)  # makes the crease pass
    crease = gl.pipeline.crease_pass
    assert crease is not None
    try:
        crease.bulge_tiles = False
        every = _render(gl, image, _controls(), _map(), SHADING, field_step)
        assert crease._bulging_vertices == crease._vertex_count
        crease.bulge_tiles = True
        split = _render(gl, image, _controls(), _map(), SHADING, field_step)
        assert 0 < crease._bulging_vertices < crease._vertex_count  # both programs drew
        assert np.array_equal(split, every)
        # no bulge asked for: no tile takes the bulge program
        _render(gl, image, _controls(), _map(), dataclasses.replace(SHADING, bulge=0.0), None)
        assert crease._bulging_vertices == 0
    finally:
        crease.bulge_tiles = True

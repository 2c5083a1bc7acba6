"""The GPU detail pass against the NumPy reference, level by level and end to end.

Tolerances, measured on llvmpipe (Mesa 22.3, LLVM 15) with the default RGBA16F levels and
reasoned:
- levels in [0, 1] units (255 = 1): a float16 store rounds to 11 significant bits, so a
  value in [0.5, 1) is off by up to 2^-12 = 2.4e-4 after one store; a level is 1-6 stores
  (reduce chain, band, blend) deep. Measured max 0.23/255 (3 levels) to 0.40/255 (6
  levels); we assert 1/255 = 3.9e-3.
- end to end, GPU uint8 against the float64 reference before rounding: 0.5 for the 8-bit
  output plus the float16 error carried down by the collapse. Measured max 0.64 levels
  (|gpu - round(ref)| <= 1 on 1-4 % of pixels); we assert 1.0 level, and a mean under
  0.3. With RGBA32F levels (dtype="f4") the output equals round(reference) except at
  exact rounding ties (measured: max 0.5 + 1e-5).
- luma mode: the shader projects each change onto (Y, Y, Y) exactly, so chroma moves only
  by the output's 8-bit rounding: |dCb| <= (0.886 + 0.299 + 0.587) * 0.5 / 1.772 = 0.5 and
  |dCr| <= (0.701 + 0.587 + 0.114) * 0.5 / 1.402 = 0.5 levels. We assert 0.5 + 1e-6.
"""

from __future__ import annotations

import numpy as np
import pytest

from elasticgl.core import reference as ref
from elasticgl.core.controls import ControlVector
from elasticgl.gpu.gl import load_program, release
from elasticgl.io.images import read_image
from elasticgl.gpu.passes import DetailPass
from elasticgl.gpu.passes.detail import working_boxes
from elasticgl.gpu.pipeline import Pipeline
from elasticgl.resources import data_dir
from elasticgl.io.scene import load_scene
from elasticgl.face.detail import scene_detail

pytestmark = pytest.mark.gl

LEVEL_TOL = 1.0 / 255.0
OUTPUT_TOL = 1.0


def _images(rng: np.random.Generator, shape: tuple[int, int], lo: int = 0, hi: int = 256):
    target = rng.integers(lo, hi, (*shape, 3)).astype(np.uint8)
    source = rng.integers(lo, hi, (*shape, 3)).astype(np.uint8)
    mask = rng.uniform(0.0, 1.0, shape).astype(np.float32)
    return target, source, mask


def test_renderer_is_a_real_gl_context(gl):
    assert gl.gl_renderer  # e.g. "llvmpipe (LLVM 15.0.6, 256 bits) / 4.5 (Core Profile) ..."


@pytest.mark.parametrize(("coarser", "final"), [(0, 0), (0, 1), (1, 0), (1, 1)])
def test_detail_shaders_compile_under_every_define_set(gl, coarser, final):
    defines = {"HAS_COARSER": coarser, "FINAL": final}
    programs = [
        load_program(gl.ctx, "fullscreen.vert", "detail_blend.frag", defines),
        load_program(gl.ctx, "fullscreen.vert", "pyramid_reduce.frag"),
        load_program(gl.ctx, "fullscreen.vert", "pyramid_expand.frag"),
    ]
    assert ("detail_coarser" in programs[0]) == bool(coarser)
    release(gl.ctx, *programs)


def test_levels_match_the_reference(gl, rng):
    """Each cached and per-frame level: L_l(S), m_l, G_l(T) and the carried change D_l."""
    shape, levels, first, strength = (37, 53), 4, 1, 0.8
    target, source, mask = _images(rng, shape)
    gl.transfer_detail(target, source, mask, levels=levels, strength=strength, first_level=first)
    dp = gl.pipeline.detail_pass
    t, s, m = target / 255.0, source / 255.0, mask.astype(np.float64)
    bands_t, bands_s = ref.laplacian_pyramid(t, levels), ref.laplacian_pyramid(s, levels)
    gauss_t, gauss_m = ref.gaussian_pyramid(t, levels), ref.gaussian_pyramid(m, levels)
    # D_l = strength m_l (L_l(S) - L_l(T)) [l >= first] + expand(D_{l+1}), D_levels = 0
    carried = np.zeros_like(gauss_t[levels])
    want_d = {}
    for l in reversed(range(levels)):
        carried = ref.expand(carried, shape=gauss_t[l].shape[:2])
        if l >= first:
            carried = carried + strength * gauss_m[l][..., None] * (bands_s[l] - bands_t[l])
        want_d[l] = carried
    for l in range(levels):
        np.testing.assert_allclose(
            dp.read_level("source_band", l)[..., :3], bands_s[l], atol=LEVEL_TOL
        )
        np.testing.assert_allclose(dp.read_level("mask", l)[..., 0], gauss_m[l], atol=LEVEL_TOL)
        np.testing.assert_allclose(
            dp.read_level("target", l + 1)[..., :3], gauss_t[l + 1], atol=LEVEL_TOL
        )
        if l >= 1:
            np.testing.assert_allclose(
                dp.read_level("detail", l)[..., :3], want_d[l], atol=LEVEL_TOL
            )
    # and the rearranged collapse T + D_0 is the reference's blend-then-collapse
    want = ref.transfer_detail(
        target, source, mask, levels=levels, strength=strength, first_level=first
    )
    np.testing.assert_allclose(np.clip(255 * (t + want_d[0]), 0, 255), want, atol=1e-9)


@pytest.mark.parametrize(
    ("shape", "levels", "mode", "first"),
    [
        ((37, 53), 1, "rgb", 0),  # the paper's step
        ((37, 53), 3, "rgb", 0),
        ((37, 53), 6, "luma", 0),  # as deep as 37 rows allow: 37 19 10 5 3 2 | 1
        ((53, 37), 3, "luma", 1),
        ((64, 48), 4, "rgb", 2),
        ((2, 3), 1, "rgb", 0),
        ((17, 5), 3, "luma", 0),
    ],
)
def test_end_to_end_matches_the_reference(gl, rng, shape, levels, mode, first):
    target, source, mask = _images(rng, shape)
    got = gl.transfer_detail(
        target, source, mask, levels=levels, mode=mode, strength=0.8, first_level=first
    )
    want = ref.transfer_detail(
        target, source, mask, levels=levels, mode=mode, strength=0.8, first_level=first
    )
    assert got.dtype == np.uint8 and got.shape == (*shape, 3)
    err = np.abs(got - want)
    assert err.max() <= OUTPUT_TOL and err.mean() < 0.3, (err.max(), err.mean())


@pytest.mark.parametrize("levels", [1, 2, 4])
def test_small_masks_blend_inside_their_box_only(gl, rng, levels):
    """The pass computes only near the mask; the result is the full computation's."""
    target, source, _ = _images(rng, (96, 128))
    mask = np.zeros((96, 128), np.float32)
    mask[8:20, 100:118] = rng.uniform(0.2, 1.0, (12, 18))  # near the top and right edges
    got = gl.transfer_detail(target, source, mask, levels=levels, mode="luma")
    want = ref.transfer_detail(target, source, mask, levels=levels, mode="luma")
    err = np.abs(got - want)
    assert err.max() <= OUTPUT_TOL and err.mean() < 0.3, (err.max(), err.mean())
    x, y, w, h = working_boxes(mask, levels)[0][0]
    assert w * h < 96 * 128  # the box is smaller than the frame
    outside = np.ones((96, 128), bool)
    outside[y : y + h, x : x + w] = False
    np.testing.assert_array_equal(got[outside], target[outside])


@pytest.mark.parametrize("levels", [1, 3, 5])
def test_working_box_holds_the_whole_support_of_the_change(levels):
    # one pixel of mask: the reference's change spreads as far as the pyramid carries it
    mask = np.zeros((150, 160))
    mask[70, 81] = 1.0
    target = np.full((150, 160, 3), 128.0)
    source = np.full((150, 160, 3), 128.0)
    source[::2, ::3] = 228.0  # detail at every level, no clipping
    change = ref.transfer_detail(target, source, mask, levels=levels) - target
    x, y, w, h = working_boxes(mask.astype(np.float32), levels)[0][0]
    assert np.abs(change).max() > 1.0
    support_rows, support_cols = np.nonzero(np.abs(change).max(axis=2) > 1e-12)
    assert y <= support_rows.min() and support_rows.max() < y + h
    assert x <= support_cols.min() and support_cols.max() < x + w


def test_float32_levels_round_like_the_reference(gl, rng):
    target, source, mask = _images(rng, (37, 53))
    want = np.round(ref.transfer_detail(target, source, mask, levels=3, strength=0.8))
    dp = DetailPass(gl.ctx, dtype="f4")
    try:
        dp.set_source(source, mask, levels=3)
        image = gl.ctx.texture((53, 37), 3, target, alignment=1)
        out = gl.ctx.texture((53, 37), 4)
        fbo = gl.ctx.framebuffer(color_attachments=[out])
        dp.render(image, fbo, strength=0.8)
        got = np.frombuffer(fbo.read(components=3, alignment=1), np.uint8).reshape(37, 53, 3)
        release(gl.ctx, fbo, out, image)
    finally:
        dp.release()
    assert np.abs(got - want).max() <= 1  # 1 only at float32 rounding ties
    assert (got != want).mean() < 1e-3


def test_strength_zero_and_empty_mask_return_the_target_exactly(gl, rng):
    target, source, mask = _images(rng, (37, 53))
    out = gl.transfer_detail(target, source, mask, levels=3, strength=0.0)
    np.testing.assert_array_equal(out, target)
    out = gl.transfer_detail(target, source, np.zeros_like(mask), levels=4, mode="luma")
    np.testing.assert_array_equal(out, target)


def test_levels_one_changes_only_the_finest_band_inside_the_mask(gl, rng):
    target, source, _ = _images(rng, (40, 48), 40, 216)
    mask = np.zeros((40, 48), np.float32)
    mask[12:28, 14:34] = 1.0
    mask[10:12, 14:34] = 0.5
    out = gl.transfer_detail(target, source, mask, levels=1)
    # outside the mask not one value moves (the pass adds exactly 0 there)
    np.testing.assert_array_equal(out[mask == 0], target[mask == 0])
    # inside, the change is the masked difference of the finest bands, m_0 (L_0(S) - L_0(T)):
    # the coarser levels of the blended pyramid are the target's (see also the note in
    # tests/test_reference_detail.py on why G_1 of the result itself is not the target's)
    band = ref.laplacian_pyramid(source, 1)[0] - ref.laplacian_pyramid(target, 1)[0]
    change = out.astype(np.float64) - target
    np.testing.assert_allclose(change, mask[..., None] * band, atol=OUTPUT_TOL)
    # the GPU's own G_1(T), where it is computed, is the reference's
    dp = gl.pipeline.detail_pass
    inside = dp.target_box(1)
    gl_target_g1 = dp.read_level("target", 1)[..., :3]
    np.testing.assert_allclose(
        gl_target_g1[inside], ref.reduce(target / 255.0)[inside], atol=LEVEL_TOL
    )


def test_luma_mode_leaves_chroma_unchanged(gl, rng):
    target, source, mask = _images(rng, (37, 53), 70, 186)
    source = np.ascontiguousarray(source[..., ::-1])  # another "skin tone"
    out = gl.transfer_detail(target, source, mask, levels=3, mode="luma")
    chroma_out = ref.rgb_to_ycbcr(out.astype(np.float64))[..., 1:]
    chroma_in = ref.rgb_to_ycbcr(target.astype(np.float64))[..., 1:]
    unclipped = np.all((out > 0) & (out < 255), axis=2)  # clipping does move chroma
    assert unclipped.mean() > 0.95
    assert np.abs(chroma_out - chroma_in)[unclipped].max() <= 0.5 + 1e-6
    assert np.abs(out.astype(int) - target).max() > 20  # luma did change


# --------------------------------------------------------------------------- the face pair


@pytest.fixture(scope="module")
def face_pair():
    scene = load_scene(data_dir() / "hopper_smile_detail.toml")
    image = read_image(data_dir() / "hopper.jpg")
    spec = scene_detail(scene)
    aligned, mask = spec.prepare(image.shape[:2])  # the aligned photo itself (no gain)
    return scene, spec, image, aligned, mask


@pytest.mark.parametrize(("levels", "first", "mode"), [(1, 0, "rgb"), (5, 2, "luma")])
def test_face_pair_matches_the_reference(gl, face_pair, levels, first, mode):
    _, _, image, aligned, mask = face_pair
    got = gl.transfer_detail(image, aligned, mask, levels=levels, first_level=first, mode=mode)
    want = ref.transfer_detail(image, aligned, mask, levels=levels, first_level=first, mode=mode)
    err = np.abs(got - want)
    assert err.max() <= OUTPUT_TOL and err.mean() < 0.3, (err.max(), err.mean())
    assert np.abs(got.astype(int) - image).max() > 10  # the detail did something


def test_render_is_warp_then_detail_and_caches_the_source_pyramids(gl, face_pair):
    scene, spec, image, _, _ = face_pair
    aligned, mask = spec.prepare(image.shape[:2], target=image)  # what render() prepares
    warped = gl.warp(image, scene.controls)
    uploads = gl.pipeline.detail_uploads
    first = gl.render(image, scene.controls, detail=spec)
    assert gl.pipeline.detail_uploads == uploads + 1
    # the same as the two passes one after the other
    alone = gl.transfer_detail(
        warped, aligned, mask, levels=spec.levels, mode=spec.mode, first_level=spec.first_level
    )
    np.testing.assert_array_equal(first, alone)
    again = gl.render(image, scene.controls, detail=spec)  # transfer_detail() replaced it
    np.testing.assert_array_equal(again, first)
    uploads = gl.pipeline.detail_uploads
    builds = gl.pipeline.detail_pass.builds
    np.testing.assert_array_equal(gl.render(image, scene.controls, detail=spec), first)
    assert gl.pipeline.detail_uploads == uploads  # cached: same spec, same image size
    half = gl.render(image, scene.controls, detail=spec, intensity=0.5)
    stronger = gl.render(image, scene.controls, detail=spec.with_strength(0.0))
    # with_strength() shares the preparation: the strength is the blend weight alone
    assert gl.pipeline.detail_uploads == uploads
    assert gl.pipeline.detail_pass.builds == builds
    np.testing.assert_array_equal(stronger, warped)  # strength 0: the warp alone
    assert not np.array_equal(half, first)
    # warp() and render(detail=None) never apply a detail that is still set
    np.testing.assert_array_equal(gl.warp(image, scene.controls), warped)
    np.testing.assert_array_equal(gl.render(image, scene.controls), warped)


def test_rgba_images_keep_their_alpha(gl, rng):
    target, source, mask = _images(rng, (20, 24))
    alpha = rng.integers(0, 256, (20, 24, 1)).astype(np.uint8)
    rgba = np.concatenate([target, alpha], axis=2)
    controls = [ControlVector(12.0, 10.0, 6.0, 2.0, angle=30.0)]
    gl.pipeline.set_image(rgba)
    gl.pipeline.set_detail(source, mask, levels=2)
    gl.pipeline.set_controls(controls)
    gl.pipeline.render()
    out = gl.pipeline.read()
    gl.pipeline.set_detail(None, None)
    assert out.shape == (20, 24, 4)
    np.testing.assert_array_equal(out[..., 3:], gl.warp(rgba, controls)[..., 3:])


def test_bad_inputs_raise(gl, rng):
    target, source, mask = _images(rng, (20, 24))
    with pytest.raises(ValueError, match=r"levels must be 1\.\.5"):
        gl.transfer_detail(target, source, mask, levels=6)
    with pytest.raises(ValueError, match="mask"):
        gl.transfer_detail(target, source, mask[:, :-1])
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        gl.transfer_detail(target, source, mask + 1.0)
    with pytest.raises(ValueError, match="mode"):
        gl.transfer_detail(target, source, mask, mode="lab")
    with pytest.raises(ValueError, match="first_level"):
        gl.transfer_detail(target, source, mask, levels=2, first_level=2)
    gl.pipeline.set_image(np.zeros((10, 12, 3), np.uint8))
    gl.pipeline.set_detail(source, mask, levels=1)  # 24x20 source for a 12x10 image
    with pytest.raises(ValueError, match="align it to the image"):
        gl.pipeline.render()
    gl.pipeline.set_detail(None, None)
    assert not gl.pipeline.has_detail


def test_pipeline_release_releases_the_detail_pass(gl, rng):
    target, source, mask = _images(rng, (20, 24))
    pipeline = Pipeline(gl.ctx)
    pipeline.set_image(target)
    pipeline.set_detail(source, mask, levels=3)
    pipeline.render()
    dp = pipeline.detail_pass
    textures = [*dp._source_bands, *dp._mask_levels, *(t for t, _ in dp._target_levels)]
    programs = dp.programs.programs()
    pipeline.release()
    assert pipeline.detail_pass is None
    for obj in (*textures, *programs):
        assert type(obj.mglo).__name__ == "InvalidObject"


def test_reload_shaders_keeps_the_result(gl, rng):
    target, source, mask = _images(rng, (20, 24))
    before = gl.transfer_detail(target, source, mask, levels=2)
    programs = gl.pipeline.detail_pass.programs
    old = {k: programs.program(k) for k in programs.keys()}
    gl.pipeline.reload_shaders()
    assert all(programs.program(k) is not old[k] for k in old)
    gl.pipeline.render(warp=False)
    np.testing.assert_array_equal(gl.pipeline.read(), before)


def _moved_reference(target, source, mask, levels, strength, motion):
    """The blend of a cached detail seen through ``motion`` (DetailPass.render's), in
    NumPy: at each level the source's band and the mask's level sampled bilinearly
    (reference.bilinear_sample; the mask 0 beyond them) where the motion takes the target
    level's texels (texel i of level l is the point 2^l i + 0.5 of level 0), blended into
    the target's band, then collapsed."""
    t, s = target / 255.0, source / 255.0
    bands_t, bands_s = ref.laplacian_pyramid(t, levels), ref.laplacian_pyramid(s, levels)
    gauss_m = ref.gaussian_pyramid(mask.astype(np.float64), levels)
    a, b, c, d, e, f = motion
    blended = []
    for l in range(levels):
        height, width = bands_t[l].shape[:2]
        cols, rows = np.meshgrid(np.arange(width), np.arange(height))
        x, y = 2**l * cols + 0.5, 2**l * rows + 0.5
        jx = (a * x + b * y + c - 0.5) / 2**l  # the source level's texel (centres at j)
        jy = (d * x + e * y + f - 0.5) / 2**l
        hs, ws = bands_s[l].shape[:2]
        inside = (jx >= -0.5) & (jx <= ws - 0.5) & (jy >= -0.5) & (jy <= hs - 0.5)
        at = np.stack([jx + 0.5, jy + 0.5], axis=-1)
        band = ref.bilinear_sample(bands_s[l], at)
        m = ref.bilinear_sample(gauss_m[l][..., None], at)[..., 0] * inside
        blended.append(bands_t[l] + strength * m[..., None] * (band - bands_t[l]))
    blended.append(bands_t[levels])
    return np.clip(ref.collapse(blended) * 255.0, 0.0, 255.0)


def _render_moved(gl, target, source, mask, levels, strength, motion):
    dp = DetailPass(gl.ctx)
    height, width = target.shape[:2]
    image = gl.ctx.texture((width, height), 3, np.ascontiguousarray(target), alignment=1)
    out = gl.ctx.texture((width, height), 3)
    fbo = gl.ctx.framebuffer(color_attachments=[out])
    try:
        dp.set_source(source, mask, levels=levels)
        dp.render(image, fbo, strength=strength, motion=motion)
        data = fbo.read(components=3, alignment=1)
        builds = dp.builds
    finally:
        release(gl.ctx, fbo, out, image)
        dp.release()
    assert builds == 1
    return np.frombuffer(data, np.uint8).reshape(height, width, 3)


@pytest.mark.parametrize(
    "motion",
    [
        (1.0, 0.0, 0.0, 0.0, 1.0, 0.0),  # the same pixels, as an explicit map
        (1.0, 0.0, 3.25, 0.0, 1.0, -1.5),  # a shift, the target larger than the source
        # a turn of 6 degrees and a zoom of 1.08 about the middle, a shift: part of the
        # target lands beyond the source
        (
            np.cos(0.105) / 1.08,
            np.sin(0.105) / 1.08,
            -2.0,
            -np.sin(0.105) / 1.08,
            np.cos(0.105) / 1.08,
            5.0,
        ),
    ],
)
def test_a_moved_detail_matches_its_reference(gl, rng, motion):
    """A cached detail seen through an affine map (a video shot's layer moved with the
    head: no upload and no pyramid build per frame) against the NumPy statement of the
    same. Smooth images (bilinear sampling of noise bands would test llvmpipe's filter
    weights, not the map): measured max 0.57 level, mean 0.18 (three seeds: the 8-bit
    output's rounding and the float16 levels); the tolerance is the unmoved pass's, 1
    level. A map the pass ignored or transposed misses by tens of levels."""

    def smooth(image: np.ndarray) -> np.ndarray:  # the pyramid's own blur, a level down
        return ref.expand(ref.reduce(image), image.shape[:2])

    levels, strength = 3, 0.9
    shape, source_shape = (44, 56), (40, 50)
    target = smooth(rng.uniform(0, 255, (*shape, 3))).astype(np.uint8)
    source = smooth(rng.uniform(0, 255, (*source_shape, 3))).astype(np.uint8)
    mask = np.zeros(source_shape, np.float32)
    mask[8:30, 10:40] = 1.0
    mask = np.clip(smooth(mask), 0.0, 1.0).astype(np.float32)
    if motion[2] == 0.0 and motion[5] == 0.0:  # the identity needs equal sizes
        target = target[: source_shape[0], : source_shape[1]].copy()
    got = _render_moved(gl, target, source, mask, levels, strength, motion).astype(float)
    want = _moved_reference(target, source, mask, levels, strength, motion)
    err = np.abs(got - want)
    assert err.max() <= OUTPUT_TOL and err.mean() < 0.3, (err.max(), err.mean())
    assert np.abs(got - target).max() > 20  # the detail is there
    if motion[2] == 0.0 and motion[5] == 0.0:  # the same as the unmoved pass, bit for bit
        unmoved = _render_moved(gl, target, source, mask, levels, strength, None)
        np.testing.assert_array_equal(got, unmoved)

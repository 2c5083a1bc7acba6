"""The ratio-image detail (docs/method.md E8): the log ratio, the GPU pass against its
NumPy reference, and the pipeline's switch between the two detail passes.

Tolerance of the GPU pass, measured on llvmpipe and reasoned: the shader computes
``t exp(s m q)`` in float32 (relative error of ``exp`` and the products about 1e-6, so
under 3e-4 levels at 255) and the RGBA8 output rounds to the nearest level (0.5). We
assert 0.5 + 1e-3 levels against the float64 reference clipped to [0, 255]; measured max
0.49998 on the hopper render of happy.
"""

from __future__ import annotations

import numpy as np
import pytest

from elasticgl.core.detail import PreparedDetail
from elasticgl.core.detail_ratio import apply_ratio
from elasticgl.face.detail_ratio import RATIO_LIMIT, log_ratio
from elasticgl.gpu.pipeline import Pipeline

OUTPUT_TOL = 0.5 + 1e-3


def _case(rng: np.random.Generator, shape: tuple[int, int] = (53, 70)):
    image = rng.integers(20, 236, (*shape, 4)).astype(np.uint8)
    ratio = rng.uniform(-0.39, 0.19, shape).astype(np.float32)
    mask = rng.uniform(0.0, 1.0, shape).astype(np.float32)
    mask[:, :9] = 0.0  # a margin the pass must leave as it is
    mask[40:, :] = 0.0
    return image, ratio, mask


@pytest.mark.gl
@pytest.mark.parametrize("strength", [0.37, 1.0, 1.6])
def test_the_gpu_ratio_pass_matches_the_numpy_reference(gl, strength):
    rng = np.random.default_rng(7)
    image, ratio, mask = _case(rng)
    pipeline = Pipeline(gl.ctx)
    try:
        pipeline.set_image(image)
        pipeline.set_ratio_detail(ratio, mask, strength=strength)
        pipeline.render(warp=False)
        out = pipeline.read()
    finally:
        pipeline.release()
    expected = np.clip(apply_ratio(image, ratio, mask, strength=strength), 0, 255)
    err = np.abs(out.astype(np.float64) - expected)
    assert err.max() <= OUTPUT_TOL
    assert np.array_equal(out[..., 3], image[..., 3])  # alpha kept
    assert np.array_equal(out[:, :9], image[:, :9])  # m = 0: the frame exactly
    assert np.array_equal(out[40:], image[40:])
    changed = np.abs(out[:40, 9:, :3].astype(int) - image[:40, 9:, :3]).mean()
    assert changed > 2.0  # the pass did something


@pytest.mark.gl
def test_strength_zero_gives_the_frame_bit_for_bit(gl):
    image, ratio, mask = _case(np.random.default_rng(3))
    pipeline = Pipeline(gl.ctx)
    try:
        pipeline.set_image(image)
        pipeline.set_ratio_detail(ratio, mask, strength=0.0)
        pipeline.render(warp=False)
        assert np.array_equal(pipeline.read(), image)
    finally:
        pipeline.release()


@pytest.mark.gl
def test_use_detail_switches_between_the_band_and_the_ratio_pass(gl):
    rng = np.random.default_rng(11)
    image, ratio, mask = _case(rng)
    rgb = np.ascontiguousarray(image[..., :3])
    as_ratio = PreparedDetail(rgb, mask, transfer="ratio", ratio=ratio)
    as_bands = PreparedDetail(rng.integers(0, 256, rgb.shape).astype(np.uint8), mask)
    pipeline = Pipeline(gl.ctx)
    try:
        out_ratio = pipeline.render_frame(image, [], detail=as_ratio, detail_strength=1.0)
        first = pipeline.read()
        assert pipeline.detail_transfer == "ratio" and pipeline.has_detail
        pipeline.render_frame(image, [], detail=as_bands, detail_strength=1.0)
        assert pipeline.detail_transfer == "bands" and not pipeline.ratio_pass.has_source
        assert not np.array_equal(pipeline.read(), first)
        uploads = pipeline.detail_uploads
        out_ratio = pipeline.render_frame(image, [], detail=as_ratio, detail_strength=1.0)
        assert pipeline.detail_uploads == uploads + 1  # a new one is uploaded ...
        assert np.array_equal(pipeline.read(), first)
        pipeline.render_frame(image, [], detail=as_ratio, detail_strength=1.0)
        assert pipeline.detail_uploads == uploads + 1  # ... the one held is not
        assert out_ratio is pipeline.output
    finally:
        pipeline.release()


def _face(shape: tuple[int, int] = (96, 96)) -> np.ndarray:
    rng = np.random.default_rng(5)
    skin = 150.0 + rng.normal(0.0, 3.0, shape)
    return np.repeat(skin[..., None], 3, axis=2)


def test_identical_photos_give_no_ratio():
    face = _face()
    assert np.abs(log_ratio(face, face, iod=40.0)).max() < 1e-12


def test_a_fold_is_kept_and_a_change_of_light_is_dropped():
    neutral = _face()
    cols = np.mgrid[0:96, 0:96][1]
    light = 1.0 + 0.4 * cols / 95.0  # the expressive photo is lit more from one side
    fold = 1.0 - 0.3 * np.exp(-0.5 * ((cols - 48.0) / 1.5) ** 2)  # a thin dark line
    expressive = neutral * (light * fold)[..., None]
    q = log_ratio(expressive, neutral, iod=40.0)
    inner = (slice(20, 76), slice(20, 76))
    on_fold = q[inner][:, 28]  # column 48
    assert on_fold.max() < -0.1  # the fold darkens (ln 0.7 = -0.36 before smoothing)
    assert on_fold.min() > -RATIO_LIMIT[0]
    away = q[inner][:, np.r_[0:15, 42:56]]  # columns 20-34 and 62-75, off the fold
    assert np.abs(away).max() < 0.03  # the slow light is gone
    only_light = log_ratio(neutral * light[..., None], neutral, iod=40.0)
    assert np.abs(only_light[inner]).max() < 0.01


def test_the_ratio_is_limited_more_where_it_lightens():
    neutral = _face()
    cols = np.mgrid[0:96, 0:96][1]
    spot = 1.0 + 3.0 * np.exp(-0.5 * ((cols - 48.0) / 1.5) ** 2)
    q = log_ratio(neutral * spot[..., None], neutral, iod=40.0)
    assert q.max() <= RATIO_LIMIT[1] and q.max() > 0.9 * RATIO_LIMIT[1]
    q = log_ratio(neutral / spot[..., None], neutral, iod=40.0)
    assert -RATIO_LIMIT[0] <= q.min() < -1.5 * RATIO_LIMIT[1]  # darkens further


def test_prepared_detail_checks_its_ratio():
    rgb = np.zeros((4, 5, 3), np.uint8)
    mask = np.zeros((4, 5), np.float32)
    with pytest.raises(ValueError, match="transfer 'ratio', and only then"):
        PreparedDetail(rgb, mask, transfer="ratio")
    with pytest.raises(ValueError, match="transfer 'ratio', and only then"):
        PreparedDetail(rgb, mask, ratio=mask)
    with pytest.raises(ValueError, match="shape"):
        PreparedDetail(rgb, mask, transfer="ratio", ratio=np.zeros((5, 4), np.float32))
    with pytest.raises(ValueError, match="transfer must be one of"):
        PreparedDetail(rgb, mask, transfer="blend")  # type: ignore[arg-type]
    held = PreparedDetail(rgb, mask, transfer="ratio", ratio=mask)
    assert not held.ratio.flags.writeable

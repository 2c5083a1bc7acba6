"""The NumPy reference of the Laplacian-pyramid detail transfer (docs/method.md 1.5, E5)."""

from __future__ import annotations

import numpy as np
import pytest

from elasticgl.core import grid
from elasticgl.core import reference as ref

SHAPES = [(37, 53), (32, 48), (5, 7), (2, 3)]


def _reduce_1d_by_hand(a: np.ndarray) -> np.ndarray:
    """Reduce written out with explicit reflect-101 (``dcb|abcd|cba``) padding."""
    padded = np.concatenate([a[2:0:-1], a, a[-2:-4:-1]]) if len(a) > 2 else None
    if padded is None:  # n == 2: a b | a b a b
        padded = np.array([a[0], a[1], a[0], a[1], a[0], a[1]])[: len(a) + 4]
    blurred = np.convolve(padded, ref.BINOMIAL_5, mode="valid")
    return blurred[::2]


@pytest.mark.parametrize("n", [2, 3, 7, 8, 37])
def test_reduce_matches_explicit_padding(rng, n):
    a = rng.uniform(0, 255, n)
    got = ref.reduce(np.tile(a, (3, 1)))[0]  # rows are equal, so the row reduce is a no-op
    np.testing.assert_allclose(got, _reduce_1d_by_hand(a), atol=1e-12)
    assert len(got) == (n + 1) // 2


def test_reduce_matches_opencv_pyrdown(rng):
    cv2 = pytest.importorskip("cv2")  # the optional bench extra; BORDER_REFLECT_101 default
    for shape in SHAPES[:3]:
        x = rng.uniform(0, 255, shape)
        np.testing.assert_allclose(ref.reduce(x), cv2.pyrDown(x), atol=1e-9)


@pytest.mark.parametrize("shape", SHAPES)
def test_expand_keeps_constants_and_reduce_keeps_constants(shape):
    coarse_shape = grid.pyramid_shapes(shape, 1)[1]
    np.testing.assert_allclose(ref.expand(np.full(coarse_shape, 7.0), shape), 7.0, atol=1e-12)
    np.testing.assert_allclose(ref.reduce(np.full(shape, 7.0)), 7.0, atol=1e-12)


def test_expand_interpolates_at_odd_pixels_and_smooths_at_even():
    coarse = np.array([[0.0, 8.0, 16.0, 8.0]])
    fine = ref.expand(np.repeat(coarse, 2, axis=0), (3, 8))[0]
    # odd pixels: mean of the two neighbours; even: (c[j-1] + 6 c[j] + c[j+1]) / 8
    np.testing.assert_allclose(fine[1::2], [4.0, 12.0, 12.0, 8.0])
    # reflect-101 at the fine size: pixel -2 is pixel 2 (c[1]), pixel 8 is pixel 6 (c[3])
    np.testing.assert_allclose(fine[0::2], [(8 + 0 + 8) / 8, (0 + 48 + 16) / 8, 14.0, 9.0])


@pytest.mark.parametrize("shape", SHAPES)
def test_pyramid_shapes_halve_rounding_up(shape):
    levels = grid.max_levels(shape)
    pyramid = ref.laplacian_pyramid(np.zeros((*shape, 3)), levels)
    assert [p.shape[:2] for p in pyramid] == grid.pyramid_shapes(shape, levels)
    assert min(pyramid[levels - 1].shape[:2]) >= 2  # every blended level has a border


def test_max_levels():
    assert grid.max_levels((512, 512)) == 9
    assert grid.max_levels((37, 53)) == 6  # 37 19 10 5 3 2 | 1
    assert grid.max_levels((1, 100)) == 0


@pytest.mark.parametrize("levels", [1, 3, 6])
def test_collapse_inverts_laplacian_pyramid(rng, levels):
    x = rng.uniform(0, 255, (37, 53, 3))
    np.testing.assert_allclose(ref.collapse(ref.laplacian_pyramid(x, levels)), x, atol=1e-10)


def _pair(rng, shape=(37, 53)):
    # values kept away from 0 and 255 so clipping never hides a difference
    target = rng.uniform(60, 195, (*shape, 3))
    source = rng.uniform(60, 195, (*shape, 3))
    mask = rng.uniform(0, 1, shape)
    return target, source, mask


def test_strength_zero_and_empty_mask_return_the_target(rng):
    target, source, mask = _pair(rng)
    for out in (
        ref.transfer_detail(target, source, mask, levels=3, strength=0.0),
        ref.transfer_detail(target, source, np.zeros_like(mask), levels=3),
    ):
        np.testing.assert_allclose(out, target, atol=1e-10)


def test_full_mask_replaces_the_finest_bands(rng):
    target, source, _ = _pair(rng)
    out = ref.transfer_detail(target, source, np.ones(target.shape[:2]), levels=2)
    # the blended pyramid is [L_0(S), L_1(S), G_2(T)], so the result differs from the
    # source only by the expanded difference of the residuals
    g_s, g_t = ref.gaussian_pyramid(source, 2)[2], ref.gaussian_pyramid(target, 2)[2]
    zero = [np.zeros_like(source), np.zeros(grid.pyramid_shapes(source.shape[:2], 1)[1] + (3,))]
    np.testing.assert_allclose(out - source, ref.collapse([*zero, g_t - g_s]), atol=1e-10)


def test_levels_one_changes_only_the_finest_band_inside_the_mask(rng):
    target, source, _ = _pair(rng, (40, 48))
    mask = np.zeros((40, 48))
    mask[14:26, 16:32] = 1.0
    out = ref.transfer_detail(target, source, mask, levels=1, strength=0.8)
    # The blended pyramid is [L_0', G_1(target)]: its coarse level is the target's, so the
    # whole change is the masked finest-band difference, m_0 * s * (L_0(S) - L_0(T)) ...
    band_t = ref.laplacian_pyramid(target, 1)[0]
    band_s = ref.laplacian_pyramid(source, 1)[0]
    np.testing.assert_allclose(out - target, 0.8 * mask[..., None] * (band_s - band_t), atol=1e-10)
    # ... which is zero wherever the mask is (m_0 is the mask itself at level 0).
    np.testing.assert_allclose(out[mask == 0], target[mask == 0], atol=1e-10)
    # Note: G_1 of the *result* is not exactly G_1 of the target: Burt-Adelson bands overlap
    # (reduce(L_0) = G_1 - reduce(expand(G_1)) != 0), so a finest-band change leaks into
    # reduce() of the result. What is exact is the blended pyramid, checked above.
    leak = np.abs(ref.reduce(out - target)).mean()
    assert leak < 0.25 * np.abs(out - target).mean()


def test_luma_mode_keeps_chroma(rng):
    target, source, mask = _pair(rng)
    out = ref.transfer_detail(target, source, mask, levels=2, mode="luma", strength=0.7)
    np.testing.assert_allclose(
        ref.rgb_to_ycbcr(out)[..., 1:], ref.rgb_to_ycbcr(target)[..., 1:], atol=1e-9
    )
    rgb = ref.transfer_detail(target, source, mask, levels=2, mode="rgb", strength=0.7)
    # luma of the luma-mode result equals the luma of the RGB-mode result (linearity)
    np.testing.assert_allclose(out @ ref.LUMA_WEIGHTS, rgb @ ref.LUMA_WEIGHTS, atol=1e-9)


def test_ycbcr_round_trip(rng):
    rgb = rng.uniform(0, 255, (10, 3))
    np.testing.assert_allclose(ref.ycbcr_to_rgb(ref.rgb_to_ycbcr(rgb)), rgb, atol=1e-10)
    np.testing.assert_allclose(ref.rgb_to_ycbcr(np.full(3, 100.0)), [100.0, 0.0, 0.0], atol=1e-12)


def test_transfer_detail_rejects_bad_arguments(rng):
    target, source, mask = _pair(rng)
    with pytest.raises(ValueError, match=r"levels must be 1\.\.6"):
        ref.transfer_detail(target, source, mask, levels=7)
    with pytest.raises(ValueError, match="mode"):
        ref.transfer_detail(target, source, mask, mode="lab")
    with pytest.raises(ValueError, match="mask"):
        ref.transfer_detail(target, source, mask[:-1])


def test_first_level_keeps_the_targets_finest_bands(rng):
    target, source, mask = _pair(rng)
    out = ref.transfer_detail(target, source, mask, levels=3, first_level=1, strength=0.6)
    bands_t, bands_s = ref.laplacian_pyramid(target, 3), ref.laplacian_pyramid(source, 3)
    weights = ref.gaussian_pyramid(mask, 2)
    blended = list(bands_t)
    for l in (1, 2):
        blended[l] = bands_t[l] + 0.6 * weights[l][..., None] * (bands_s[l] - bands_t[l])
    np.testing.assert_allclose(out, ref.collapse(blended), atol=1e-10)
    full = ref.transfer_detail(target, source, mask, levels=3, strength=0.6)
    assert np.abs(out - full).max() > 1.0  # level 0 made a difference
    with pytest.raises(ValueError, match="first_level"):
        ref.transfer_detail(target, source, mask, levels=2, first_level=2)

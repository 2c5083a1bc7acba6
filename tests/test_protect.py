"""The protect mask (elasticgl.face.protect, docs/method.md 4.12): the mobility field, the
GPU warp by ``m d`` against the NumPy reference pixel by pixel, exactness, fold check."""

from __future__ import annotations

import numpy as np
import pytest

from elasticgl.core import grid, reference
from elasticgl.core.controls import ControlVector
from elasticgl.face.protect import face_mobility, face_outline, mask_mobility, smooth


def random_mobility(seed: int, shape: tuple[int, int], width: float = 12.0) -> np.ndarray:
    """A smooth mobility with still patches (0), free ones (1) and slopes between."""
    rng = np.random.default_rng(seed)
    blocks = rng.uniform(0, 1, (shape[0] // 8 + 1, shape[1] // 8 + 1)) > 0.5
    coarse = np.kron(blocks, np.ones((8, 8)))[: shape[0], : shape[1]]
    return smooth(coarse.astype(float), width).astype(np.float32)


def scene(rng: np.random.Generator, shape: tuple[int, int], count: int = 4) -> list[ControlVector]:
    """Gentle random vectors (d0 up to half sigma: fold-free with a 12 px slope)."""
    height, width = shape
    out = []
    for _ in range(count):
        sigma = rng.uniform(6, 14)
        out.append(
            ControlVector(
                rng.uniform(0, width),
                rng.uniform(0, height),
                sigma,
                rng.uniform(0.2, 0.5) * sigma,
                angle=rng.uniform(0, 360),
            )
        )
    return out


@pytest.fixture
def masked(gl):
    """The session renderer; its warp pass's mobility is cleared afterwards."""
    yield gl
    gl.pipeline.warp_pass.set_mobility(None)


# --------------------------------------------------------------------------- the field


def test_smoothing_keeps_the_inside_exactly_one_and_is_compact():
    step = np.zeros((40, 60))
    step[:, 30:] = 1.0
    out = smooth(step, 12.0)
    assert np.all(out[:, 36:] == 1.0) and np.all(out[:, :24] == 0.0)  # support 12 px
    assert np.all(np.diff(out, axis=1) >= 0)  # monotone
    assert np.abs(np.diff(out, axis=1)).max() <= 1 / 4 + 1e-12  # slope <= 3 / width


def test_mask_mobility_white_keeps_still():
    mask = np.zeros((30, 40, 3), np.uint8)
    mask[:, :10] = 255  # white: keep still
    m = mask_mobility(mask, (30, 40), width=6.0)
    assert m.dtype == np.float32 and np.all(m[:, :7] == 0.0) and np.all(m[:, 13:] == 1.0)
    from elasticgl.errors import UserError

    with pytest.raises(UserError, match="the protect mask is 40x30, the photo 50x30"):
        mask_mobility(mask, (30, 50), width=6.0)


def test_face_mobility_is_one_inside_the_face_and_zero_far_outside():
    from PIL import Image, ImageDraw

    from elasticgl.face.landmarks import sample_landmarks

    points = sample_landmarks("hopper")
    m = face_mobility([points], (600, 512))
    outline = face_outline(points)
    canvas = Image.new("L", (512, 600), 0)
    ImageDraw.Draw(canvas).polygon([tuple(p) for p in outline], fill=1)
    inside = np.asarray(canvas, bool)
    assert np.all(m[inside] == 1.0)  # the face moves as before
    top = outline[:, 1].min()
    assert top < points[17:27, 1].min() - 20  # the forehead is inside
    assert np.all(m[: max(0, int(top) - 80)] == 0.0)  # well above the hairline: still
    assert np.all(m[:, :20] == 0.0) and np.all(m[:, -20:] == 0.0)  # the background


# --------------------------------------------------------------------------- GPU = reference


@pytest.mark.gl
@pytest.mark.parametrize("seed", range(3))
def test_gpu_inverse_with_mobility_matches_the_reference(masked, seed):
    rng = np.random.default_rng(300 + seed)
    shape = (48, 64)
    mobility = random_mobility(seed, shape)
    controls = scene(rng, shape)
    positions = masked.inverse_map(
        shape, controls, field_step="exact", iterations=8, mobility=mobility
    )
    expected = reference.inverse_map(shape, controls, mobility=mobility)
    # float32 shader against float64: the same 0.01 px as the warp without a mask
    np.testing.assert_allclose(positions[..., :2], expected, atol=0.01)
    x = grid.pixel_centres(shape)
    still = mobility == 0.0
    assert still.any() and np.abs(positions[..., :2][still] - x[still]).max() < 1e-4
    # the field grid (auto): the inverse of the interpolated field, as without a mask
    coarse = masked.inverse_map(shape, controls, mobility=mobility)
    np.testing.assert_allclose(coarse[..., :2], expected, atol=0.1)
    assert coarse[..., 2].max() < 0.05  # the shader's own residual


@pytest.mark.gl
@pytest.mark.parametrize("seed", range(2))
def test_gpu_warp_with_mobility_matches_the_reference(masked, seed, smooth_image):
    rng = np.random.default_rng(400 + seed)
    shape = (64, 80)
    image = smooth_image(rng, shape)
    mobility = random_mobility(10 + seed, shape)
    controls = scene(rng, shape, count=6)
    gpu = masked.render(image, controls, mobility=mobility).astype(np.float64)
    ref = 255 * reference.warp(image, controls, mobility=mobility)
    assert np.abs(gpu - ref).max() <= 2.0  # the tolerance of the unmasked warp's test
    still = mobility == 0.0
    assert np.array_equal(gpu[still], image[still].astype(np.float64))  # kept exactly


@pytest.mark.gl
def test_a_mobility_of_ones_renders_bit_identical(masked, rng, smooth_image):
    shape = (64, 80)
    image = smooth_image(rng, shape)
    controls = scene(rng, shape, count=5)
    before = masked.warp(image, controls)
    ones = np.ones(shape, np.float32)
    assert np.array_equal(masked.render(image, controls, mobility=ones), before)


@pytest.mark.gl
def test_a_mobility_of_another_size_is_refused(masked, rng, smooth_image):
    image = smooth_image(rng, (32, 40))
    with pytest.raises(ValueError, match="mobility"):
        masked.render(
            image, [ControlVector(20, 16, 6, 2, angle=0)], mobility=np.ones((30, 40), np.float32)
        )


@pytest.mark.gl
def test_a_read_only_mobility_given_again_is_not_looked_at(masked, monkeypatch):
    """The same read-only array that owns its memory is taken as unchanged without the
    element-wise compare (the preview hands it every frame); a writeable one edited in
    place is compared, and uploaded again."""
    passes = masked.pipeline.warp_pass
    frozen = random_mobility(3, (24, 32))
    frozen.flags.writeable = False
    passes.set_mobility(frozen)
    uploads = passes.mobility_uploads
    compared = []
    real = np.array_equal
    monkeypatch.setattr(np, "array_equal", lambda *a, **k: compared.append(1) or real(*a, **k))
    passes.set_mobility(frozen)
    assert not compared and passes.mobility_uploads == uploads
    passes.set_mobility(frozen[:, :])  # a view: compared, the same values, no upload
    assert compared and passes.mobility_uploads == uploads
    editable = frozen.copy()
    passes.set_mobility(editable)
    editable[5, 5] = 0.25  # edited in place: seen
    passes.set_mobility(editable)
    assert passes.mobility_uploads == uploads + 1
    assert passes._mobility_data is not None and passes._mobility_data[5, 5] == np.float32(0.25)


# --------------------------------------------------------------------------- the preview


def test_the_preview_renders_with_the_documents_mobility(tmp_path):
    from elasticgl.apps.preview.model import PreviewModel
    from elasticgl.face.landmarks import sample_landmarks
    from elasticgl.io.images import read_image
    from elasticgl.io.scene import save_scene
    from elasticgl.resources import data_dir

    image = read_image(data_dir() / "hopper.jpg")
    preset = PreviewModel(image, preset="happy", landmarks=sample_landmarks("hopper"))
    request = preset.frame_request()
    assert request.mobility is not None and request.mobility.shape == image.shape[:2]
    assert request.mobility[0, 0] == 0.0  # the corner: outside the face, kept still
    mask = np.zeros(image.shape[:2], np.uint8)
    mask[:, :256] = 255
    save_scene(tmp_path / "s.toml", [ControlVector(200, 300, 20, 5, angle=0)])
    scene = PreviewModel(image, scene=tmp_path / "s.toml", protect=mask)
    mobility = scene.frame_request().mobility
    assert mobility is not None and np.all(mobility[:, :200] == 0.0)  # white: still
    assert PreviewModel(image, scene=tmp_path / "s.toml").frame_request().mobility is None

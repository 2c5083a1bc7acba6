"""The scikit-image-shaped API: elasticgl.warp and elasticgl.render, dtypes in and out."""

from __future__ import annotations

from typing import get_args

import numpy as np
import pytest

import elasticgl
from elasticgl import api
from elasticgl.core.controls import ControlVector
from elasticgl.core.grid import DETAIL_MODES
from elasticgl.errors import UserError
from elasticgl.io.timeline import EASINGS, LOOP_MODES, EasingName, LoopMode
from elasticgl.resources import data_dir

CONTROLS = [ControlVector(20, 14, 6, 4, angle=30), ControlVector(8, 20, 5, 3, angle=200)]


def test_exports_are_the_contract():
    for name in (
        "warp",
        "render",
        "DetailSpec",
        "read_image",
        "write_image",
        "load_scene",
        "landmarks_for_image",
        "ControlVector",
        "Renderer",
    ):
        assert name in elasticgl.__all__
    assert elasticgl.warp is api.warp and elasticgl.render is api.render
    assert elasticgl.DetailSpec.__module__ == "elasticgl.face.detail"


def test_literal_types_name_every_mode():
    assert set(get_args(EasingName)) == set(EASINGS)
    assert get_args(LoopMode) == LOOP_MODES
    assert get_args(elasticgl.DetailMode) == DETAIL_MODES == ("rgb", "luma")
    assert get_args(api.FieldStepMode) == ("auto", "exact")


def test_user_error_is_a_value_error():
    assert issubclass(UserError, ValueError)  # CONVENTIONS.md: except ValueError catches both


@pytest.mark.gl
def test_uint8_in_uint8_out_same_as_renderer(gl, smooth_image, rng):
    image = smooth_image(rng, (28, 36))
    out = elasticgl.warp(image, CONTROLS, renderer=gl)
    assert out.dtype == np.uint8 and out.shape == image.shape
    np.testing.assert_array_equal(out, gl.warp(image, CONTROLS))
    assert np.abs(out.astype(int) - image).max() > 3  # it moved


@pytest.mark.gl
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_float_in_float_out_in_unit_range(gl, smooth_image, rng, dtype):
    image8 = smooth_image(rng, (28, 36), channels=4)
    image = (image8 / 255.0).astype(dtype)
    out = elasticgl.warp(image, CONTROLS, renderer=gl)
    assert out.dtype == dtype and out.shape == image.shape
    assert 0.0 <= out.min() and out.max() <= 1.0
    # the same pixels as the uint8 path, in [0, 1]
    np.testing.assert_array_equal(np.round(out * 255).astype(np.uint8), gl.warp(image8, CONTROLS))


@pytest.mark.gl
def test_render_passes_detail_and_intensity(gl):
    image = elasticgl.read_image(data_dir() / "hopper.jpg")[::4, ::4].copy()
    scene = elasticgl.load_scene(data_dir() / "hopper_smile.toml")
    controls = [
        c.replace(x=c.x / 4, y=c.y / 4, sigma=c.sigma / 4, d0=c.d0 / 4) for c in scene.controls
    ]
    half = elasticgl.render(image, controls, intensity=0.5, renderer=gl)
    np.testing.assert_array_equal(half, gl.render(image, controls, intensity=0.5))
    assert not np.array_equal(half, elasticgl.render(image, controls, renderer=gl))
    np.testing.assert_array_equal(
        elasticgl.render(image, controls, intensity=0, renderer=gl), image
    )


@pytest.mark.parametrize(
    ("image", "error", "match"),
    [
        (np.zeros((4, 4, 3), np.int16), TypeError, "uint8, float32 or float64"),
        ([[0, 0, 0]], TypeError, "NumPy array"),
        (np.full((4, 4, 3), 2.0), ValueError, r"\[0, 1\]"),
    ],
)
def test_bad_images_raise_before_any_gl(image, error, match, monkeypatch):
    monkeypatch.setattr(api, "shared_renderer", None)  # never reached
    with pytest.raises(error, match=match):
        elasticgl.warp(image, CONTROLS)


@pytest.mark.gl
def test_shared_renderer_is_made_once_and_closed(monkeypatch):
    monkeypatch.setattr(api, "_shared", None)
    closers = []
    monkeypatch.setattr(api.atexit, "register", closers.append)
    first = api.shared_renderer()
    try:
        assert api.shared_renderer() is first and closers == [api._close_shared]
        out = elasticgl.warp(np.zeros((6, 8, 3), np.uint8), [])
        assert out.shape == (6, 8, 3)
    finally:
        api._close_shared()
    assert api._shared is None and first.closed


# --------------------------------------------------------------------------- folds, iterations


@pytest.mark.gl
def test_folding_controls_warn_naming_the_vectors(gl):
    image = np.full((40, 48, 3), 128, np.uint8)
    fold = [ControlVector(10, 10, 4, 1, angle=0), ControlVector(30, 20, 5, 12, angle=90)]
    with pytest.warns(elasticgl.FoldWarning, match=r"the warp folds .*#1 at \(30\.0, 20\.0\)"):
        elasticgl.warp(image, fold, renderer=gl)
    with pytest.warns(elasticgl.FoldWarning) as record:
        elasticgl.render(image, fold, renderer=gl)
    (warning,) = record
    assert warning.message.report.culprits == (1,)
    assert issubclass(elasticgl.FoldWarning, UserWarning)
    # at half intensity d0/sigma = 1.2 < 1.65: no fold, no warning (filterwarnings=error)
    elasticgl.render(image, fold, intensity=0.5, renderer=gl)
    elasticgl.warp(image, CONTROLS, renderer=gl)


@pytest.mark.gl
def test_a_thin_vector_that_tears_warns(gl):
    # the sigma_q = 1e-3, d0 = 1e6: between any two pixels, still a fold
    image = np.full((32, 32, 3), 128, np.uint8)
    thin = [ControlVector(16.2, 16.3, 6, 1e6, angle=0, sigma_q=1e-3)]
    with pytest.warns(elasticgl.FoldWarning, match="sigma_q=0.001"):
        gl.warp(image, thin)


@pytest.mark.gl
@pytest.mark.parametrize("iterations", [-1, 65, 2.0, True, "8"])
def test_iterations_out_of_range_is_a_value_error_naming_it(gl, iterations):
    image = np.zeros((8, 8, 3), np.uint8)
    with pytest.raises(ValueError, match=r"iterations must be a whole number of Newton steps 0-64"):
        elasticgl.warp(image, CONTROLS, iterations=iterations, renderer=gl)
    with pytest.raises(ValueError, match="iterations"):
        gl.field((8, 8), CONTROLS, iterations=iterations)


@pytest.mark.gl
def test_iterations_in_range_are_taken(gl):
    image = np.zeros((8, 8, 3), np.uint8)
    for iterations in (0, 64, np.int64(8), None):
        out = elasticgl.warp(image, CONTROLS, iterations=iterations, renderer=gl)
        assert out.shape == (8, 8, 3)

"""The expression builder (elasticgl.expression): intensity once, faces combined once,
provenance, files parsed before any GL context, an immutable result."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from elasticgl.apps.cli.command import main
from elasticgl.core import controls as controls_module
from elasticgl.expression import ExpressionRequest, build_expression, combine_faces
from elasticgl.face.landmarks import load_landmarks
from elasticgl.face.presets import load_preset
from elasticgl.resources import data_dir

SHAPE = (600, 512, 3)  # hopper.jpg


@pytest.fixture(scope="module")
def points() -> np.ndarray:
    return load_landmarks(data_dir() / "hopper.landmarks.json")


def _build(points: np.ndarray, **changes: object):
    request = ExpressionRequest(presets=(("happy", 1.0),), faces=(points,), use_detail=False)
    return build_expression(dataclasses.replace(request, **changes), shape=SHAPE)


def test_intensity_is_applied_once(points):
    """d0 at intensity 0.5 is half of d0 at 1 (not a quarter: scaled once), the rest equal."""
    full, half = _build(points), _build(points, intensity=0.5)
    assert len(full.controls) == len(half.controls) > 0
    for a, b in zip(full.controls, half.controls, strict=True):
        assert b.d0 == a.d0 * 0.5
        assert (b.x, b.y, b.sigma, b.sigma_q, b.theta) == (a.x, a.y, a.sigma, a.sigma_q, a.theta)


def test_a_scene_is_scaled_once_by_the_one_scaling_function(monkeypatch):
    calls: list[float] = []
    real = controls_module.scale_controls

    def counting(controls, intensity):
        calls.append(float(intensity))
        return real(controls, intensity)

    import elasticgl.expression as expression

    monkeypatch.setattr(expression, "scale_controls", counting)
    scene = data_dir() / "hopper_smile.toml"
    full = build_expression(ExpressionRequest(scene=scene), shape=SHAPE)
    half = build_expression(ExpressionRequest(scene=scene, intensity=0.5), shape=SHAPE)
    assert calls == [0.5]
    assert [c.d0 for c in half.controls] == [c.d0 * 0.5 for c in full.controls]


def test_several_faces_are_combined_once(points):
    """Each face gets the preset on its own landmarks; the render takes every face's
    vectors, in face order, and the detail of the first face only (with a note)."""
    other = points * 0.5 + np.array([20.0, 30.0])
    one = _build(points, use_detail=True, mouth="closed")
    two = _build(other, use_detail=True, mouth="closed")
    both = _build(points, faces=(points, other), use_detail=True, mouth="closed")
    assert both.controls == one.controls + two.controls
    assert both.detail is both.placed[0].detail and both.detail is not None
    assert ("note", "happy: the detail pass is applied to face 0 (the largest) only") in (
        both.messages
    )
    assert len(both.face_notes) == 2
    assert combine_faces(both.placed).controls == both.controls
    # with the mouth open, each face opens its own mouth (core/mouths.py): one layer per
    # face, in face order, each the layer that face alone gets
    opened = _build(points, faces=(points, other), use_detail=True)
    first = _build(points, use_detail=True)
    second = _build(other, use_detail=True)
    assert first.mouth is not None and second.mouth is not None
    assert opened.mouths == (first.mouth, second.mouth)
    assert opened.controls == first.controls + second.controls
    assert dict(opened.provenance.layers)["mouth"] == "auto+auto"  # one source per face


def test_provenance_names_a_bundled_detail_photo_not_its_pixels(points):
    """happy's detail is the bundled astronaut, held as an array: the record names where it
    was asked for (the preset's [detail] table) in one short line, not the array's values
    (which `render --check` and the manifest's provenance column once printed)."""
    built = _build(points, use_detail=True, image_path=data_dir() / "hopper.jpg")
    named = built.provenance.detail
    assert named is not None and "happy.toml: [detail]" in named and "x" in named
    line = built.provenance.describe()
    assert "\n" not in line and "[[" not in line and len(line) < 200


def test_provenance_records_what_was_asked(points):
    built = _build(points, intensity=0.5, landmark_source="hopper.landmarks.json")
    record = built.provenance.to_dict()
    assert record == {
        "presets": ["happy"],
        "faces": 1,
        "intensity": 0.5,
        "landmarks": "hopper.landmarks.json",
        "mouth": "auto",  # happy parts the lips: the mouth layer's source
        "protect": "face",  # the default fade outside the face (docs/method.md 4.12)
    }
    assert built.provenance.describe() == "preset happy on 1 face at intensity 0.5, no detail"
    scene = build_expression(
        ExpressionRequest(scene=data_dir() / "hopper_smile_detail.toml"), shape=SHAPE
    )
    assert scene.provenance.scene == str(data_dir() / "hopper_smile_detail.toml")
    assert scene.provenance.detail is not None and scene.provenance.faces == 0


def test_a_blend_places_each_preset_at_its_weight(points):
    blend = _build(points, presets=(("happy", 1.0), ("surprise", 0.5)), mouth="closed")
    happy = load_preset("happy").place(points, use_detail=False)
    surprise = load_preset("surprise").place(points, intensity=0.5, use_detail=False)
    assert blend.controls == happy.controls + surprise.controls
    assert blend.provenance.to_dict()["weights"] == [1.0, 0.5]


def test_the_expression_is_immutable_and_its_fold_report_computed_once(points, monkeypatch):
    built = _build(points)
    with pytest.raises(dataclasses.FrozenInstanceError):
        built.controls = ()  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        built.provenance.intensity = 2.0  # type: ignore[misc]
    assert isinstance(built.controls, tuple) and isinstance(built.messages, tuple)
    from elasticgl.core import folds

    calls: list[int] = []
    real = folds.find_folds_scaled
    monkeypatch.setattr(
        folds, "find_folds_scaled", lambda *a, **k: calls.append(1) or real(*a, **k)
    )
    first = built.fold_report
    assert built.fold_report is first and calls == [1]
    assert not first.folds


def test_nothing_to_build_is_a_user_error():
    from elasticgl.errors import UserError

    with pytest.raises(UserError, match="nothing to apply"):
        build_expression(ExpressionRequest(), shape=SHAPE)


@pytest.fixture
def no_gl(monkeypatch):
    """Every GL context creation fails, as on a machine without EGL."""
    from elasticgl.gpu import context

    def missing(*args, **kwargs):
        raise RuntimeError("EGL is not available (test)")

    monkeypatch.setattr(context, "create_context", missing)


def test_without_egl_the_context_error_is_what_a_good_render_reports(no_gl, tmp_path, capsys):
    """The fixture really stops the renderer: a valid render fails on the context."""
    status = main(["render", "--no-detail", "-o", str(tmp_path / "out.png"), "-q"])
    assert status == 2
    assert "EGL is not available (test)" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[[control]]\nx = 1\n", "'y'"),
        ("[[control]]\nx = 20\ny = 16\nsigma = -6\nd0 = 4\nangle = 45\n", "sigma"),
        ("version = 1\n[detail]\nsource = 'missing.png'\n", "detail"),
    ],
)
def test_a_bad_scene_is_reported_before_any_gl_context(no_gl, tmp_path, capsys, text, message):
    scene = tmp_path / "bad.toml"
    scene.write_text(text)
    image = tmp_path / "in.png"
    from elasticgl.io.images import write_image

    write_image(image, np.zeros((32, 40, 3), np.uint8))
    status = main(["render", str(image), "--controls", str(scene), "-o", str(tmp_path / "o.png")])
    err = capsys.readouterr().err
    assert status == 2
    assert "EGL" not in err and str(scene) in err and message in err


def test_a_bad_preset_is_reported_before_any_gl_context(no_gl, tmp_path, capsys):
    preset = tmp_path / "bad.toml"
    preset.write_text("version = 1\nname = 'bad'\ndescription = 'x'\n[[vector]]\nanchor = 99\n")
    status = main(["render", "--preset", str(preset), "-o", str(tmp_path / "o.png")])
    err = capsys.readouterr().err
    assert status == 2
    assert "EGL" not in err and "bad.toml" in err


@pytest.mark.gl
def test_the_api_renders_an_expression_as_its_controls_detail_and_mouths(renderer, points):
    import elasticgl
    from elasticgl.io.images import read_image

    image = read_image(data_dir() / "hopper.jpg")[::4, ::4]
    built = build_expression(
        ExpressionRequest(presets=(("happy", 1.0),), faces=(points / 4,), intensity=0.5),
        shape=image.shape,
    )
    assert built.detail is not None
    assert built.mouths  # happy parts the lips: the API opens them, as render does
    out = elasticgl.render(image, built, renderer=renderer)
    same = renderer.render(
        image, built.controls, detail=built.detail, mobility=built.mobility, mouth=built.mouths
    )
    assert np.array_equal(out, same) and not np.array_equal(out, image)
    assert built.mobility is not None  # the face's fade goes with the expression
    with pytest.raises(ValueError, match="carries its detail and intensity"):
        elasticgl.render(image, built, intensity=0.5, renderer=renderer)


def _count_scaling(monkeypatch, name: str) -> list[float]:
    """Replace ``elasticgl.core.controls.<name>`` wherever the package bound it by one that
    records each factor other than 1 (a factor of 1 changes nothing)."""
    import sys

    real = getattr(controls_module, name)
    calls: list[float] = []

    def counting(value, intensity):
        if float(intensity) != 1.0:
            calls.append(float(intensity))
        return real(value, intensity)

    for module in list(sys.modules.values()):
        if module is not None and module.__name__.startswith("elasticgl"):
            if getattr(module, name, None) is real:
                monkeypatch.setattr(module, name, counting)
    return calls


@pytest.mark.gl
def test_one_render_at_half_intensity_scales_once(monkeypatch, tmp_path, points):
    """``elasticgl render --preset happy --intensity 0.5`` (with its detail) scales the
    vectors once and the detail strength once, in the builder: placement, combination and
    the renderer add no scaling of their own."""
    # import the modules that bind the helpers before counting
    import elasticgl.apps.cli.render
    import elasticgl.gpu.renderer  # noqa: F401
    from elasticgl.core.controls import ControlVector

    vectors = _count_scaling(monkeypatch, "scale_controls")
    strengths = _count_scaling(monkeypatch, "scale_strength")
    scaled: list[float] = []
    real_scaled = ControlVector.scaled

    def counting_scaled(self, factor):
        scaled.append(float(factor))
        return real_scaled(self, factor)

    monkeypatch.setattr(ControlVector, "scaled", counting_scaled)
    out = tmp_path / "o.png"
    assert main(["render", "--preset", "happy", "--intensity", "0.5", "-o", str(out), "-q"]) == 0
    assert out.exists()
    assert vectors == [0.5] and strengths == [0.5]
    # each vector's d0 is multiplied once: none is scaled outside scale_controls
    assert scaled == [0.5] * len(load_preset("happy").expanded_vectors)
    # and the result is the intensity-1 placement, scaled once
    at_one = load_preset("happy").place(points)
    half = build_expression(
        ExpressionRequest(
            presets=(("happy", 1.0),), faces=(points,), intensity=0.5, mouth="closed"
        ),
        shape=SHAPE,
    )
    assert [c.d0 for c in half.controls] == [c.d0 * 0.5 for c in at_one.controls]
    assert half.detail is not None and half.detail.strength == at_one.detail.strength * 0.5
    # happy parts the lips (render's default, --mouth auto): its side vectors and jaw drop
    # are scaled once too, with the vectors that move both sides
    opened = load_preset("happy").place(points, mouth=True)
    half = build_expression(
        ExpressionRequest(presets=(("happy", 1.0),), faces=(points,), intensity=0.5),
        shape=SHAPE,
    )
    assert half.mouth is not None and half.mouth.jaw is not None
    every = (*half.controls, *half.mouth.upper, *half.mouth.lower)
    assert sorted(c.d0 for c in every) == sorted(c.d0 * 0.5 for c in opened.controls)
    assert half.mouth.jaw.drop == opened.jaw * 0.5 > 0

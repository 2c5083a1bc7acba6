"""A scene document in the preview (apps/preview/scenes.py): its mouth opens on the face as
``render --controls`` opens it, and Ctrl+S keeps each vector's side and the [mouth] table."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from elasticgl.apps.preview.editor import Editor
from elasticgl.apps.preview.model import PreviewModel
from elasticgl.core.controls import ControlVector
from elasticgl.expression import ExpressionRequest, build_expression
from elasticgl.face.landmarks import sample_landmarks
from elasticgl.io.images import read_image
from elasticgl.io.scene import load_scene, save_scene
from elasticgl.resources import data_dir


@pytest.fixture
def hopper_scene(tmp_path: Path) -> tuple[Path, Path, np.ndarray]:
    """Hopper copied into ``tmp_path`` with a lip-parting scene: the upper lip up (named
    "upper"), the lower lip down (named "lower"), a cheek out (no side: its position says)."""
    image_path = tmp_path / "hopper.jpg"
    shutil.copy(data_dir() / "hopper.jpg", image_path)
    pts = sample_landmarks("hopper")
    controls = (
        ControlVector(*pts[51], 14.0, 5.0, angle=90.0),
        ControlVector(*pts[57], 16.0, 7.0, angle=270.0),
        ControlVector(*pts[2], 30.0, 4.0, angle=180.0),
    )
    scene_path = tmp_path / "lips.toml"
    save_scene(
        scene_path,
        controls,
        image="hopper.jpg",
        sides=("upper", "lower", None),
        mouth_table={"jaw": 0.2, "source": "donor:open"},
    )
    return image_path, scene_path, pts


def _model(image_path: Path, scene: Path, pts: np.ndarray, **options) -> PreviewModel:
    return PreviewModel(
        read_image(image_path),
        image_path=image_path,
        scene=scene,
        landmarks=pts,
        output_dir=image_path.parent,
        **options,
    )


def _built(scene: Path, image_path: Path, pts: np.ndarray, intensity: float = 1.0):
    """What ``render --controls SCENE`` builds on the face."""
    return build_expression(
        ExpressionRequest(
            scene=scene, faces=(pts,), intensity=intensity, use_detail=False, image_path=image_path
        ),
        shape=read_image(image_path).shape,
    )


def _same_layer(a, b) -> None:
    assert a.upper == b.upper and a.lower == b.lower
    assert a.jaw.drop == pytest.approx(b.jaw.drop, rel=1e-12)
    assert a.seam == b.seam


def test_a_scene_with_a_mouth_table_opens_the_face_as_render_does(hopper_scene):
    image_path, scene_path, pts = hopper_scene
    model = _model(image_path, scene_path, pts)
    assert model.editor.sides == ("upper", "lower", None)
    assert model.opens_mouth  # the panel shows the opening slider
    built = _built(scene_path, image_path, pts)
    assert len(built.mouths) == 1
    frame = model.frame_request()
    assert frame.controls == built.controls  # the vectors moving both sides
    _same_layer(frame.mouth, built.mouths[0])
    model.set_opening(0.0)  # the lips kept together: every vector on both sides, as closed
    closed = model.frame_request()
    assert closed.mouth is None and closed.controls == model.editor.controls


def test_mouth_closed_keeps_a_scene_closed(hopper_scene):
    image_path, scene_path, pts = hopper_scene
    model = _model(image_path, scene_path, pts, mouth="closed")
    assert not model.opens_mouth and model.frame_request().mouth is None


def test_saving_a_scene_keeps_its_sides_and_mouth_and_renders_the_same(hopper_scene):
    """Save at intensity 0.8, load: the same sides, the [mouth] table with the jaw baked in
    as d0 is, and the same expression as the original scene at 0.8."""
    image_path, scene_path, pts = hopper_scene
    model = _model(image_path, scene_path, pts)
    model.set_intensity(0.8)
    target = image_path.parent / "saved.toml"
    assert model.save(target) == target
    saved = load_scene(target)
    assert saved.sides == ("upper", "lower", None)
    assert saved.mouth_table == {"jaw": pytest.approx(0.16), "source": "donor:open"}
    again = _built(target, image_path, pts)
    before = _built(scene_path, image_path, pts, intensity=0.8)
    assert len(again.controls) == len(before.controls)
    for a, b in zip(again.controls, before.controls, strict=True):
        assert (a.x, a.y, a.sigma, a.theta) == (b.x, b.y, b.sigma, b.theta)
        assert a.d0 == pytest.approx(b.d0, rel=1e-12)
    (layer,) = again.mouths
    (other,) = before.mouths
    assert layer.seam == other.seam
    for mine, theirs in ((layer.upper, other.upper), (layer.lower, other.lower)):
        assert [c.d0 for c in mine] == pytest.approx([c.d0 for c in theirs], rel=1e-12)
    assert layer.jaw.drop == pytest.approx(other.jaw.drop, rel=1e-12)
    # and the window, now at intensity 1 on the saved file, shows that expression
    assert model.intensity == 1.0 and model.document.path == target
    _same_layer(model.frame_request().mouth, layer)


def test_edits_carry_each_vectors_side_through_save_and_undo(hopper_scene):
    image_path, scene_path, pts = hopper_scene
    model = _model(image_path, scene_path, pts)
    model.editor.delete(0)  # the upper lip's vector goes, with its side
    model.editor.add(*pts[8])  # a new vector names no side
    model.editor.update(0, d0=9.0)  # an edited one keeps its own
    assert model.editor.sides == ("lower", None, None)
    model.save()
    assert load_scene(scene_path).sides == ("lower", None, None)
    # the saved scene's split is the window's: the edited lower lip is still "lower"
    built = _built(scene_path, image_path, pts)
    _same_layer(model.frame_request().mouth, built.mouths[0])
    assert model.editor.undo() and model.editor.undo() and model.editor.undo()
    assert model.editor.sides == ("upper", "lower", None)


def test_the_editor_keeps_sides_beside_its_vectors():
    a, b, c = (ControlVector(10.0 * k, 10.0, 5.0, 2.0, angle=0.0) for k in range(1, 4))
    editor = Editor()
    editor.replace_all((a, b), sides=("upper",), record=False)
    assert editor.sides == ("upper", None)
    editor.add(50.0, 50.0)
    assert editor.sides == ("upper", None, None)
    editor.replace_all((a, b, c), sides=("lower", "both", "upper"))
    editor.delete(1)
    assert editor.controls == (a, c) and editor.sides == ("lower", "upper")
    editor.undo()
    assert editor.sides == ("lower", "both", "upper")
    editor.redo()
    assert editor.sides == ("lower", "upper")


def test_a_saved_copy_elsewhere_rebases_the_mouth_photo(hopper_scene):
    """A [mouth] source that is a photo's relative path points at the same file from the
    copy's folder; a named source (donor:open) is written as it is."""
    image_path, scene_path, pts = hopper_scene
    text = scene_path.read_text().replace('source = "donor:open"', 'source = "smile.jpg"')
    scene_path.write_text(text)
    model = _model(image_path, scene_path, pts, mouth="closed")  # no photo is read
    elsewhere = image_path.parent / "copies" / "lips.toml"
    elsewhere.parent.mkdir()
    model.save(elsewhere)
    source = load_scene(elsewhere).mouth_table["source"]
    assert source == "../smile.jpg"
    assert (elsewhere.parent / source).resolve() == (scene_path.parent / "smile.jpg").resolve()

"""face/open_mouths.py: which faces open their mouth, and the turn beyond which ``--mouth auto``
keeps a face closed and gives it no creases (its landmarks' lips miss the lips)."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest

from elasticgl.expression import ExpressionRequest, build_expression
from elasticgl.face.detection import detector_available
from elasticgl.face.landmarks import bundled_faces, load_landmarks
from elasticgl.face.measures import estimate_pose
from elasticgl.face.open_mouths import MOUTH_MAX_YAW_DEGREES, too_turned_to_open
from elasticgl.io.images import read_image

TEST_DATA = Path(__file__).resolve().parent / "data"
needs_detector = pytest.mark.skipif(
    not detector_available(), reason="the elasticgl[landmarks] extra is absent"
)


@cache
def turned() -> tuple[tuple[int, int, int], np.ndarray]:
    """The 35-degree turned test photograph and its detected landmarks."""
    from elasticgl.face.detection import detect_landmarks

    image = read_image(TEST_DATA / "turned_neutral.jpg")[..., :3]
    return image.shape, detect_landmarks(image)


def _build(points: np.ndarray, shape: tuple[int, ...], **changes: object):  # type: ignore[no-untyped-def]
    request = ExpressionRequest(
        presets=(("happy", 1.0),), faces=(points,), use_detail=False, creases=1.0, **changes
    )
    return build_expression(request, shape=shape)


def test_a_frontal_face_opens_and_creases():
    image_path, points_path = bundled_faces()["hopper"]
    points = load_landmarks(points_path)
    assert too_turned_to_open(points) is None
    built = _build(points, read_image(image_path).shape)
    assert built.mouths and built.creases is not None


@needs_detector
def test_a_face_turned_past_the_limit_stays_closed_and_uncreased():
    shape, points = turned()
    assert abs(estimate_pose(points).yaw) > MOUTH_MAX_YAW_DEGREES  # the photo is about 35
    why = too_turned_to_open(points)
    assert why is not None and "turned" in why and "\n" not in why
    built = _build(points, shape)
    assert built.mouths == () and built.creases is None
    assert dict(built.provenance.layers)["creases"] == "0"  # the record says none was applied
    notes = [text for kind, text in built.messages if kind == "note"]
    assert any("keeps its mouth closed" in t for t in notes)
    assert any("gets no creases" in t for t in notes)
    # the closed variant: happy's open-only vectors are left out
    opened = load_happy_open_count(points)
    assert len(built.controls) < opened


@needs_detector
def test_an_explicit_mouth_still_opens_a_turned_face():
    shape, points = turned()
    built = _build(points, shape, mouth="procedural")
    assert len(built.mouths) == 1


def load_happy_open_count(points: np.ndarray) -> int:
    """How many vectors happy places with its open-only ones (its open variant)."""
    from elasticgl.face.presets import load_preset

    return len(load_preset("happy").place(points, use_detail=False, mouth=True).controls)


@needs_detector
def test_an_animation_keeps_a_turned_face_closed_as_render_does():
    """animate places its presets through the builder, so the turned face's clip is its
    closed variant under --mouth auto (no frame has a mouth layer); procedural opens it."""
    from types import SimpleNamespace

    from elasticgl import animate

    shape, points = turned()
    image = np.zeros(shape, np.uint8)
    for mode, opens in (("auto", False), ("procedural", True)):
        placed = animate.place_presets(["happy"], points, detail=False, mouth=mode)
        source = animate.FrameRenderer(
            SimpleNamespace(pipeline=None), image, placed, landmarks=points, mouth=mode
        )
        assert (source._mouth_layer({"happy": 1.0}) is not None) == opens

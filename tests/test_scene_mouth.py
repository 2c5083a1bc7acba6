"""A scene's mouth (face/scene_mouth.py): pixel vectors with sides, a [mouth] table."""

from __future__ import annotations

import numpy as np
import pytest

from elasticgl.core import mouth as cm
from elasticgl.core.controls import ControlVector
from elasticgl.core.mouth import seam_from_landmarks
from elasticgl.errors import UserError
from elasticgl.expression import ExpressionRequest, build_expression
from elasticgl.face.frame import interocular_distance
from elasticgl.face.landmarks import sample_landmarks
from elasticgl.face.scene_mouth import nearest_faces, position_side, vector_sides
from elasticgl.io.images import read_image
from elasticgl.io.scene import load_scene, save_scene
from elasticgl.resources import data_dir


@pytest.fixture(scope="module")
def hopper() -> tuple[np.ndarray, np.ndarray]:
    return read_image(data_dir() / "hopper.jpg"), sample_landmarks("hopper")


def _lips(pts: np.ndarray) -> tuple[ControlVector, ...]:
    """A lip-parting scene in pixels: the upper lip up, the lower lip down, a cheek out."""
    return (
        ControlVector(*pts[51], 14.0, 5.0, angle=90.0),  # the upper lip's middle, up
        ControlVector(*pts[57], 16.0, 7.0, angle=270.0),  # the lower lip's middle, down
        ControlVector(*pts[2], 30.0, 4.0, angle=180.0),  # a cheek, out
    )


def _scene_text(controls: tuple[ControlVector, ...], extra: str = "", mouth: str = "") -> str:
    rows = []
    for c in controls:
        rows.append(
            f"[[control]]\nx = {c.x!r}\ny = {c.y!r}\nsigma = {c.sigma!r}\nd0 = {c.d0!r}\n"
            f"angle = {c.angle!r}\n"
        )
    return "version = 1\n" + mouth + "".join(rows) + extra


def test_side_and_mouth_round_trip_and_bad_values_are_one_line(tmp_path):
    controls = (ControlVector(10, 20, 5, 2, angle=90.0), ControlVector(30, 40, 5, 2, angle=0.0))
    save_scene(tmp_path / "s.toml", controls, sides=("lower", None), mouth_table={"jaw": 0.2})
    again = load_scene(tmp_path / "s.toml")
    assert again.controls == controls
    assert again.sides == ("lower", None) and again.mouth_table == {"jaw": 0.2}
    assert load_scene(data_dir() / "hopper_smile.toml").sides == ()  # names none
    bad = tmp_path / "bad.toml"
    bad.write_text(_scene_text(controls[:1], 'side = "left"\n'))
    with pytest.raises(UserError, match=r"bad\.toml: control #1: 'side' must be \"upper\""):
        load_scene(bad)
    bad.write_text(_scene_text(controls[:1], mouth='mouth = "open"\n'))
    with pytest.raises(UserError, match=r"bad\.toml: 'mouth' must be a table"):
        load_scene(bad)


def test_default_sides_follow_the_position_on_the_nearest_face(hopper):
    _, pts = hopper
    seam = seam_from_landmarks(pts, interocular_distance(pts))
    chin = pts[8] + (pts[57] - pts[8]) * 0.3  # inside the jaw line, above the chin
    assert position_side(tuple(pts[51]), pts, seam) == "upper"  # the upper lip
    assert position_side(tuple(pts[57]), pts, seam) == "lower"  # the lower lip
    assert position_side(tuple(chin), pts, seam) == "lower"  # the chin
    for k in (48, 54, 2, 30, 19):  # the corners, a cheek, the nose, a brow
        assert position_side(tuple(pts[k]), pts, seam) == "both", k
    # a vector names its own side; each goes to its nearest face
    other = pts + np.array([400.0, 0.0])
    lips = _lips(pts) + _lips(other)[:1]
    owner, sides = vector_sides(lips, ("both", None, None, None), [pts, other])
    assert owner == (0, 0, 0, 1) and sides == ("both", "lower", "both", "upper")
    assert nearest_faces(lips, [other, pts]).tolist() == [1, 1, 1, 0]


def test_a_scene_with_a_mouth_table_opens_the_nearest_face(tmp_path, hopper):
    image, pts = hopper
    scene = tmp_path / "lips.toml"
    scene.write_text(_scene_text(_lips(pts), mouth="[mouth]\njaw = 0.2\n"))
    request = ExpressionRequest(scene=scene, faces=(pts,), use_detail=False)
    built = build_expression(request, shape=image.shape)
    assert len(built.mouths) == 1
    layer = built.mouth
    assert layer is not None and layer.jaw is not None
    assert np.isclose(layer.jaw.drop, 0.2 * interocular_distance(pts))
    assert len(layer.upper) == 1 and len(layer.lower) == 1 and len(built.controls) == 1
    assert "mouth" in built.provenance.to_dict()
    half = build_expression(
        ExpressionRequest(scene=scene, faces=(pts,), use_detail=False, intensity=0.5),
        shape=image.shape,
    )
    assert half.mouth is not None and half.mouth.jaw is not None
    assert np.isclose(half.mouth.jaw.drop, 0.5 * layer.jaw.drop)  # the opening is keyed
    # --mouth closed, no faces, or no [mouth] table: the scene's vectors as before
    plain = tmp_path / "plain.toml"
    plain.write_text(_scene_text(_lips(pts)))
    for req in (
        ExpressionRequest(scene=scene, faces=(pts,), use_detail=False, mouth="closed"),
        ExpressionRequest(scene=scene, use_detail=False),
        ExpressionRequest(scene=plain, faces=(pts,), use_detail=False),
    ):
        closed = build_expression(req, shape=image.shape)
        assert closed.mouths == () and closed.controls == _lips(pts)
    named = tmp_path / "named.toml"
    named.write_text(_scene_text(_lips(pts), 'side = "upper"\n'))
    warned = build_expression(ExpressionRequest(scene=named, use_detail=False), shape=image.shape)
    assert any("only with a [mouth] table" in text for _, text in warned.messages)


@pytest.mark.gl
def test_gpu_scene_mouth_matches_the_reference_and_parts_the_lips(tmp_path, gl, hopper):
    image, pts = hopper
    scene = tmp_path / "lips.toml"
    scene.write_text(_scene_text(_lips(pts), mouth="[mouth]\njaw = 0.2\n"))
    built = build_expression(
        ExpressionRequest(scene=scene, faces=(pts,), use_detail=False), shape=image.shape
    )
    layer = built.mouth
    assert layer is not None and layer.source is not None
    layer = layer.with_interior(layer.source.prepare(image))
    crop = (slice(300, 420), slice(180, 340))  # the mouth and chin: the reference is slow
    out = gl.render(image, built.controls, mouth=layer, field_step="exact")
    with np.errstate(under="ignore"):
        ref = cm.warp(image[:420], built.controls, layer)  # rows below 420 do not matter
    diff = np.abs(out[crop].astype(np.float64) - 255.0 * ref[crop]).max(axis=2)
    assert diff.max() <= 2.0, diff.max()  # tests/test_mouth.py's tolerance, exact path
    closed = gl.render(image, _lips(pts), field_step="exact")
    between = (pts[62] + pts[66]) / 2 + np.array([0.0, 4.0])
    x, y = between.round().astype(int)
    assert (
        np.abs(
            out[y - 2 : y + 3, x - 6 : x + 7].astype(int) - closed[y - 2 : y + 3, x - 6 : x + 7]
        ).mean()
        > 15
    )


@pytest.mark.gl
def test_render_command_opens_a_scene_mouth(tmp_path, gl):
    from elasticgl.apps.cli.command import main

    pts = sample_landmarks("hopper")
    scene = tmp_path / "lips.toml"
    scene.write_text(_scene_text(_lips(pts), mouth="[mouth]\njaw = 0.2\n"))
    hopper = str(data_dir() / "hopper.jpg")
    out = {m: tmp_path / f"{m}.png" for m in ("auto", "closed")}
    for mode, path in out.items():
        args = ["render", hopper, "--controls", str(scene), "--mouth", mode]
        assert main([*args, "-o", str(path), "-q"]) == 0
    opened, closed = read_image(out["auto"]), read_image(out["closed"])
    want = gl.render(read_image(data_dir() / "hopper.jpg"), _lips(pts))
    assert np.array_equal(closed, want)  # --mouth closed: the scene's render of before
    assert np.abs(opened.astype(int) - closed).max() > 60

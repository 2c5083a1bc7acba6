"""Expression presets: the file format, placement maths, mirror and scale laws, the bundled
presets on the bundled faces, and every loading error (docs/method.md E3, E6)."""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from elasticgl.face import presets as ps
from elasticgl.core.controls import ControlVector
from elasticgl.core.folds import find_folds
from elasticgl.errors import UserError
from elasticgl.face.frame import CANONICAL_SHAPE, Similarity, canonical_to_image
from elasticgl.io.images import read_image
from elasticgl.face.landmarks import MIRROR_INDEX, bundled_faces, load_landmarks, mirror_landmarks

BUNDLED = ("anger", "contempt", "disgust", "fear", "happy", "neutral", "sad", "surprise")
FACES = ("hopper", "astronaut")


def _face(name: str) -> tuple[Path, np.ndarray, np.ndarray]:
    image_path, points_path = bundled_faces()[name]
    return image_path, read_image(image_path), load_landmarks(points_path)


def _write(tmp_path: Path, text: str, name: str = "p.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


HEADER = 'version = 1\nname = "t"\ndescription = "a test"\n'
VECTOR = "[[vector]]\nanchor = 48\nangle = 150.0\nsigma = 0.2\nd0 = 0.1\n"


def _vectors_as_rows(controls) -> np.ndarray:
    """(N, 6) rows x, y, ux, uy, sigma, sigma_q, d0 sorted, for order-free comparison."""
    rows = np.array(
        [(c.x, c.y, *c.direction, c.sigma, c.sigma_q, c.d0) for c in controls], dtype=np.float64
    )
    return rows[np.lexsort(np.round(rows.T[::-1], 6))]


# --------------------------------------------------------------------------- the format


def test_bundled_presets_load_with_one_line_descriptions():
    names = ps.bundled_preset_names()
    assert tuple(names) == BUNDLED
    presets = ps.list_presets()
    assert [p.name for p in presets] == list(BUNDLED)
    for preset in presets:
        assert preset.path is not None and preset.path.stem == preset.name
        assert preset.description and "\n" not in preset.description
        assert ps.load_preset(preset.name) == preset
    assert ps.load_preset("neutral").vectors == ()
    counts = {p.name: len(p.expanded_vectors) for p in presets}
    for preset in presets:
        name = preset.name
        if name == "neutral":
            continue
        assert preset.units, name  # every expression is written as its FACS prototype
        if name == "contempt":  # R12A+R14A: a trace on one side
            assert counts[name] == 6
        else:  # the paper's range (12-27), or more for a prototype of many units (fear: 7)
            assert 12 <= counts[name] <= 40, (name, counts[name])


def test_load_preset_by_path_and_unknown_name(tmp_path):
    path = _write(tmp_path, HEADER + VECTOR)
    assert ps.load_preset(path).name == "t"
    assert ps.load_preset(str(path)).path == path
    with pytest.raises(
        UserError, match=r"unknown preset 'smirk' \(bundled: anger, contempt, disgust, "
    ):
        ps.load_preset("smirk")
    with pytest.raises(UserError, match="no such preset file"):
        ps.load_preset(tmp_path / "missing.toml")


def test_anchor_forms(tmp_path):
    text = HEADER + (
        "[[vector]]\nanchor = [48, 54]\nangle = 90.0\nsigma = 0.1\nd0 = 0.0\n"
        "[[vector]]\nanchor = { 48 = 3, 60 = 1 }\nangle = 90.0\nsigma = 0.1\nd0 = 0.0\n"
        "[[vector]]\nanchor = { 31 = 2.0, 48 = -1.0 }\nangle = 90.0\nsigma = 0.1\nd0 = 0.0\n"
    )
    a, b, c = (v.anchor for v in ps.load_preset(_write(tmp_path, text)).vectors)
    pts = CANONICAL_SHAPE
    assert np.allclose(a.position(pts), (pts[48] + pts[54]) / 2)
    assert np.allclose(b.position(pts), 0.75 * pts[48] + 0.25 * pts[60])
    assert np.allclose(c.position(pts), 2 * pts[31] - pts[48])  # an affine mix
    assert a.to_toml() == [48, 54] and ps.Anchor.of(7).to_toml() == 7
    assert b.to_toml() == {"48": 0.75, "60": 0.25}


# --------------------------------------------------------------------------- placement


def _known_face(sim: Similarity) -> np.ndarray:
    return sim.apply(CANONICAL_SHAPE)


def test_canonical_transform_recovers_a_known_similarity():
    truth = Similarity(57.0, 0.3, (200.0, 150.0))
    frame = canonical_to_image(_known_face(truth))
    assert frame.s == pytest.approx(truth.s, rel=1e-12)
    assert frame.angle == pytest.approx(truth.angle, abs=1e-12)
    assert np.allclose(frame.t, truth.t, atol=1e-9)


def test_placement_maps_offsets_angles_and_lengths(tmp_path):
    truth = Similarity(57.0, 0.3, (200.0, 150.0))
    points = _known_face(truth)
    text = HEADER + (
        "[[vector]]\nanchor = 48\noffset = [0.1, -0.05]\nangle = 30.0\n"
        "sigma = 0.2\nsigma_q = 0.1\nd0 = 0.1\n"
        "[[vector]]\nanchor = 51\ntoward = 33\ntoward_offset = [0.2, 0.0]\nsigma = 0.3\nd0 = 0.05\n"
    )
    preset = ps.load_preset(_write(tmp_path, text))
    placed = preset.place(points, intensity=0.5)
    a, b = placed.controls
    assert (a.x, a.y) == pytest.approx(tuple(truth.apply(CANONICAL_SHAPE[48] + [0.1, -0.05])))
    # the canonical angle turns with the face: 0.3 rad clockwise on screen
    assert a.theta == pytest.approx(30.0 - math.degrees(0.3))
    assert (a.sigma, a.sigma_q, a.d0) == pytest.approx((0.2 * 57, 0.1 * 57, 0.1 * 57 * 0.5))
    # toward: the direction is that of the mapped canonical points
    want = truth.apply_vectors(CANONICAL_SHAPE[33] + [0.2, 0.0] - CANONICAL_SHAPE[51])
    assert b.direction == pytest.approx(tuple(want / np.linalg.norm(want)))
    assert b.sigma_q == b.sigma == pytest.approx(0.3 * 57)
    assert placed.frame.s == pytest.approx(57.0)


def test_mirror_gives_mirrored_vectors(tmp_path):
    text = HEADER + (
        "[[vector]]\nanchor = { 48 = 0.7, 60 = 0.3 }\noffset = [-0.03, 0.02]\nangle = 140.0\n"
        "sigma = 0.2\nsigma_q = 0.15\nd0 = 0.1\nmirror = true\n"
        "[[vector]]\nanchor = 21\ntoward = 27\ntoward_offset = [-0.1, 0.0]\nsigma = 0.1\n"
        "d0 = 0.05\nmirror = true\n"
    )
    preset = ps.load_preset(_write(tmp_path, text))
    assert len(preset.vectors) == 2 and len(preset.expanded_vectors) == 4
    twin = preset.expanded_vectors[1]
    assert twin.anchor.weights == ((MIRROR_INDEX[48], 0.7), (MIRROR_INDEX[60], 0.3))
    assert twin.offset == (0.03, 0.02) and twin.angle == 40.0 and not twin.mirror
    # on the (symmetric) canonical shape the frame is the identity: twins are x -> -x
    placed = preset.place(CANONICAL_SHAPE).controls
    for a, b in (placed[0:2], placed[2:4]):
        assert (b.x, b.y) == pytest.approx((-a.x, a.y), abs=1e-12)
        assert b.direction == pytest.approx((-a.direction[0], a.direction[1]), abs=1e-12)
        assert (b.sigma, b.sigma_q, b.d0) == pytest.approx((a.sigma, a.sigma_q, a.d0))


def test_goal_vectors(tmp_path):
    text = HEADER + (
        "[[vector]]\nanchor = 48\nangle = 270.0\nsigma = 0.2\ngoal = [51, 57]\n"
        "goal_offset = [0.0, 0.1]\nreach = 0.5\n"
        "[[vector]]\nanchor = 48\nangle = 90.0\nsigma = 0.2\ngoal = [51, 57]\n"
        "[[vector]]\nanchor = 48\nsigma = 0.2\ngoal = 8\nmax_d0 = 0.2\n"
    )
    preset = ps.load_preset(_write(tmp_path, text))
    pts = CANONICAL_SHAPE
    down, up, capped = preset.place(pts).controls
    below = (pts[51, 1] + pts[57, 1]) / 2 + 0.1 - pts[48, 1]
    assert down.d0 == pytest.approx(0.5 * below)
    assert up.d0 == 0.0  # the goal lies behind the direction: no motion
    assert capped.d0 == pytest.approx(0.2)  # toward the chin, capped
    want = (pts[8] - pts[48]) / np.linalg.norm(pts[8] - pts[48])
    assert capped.direction == pytest.approx(tuple(want))
    assert preset.place(pts, intensity=0.0).controls[0].d0 == 0.0


def test_intensity_scales_d0_and_detail():
    image_path, _, points = _face("hopper")
    happy = ps.load_preset("happy")
    one = happy.place(points, image_path=image_path)
    half = happy.place(points, intensity=0.5, image_path=image_path)
    assert [c.d0 * 0.5 for c in one.controls] == pytest.approx([c.d0 for c in half.controls])
    assert half.detail.strength == pytest.approx(0.5 * one.detail.strength)
    scaled = one.scaled(0.5)
    assert [c.d0 for c in scaled.controls] == pytest.approx([c.d0 for c in half.controls])
    assert scaled.detail.strength == pytest.approx(half.detail.strength)
    with pytest.raises(UserError, match="intensity must be a finite number >= 0"):
        happy.place(points, intensity=-1.0)


def test_happy_detail_from_the_astronaut_and_skipped_on_herself():
    image_path, image, points = _face("hopper")
    placed = ps.load_preset("happy").place(points, image_path=image_path)
    spec = placed.detail
    assert spec is not None and placed.notes == ()
    assert spec.source.shape == (512, 512, 3)
    # the astronaut's face is magnified about 1.9x: levels move one band coarser (2, 5),
    # then no band coarser than 1/16 IOD (5.1 px on Hopper's 82 px) is blended
    assert (spec.first_level, spec.levels) == (2, 3)
    assert spec.landmarks_source is not None and spec.landmarks_target is not None
    assert len(spec.regions) == 2  # the cheek region and its mirror twin
    assert spec.mode == "luma"
    aligned, mask = spec.prepare(image.shape[:2])
    assert aligned.shape == image.shape and 0.0 < mask.mean() < 0.1

    astro_path, _, astro_points = _face("astronaut")
    for kwargs in ({"image_path": astro_path}, {}):  # by path, or by equal landmarks
        on_her = ps.load_preset("happy").place(astro_points, **kwargs)
        assert on_her.detail is None
        assert len([n for n in on_her.notes if "detail skipped" in n]) == 1
        assert any("does not start neutral" in n for n in on_her.notes)  # she smiles
    assert ps.load_preset("happy").place(points, use_detail=False).detail is None


def test_detail_photo_given_by_the_user(tmp_path):
    _, _, points = _face("hopper")
    astro_path, _, astro_points = _face("astronaut")
    sad = ps.load_preset("sad")
    assert sad.place(points).detail is None  # no photo of its own
    placed = sad.place(points, detail_photo=astro_path)
    assert placed.detail is not None and len(placed.detail.regions) == 5
    landmarks_file = tmp_path / "astro.json"
    landmarks_file.write_text('{"landmarks": %s}' % astro_points.tolist(), encoding="utf-8")
    other = sad.place(points, detail_photo=astro_path, detail_landmarks=landmarks_file)
    assert np.allclose(other.detail.points_source, placed.detail.points_source)
    neutral = ps.load_preset("neutral").place(points, detail_photo=astro_path)
    assert neutral.detail is None and "no [detail] regions" in neutral.notes[0]


# --------------------------------------------------------------------------- conversions


def test_from_pixel_controls_round_trips():
    _, _, points = _face("hopper")
    controls = ps.load_preset("surprise").place(points).controls
    back = ps.Preset.from_pixel_controls(controls, points, name="s2", description="back")
    again = back.place(points).controls
    assert len(again) == len(controls)
    for a, b in zip(controls, again, strict=True):
        assert (a.x, a.y, a.sigma, a.sigma_q, a.d0) == pytest.approx(
            (b.x, b.y, b.sigma, b.sigma_q, b.d0), abs=1e-9
        )
        assert a.direction == pytest.approx(b.direction, abs=1e-12)
    # each vector is anchored to its nearest landmark
    for c, v in zip(controls, back.vectors, strict=True):
        (index,) = v.anchor.indices
        assert index == int(np.argmin(np.hypot(*(points - [c.x, c.y]).T)))
    with pytest.raises(UserError, match="'name' must be a non-empty string"):
        ps.Preset.from_pixel_controls(controls, points, name="", description="x")


def test_place_tells_which_vector_and_twin_each_control_came_from():
    _, _, points = _face("hopper")
    preset = ps.load_preset("sad")
    placed = preset.place(points, use_detail=False)
    assert len(placed.sources) == len(placed.controls) == len(preset.expanded_vectors)
    frame = canonical_to_image(points)
    for c, (k, twin) in zip(placed.controls, placed.sources, strict=True):
        vector = preset.vectors[k]
        assert twin in ((0, 1) if vector.mirror else (0,))
        form = vector.mirrored() if twin else vector
        assert c == form.place(points, frame)
    assert placed.scaled(0.5).sources == placed.sources


@pytest.mark.parametrize("face", FACES)
def test_unedited_pixel_controls_give_the_preset_back(face, tmp_path):
    _, _, points = _face(face)
    for name in BUNDLED:
        preset = ps.load_preset(name)
        controls = preset.place(points, use_detail=False).controls
        again = preset.with_pixel_controls(controls, points)
        assert again.vectors == preset.vectors  # mirror flags, goals, weighted anchors
        assert (again.name, again.description, again.detail) == (
            preset.name,
            preset.description,
            preset.detail,
        )
        ps.save_preset(tmp_path / f"{name}.toml", again)
        assert ps.load_preset(tmp_path / f"{name}.toml").vectors == preset.vectors


def _edit_sad() -> tuple[ps.Preset, ps.PlacedExpression, int, int, np.ndarray]:
    """sad on Hopper, with the control index of a plain vector and of a mirrored twin 0."""
    _, _, points = _face("hopper")
    preset = ps.load_preset("sad")
    placed = preset.place(points, use_detail=False)
    plain = next(j for j, (k, _) in enumerate(placed.sources) if not preset.vectors[k].mirror)
    twin = next(j for j, (k, t) in enumerate(placed.sources) if preset.vectors[k].goal and t == 0)
    assert preset.vectors[placed.sources[twin][0]].mirror
    return preset, placed, plain, twin, points


def _assert_places(preset: ps.Preset, points: np.ndarray, controls) -> None:
    got = preset.place(points, use_detail=False).controls
    assert len(got) == len(controls)
    for a, b in zip(got, controls, strict=True):
        assert (a.x, a.y, a.sigma, a.sigma_q, a.d0) == pytest.approx(
            (b.x, b.y, b.sigma, b.sigma_q, b.d0), abs=1e-9
        )
        assert a.direction == pytest.approx(b.direction, abs=1e-12)


def test_an_edited_vector_changes_only_that_vector():
    preset, placed, plain, _, points = _edit_sad()
    controls = list(placed.controls)
    controls[plain] = controls[plain].replace(x=controls[plain].x + 3.0, d0=9.0)
    edited = preset.with_pixel_controls(controls, points)
    k = placed.sources[plain][0]
    assert len(edited.vectors) == len(preset.vectors)
    for j, (a, b) in enumerate(zip(edited.vectors, preset.vectors, strict=True)):
        assert (a == b) == (j != k)
    assert (
        edited.vectors[k]
        == ps.Preset.from_pixel_controls(
            [controls[plain]], points, name="x", description="x"
        ).vectors[0]
    )
    _assert_places(edited, points, controls)
    # a deleted control drops its vector, an added one is appended, re-anchored
    new = ControlVector(250.0, 300.0, 12.0, 4.0, angle=45.0)
    fewer = preset.with_pixel_controls([*controls[:plain], *controls[plain + 1 :], new], points)
    assert fewer.vectors[:k] == preset.vectors[:k]
    assert fewer.vectors[k:-1] == preset.vectors[k + 1 :]
    _assert_places(fewer, points, [*controls[:plain], *controls[plain + 1 :], new])


def test_editing_one_twin_splits_its_mirror_pair():
    preset, placed, _, twin, points = _edit_sad()
    k = placed.sources[twin][0]
    vector = preset.vectors[k]
    for edit in (twin, twin + 1):  # the vector itself, then its mirrored twin
        controls = list(placed.controls)
        controls[edit] = controls[edit].replace(y=controls[edit].y + 2.0)
        split = preset.with_pixel_controls(controls, points)
        assert len(split.vectors) == len(preset.vectors) + 1
        assert split.vectors[:k] == preset.vectors[:k]
        assert split.vectors[k + 2 :] == preset.vectors[k + 1 :]
        kept = split.vectors[k + 1] if edit == twin else split.vectors[k]
        assert kept == (vector.mirrored() if edit == twin else replace(vector, mirror=False))
        assert kept.goal is not None and not kept.mirror  # its own form, goal and all
        _assert_places(split, points, controls)


def test_a_saved_edit_transfers_unedited_vectors_as_the_original(tmp_path):
    preset, placed, plain, twin, points = _edit_sad()
    controls = list(placed.controls)
    controls[plain] = controls[plain].replace(x=controls[plain].x - 4.0)
    controls[twin + 1] = controls[twin + 1].replace(sigma=controls[twin + 1].sigma * 1.5)
    ps.save_preset(tmp_path / "sad.toml", preset.with_pixel_controls(controls, points))
    saved = ps.load_preset(tmp_path / "sad.toml")
    _, _, other = _face("astronaut")
    want = preset.place(other, use_detail=False).controls
    got = saved.place(other, use_detail=False).controls
    assert len(got) == len(want)
    for j, (a, b) in enumerate(zip(got, want, strict=True)):
        if j in (plain, twin + 1):
            assert a != b
        else:
            assert a == b  # exactly the original's vector on the other face


def test_save_and_load_round_trip(tmp_path):
    for name in BUNDLED:
        preset = ps.load_preset(name)
        path = tmp_path / f"{name}.toml"
        ps.save_preset(path, preset)
        back = ps.load_preset(path)
        assert back.vectors == preset.vectors
        assert back.detail == preset.detail
        assert (back.name, back.description) == (preset.name, preset.description)


def test_save_rewrites_detail_paths_relative_to_the_new_file(tmp_path):
    photo = tmp_path / "photos" / "smile.png"
    photo.parent.mkdir()
    Image.new("RGB", (64, 64)).save(photo)
    text = (
        HEADER
        + VECTOR
        + '[detail]\nphoto = "photos/smile.png"\n[[detail.region]]\npoints = [17, 26, 8]\n'
    )
    preset = ps.load_preset(_write(tmp_path, text))
    (tmp_path / "elsewhere").mkdir()
    ps.save_preset(tmp_path / "elsewhere" / "copy.toml", preset)
    saved = (tmp_path / "elsewhere" / "copy.toml").read_text(encoding="utf-8")
    assert 'photo = "../photos/smile.png"' in saved
    assert ps.load_preset(tmp_path / "elsewhere" / "copy.toml").detail.photo_path.resolve() == (
        photo.resolve()
    )


def test_combine_is_a_weighted_union():
    image_path, _, points = _face("hopper")
    happy = ps.load_preset("happy").place(points, image_path=image_path)
    sad = ps.load_preset("sad").place(points)
    both = ps.combine([happy, sad], [0.25, 0.75])
    assert len(both.controls) == len(happy.controls) + len(sad.controls)
    assert [c.d0 for c in both.controls] == pytest.approx(
        [0.25 * c.d0 for c in happy.controls] + [0.75 * c.d0 for c in sad.controls]
    )
    assert both.detail.strength == pytest.approx(0.25 * happy.detail.strength)
    assert both.name == "happy+sad"
    assert ps.combine([happy, sad], [0.0, 1.0]).detail is None
    assert ps.combine([]).controls == ()
    with pytest.raises(ValueError, match="2 expressions but 1 weights"):
        ps.combine([happy, sad], [1.0])


# --------------------------------------------------------------------------- laws


def _fold_report(controls, shape):
    """find_folds on the box the vectors reach (every pixel centre; fast on a face crop)."""
    reach = max(6 * max(c.sigma, c.sigma_q) for c in controls)
    xs, ys = [c.x for c in controls], [c.y for c in controls]
    x0, y0 = max(0, int(min(xs) - reach)), max(0, int(min(ys) - reach))
    x1, y1 = min(shape[1], int(max(xs) + reach) + 1), min(shape[0], int(max(ys) + reach) + 1)
    shifted = [c.replace(x=c.x - x0, y=c.y - y0) for c in controls]
    return find_folds(shifted, (y1 - y0, x1 - x0), step=1.0)


@pytest.mark.parametrize("face", FACES)
def test_every_preset_is_fold_free_and_symmetric(face):
    _, image, points = _face(face)
    height, width = image.shape[:2]
    flipped_points = mirror_landmarks(points, width)
    for name in BUNDLED:
        preset = ps.load_preset(name)
        controls = preset.place(points, use_detail=False).controls
        if not controls:
            continue
        report = _fold_report(controls, (height, width))
        assert not report.folds and report.min_det > 0.05, (name, report.describe(controls))
        # a flipped face with flipped landmarks gets the flipped vectors (the one-sided
        # contempt, R12A+R14A, those of its left-side twin L12A+L14A)
        if name == "contempt":
            from elasticgl.face.action_units import parse_units
            from elasticgl.face.unit_expressions import compose

            twin = compose(parse_units(["L12A", "L14A"]))
            controls = twin.place(points, use_detail=False).controls
        mirrored = [
            ControlVector(
                width - c.x,
                c.y,
                c.sigma,
                c.d0,
                angle=180.0 - c.theta,
                sigma_q=c.sigma_q,
            )
            for c in controls
        ]
        flipped = preset.place(flipped_points, use_detail=False).controls
        assert np.allclose(
            _vectors_as_rows(flipped), _vectors_as_rows(mirrored), atol=1e-6, rtol=0
        ), name


def test_scale_invariance_of_placement():
    image_path, _, points = _face("hopper")
    for name in ("happy", "surprise", "sad"):
        preset = ps.load_preset(name)
        one = preset.place(points, image_path=image_path)
        two = preset.place(points * 2.0, image_path=image_path)
        for a, b in zip(one.controls, two.controls, strict=True):
            assert (2 * a.x, 2 * a.y, 2 * a.sigma, 2 * a.sigma_q, 2 * a.d0) == pytest.approx(
                (b.x, b.y, b.sigma, b.sigma_q, b.d0), rel=1e-9
            )
            assert a.direction == pytest.approx(b.direction, abs=1e-12)
    one = ps.load_preset("happy").place(points, image_path=image_path).detail
    two = ps.load_preset("happy").place(points * 2.0, image_path=image_path).detail
    assert (two.levels, two.first_level) == (one.levels + 1, one.first_level + 1)
    for a, b in zip(one.regions, two.regions, strict=True):
        assert np.allclose(2 * a.polygon, b.polygon) and b.feather == pytest.approx(2 * a.feather)


# --------------------------------------------------------------------------- renders


def _downscale2(image: np.ndarray) -> np.ndarray:
    h, w = image.shape[0] // 2, image.shape[1] // 2
    blocks = image[: 2 * h, : 2 * w].astype(np.float64).reshape(h, 2, w, 2, -1)
    return blocks.mean(axis=(1, 3))


def _face_crop(name: str, size: int = 192):
    """A square crop around the face (even size and offsets), its landmarks moved with it."""
    _, image, points = _face(name)
    centre = points.mean(axis=0)
    x0 = int(centre[0] - size / 2) // 2 * 2
    y0 = int(centre[1] - size / 2) // 2 * 2
    crop = np.ascontiguousarray(image[y0 : y0 + size, x0 : x0 + size])
    return crop, points - [x0, y0]


@pytest.mark.gl
def test_intensity_zero_is_the_identity(gl):
    image_path, image, points = _face("hopper")
    for name in ("happy", "surprise"):
        placed = ps.load_preset(name).place(points, intensity=0.0, image_path=image_path)
        assert all(c.d0 == 0.0 for c in placed.controls)
        out = gl.render(image, placed.controls, detail=placed.detail)
        assert np.array_equal(out, image), name


@pytest.mark.gl
@pytest.mark.parametrize("face", FACES)
def test_every_preset_renders_on_both_faces(gl, face):
    from elasticgl.core.reference import displacement

    image_path, image, points = _face(face)
    height, width = image.shape[:2]
    grid = np.stack(np.meshgrid(np.arange(2.0, width, 4), np.arange(2.0, height, 4)), -1)
    grid = grid.reshape(-1, 2)
    for name in BUNDLED:
        placed = ps.load_preset(name).place(points, image_path=image_path)
        out = gl.render(image, placed.controls, detail=placed.detail)
        assert out.shape == image.shape and out.dtype == np.uint8
        if name == "neutral":
            assert np.array_equal(out, image)
            continue
        assert np.abs(out.astype(int) - image).max() > 40, name
        # the vectors move the face only: under 0.5 px outside the landmarks' box grown by
        # 0.8 IOD at the sides and 1 IOD above (the brows' reach up the forehead) and below
        # (a dropped jaw moves the chin's underside)
        moved = np.abs(displacement(grid, placed.controls)).max(axis=1) > 0.5
        iod = placed.frame.s
        (lo_x, lo_y), (hi_x, hi_y) = points.min(axis=0), points.max(axis=0)
        inside = (
            (grid[:, 0] > lo_x - 0.8 * iod)
            & (grid[:, 0] < hi_x + 0.8 * iod)
            & (grid[:, 1] > lo_y - 1.0 * iod)
            & (grid[:, 1] < hi_y + 1.0 * iod)
        )
        assert moved.any() and not (moved & ~inside).any(), name


@pytest.mark.gl
def test_scale_invariance_of_renders(gl):
    # The half-size face is the full one box-averaged. "Warp, then average" and "average,
    # then warp" differ where bilinear resampling meets detail finer than 2 px (glasses
    # rims, wrinkles), so both are compared one more 2x average down. Measured on llvmpipe
    # for happy / surprise / anger: mean 0.8 / 1.2 / 0.6 grey levels, 99th percentile
    # 5.9 / 8.8 / 5.7, while the expression itself changes the face by 8.9 / 16.6 / 3.8 on
    # average. Bounds: mean < 1.6, 99th percentile < 11, mean < 0.35 x the change.
    crop, points = _face_crop("hopper", 224)
    small, small_points = _downscale2(crop).round().astype(np.uint8), points / 2.0
    for name in ("happy", "surprise", "anger"):
        preset = ps.load_preset(name)
        big_out = gl.warp(crop, preset.place(points, use_detail=False).controls)
        small_out = gl.warp(small, preset.place(small_points, use_detail=False).controls)
        diff = np.abs(_downscale2(_downscale2(big_out)) - _downscale2(small_out))
        change = np.abs(_downscale2(small_out) - _downscale2(small)).mean()
        assert diff.mean() < 1.6 and np.percentile(diff, 99) < 11, (name, diff.mean())
        assert diff.mean() < 0.35 * change, (name, diff.mean(), change)


@pytest.mark.gl
def test_mirror_symmetry_of_renders(gl):
    # Tolerance: the flipped render samples the same source pixels at mirrored positions;
    # differences come only from float rounding of the field and the inverse (< 1 level).
    crop, points = _face_crop("astronaut", 160)
    width = crop.shape[1]
    flipped = np.ascontiguousarray(crop[:, ::-1])
    flipped_points = mirror_landmarks(points, width)
    for name in ("sad", "fear", "disgust"):
        preset = ps.load_preset(name)
        out = gl.warp(crop, preset.place(points, use_detail=False).controls)
        out_flipped = gl.warp(flipped, preset.place(flipped_points, use_detail=False).controls)
        diff = np.abs(out_flipped[:, ::-1].astype(int) - out)
        assert diff.max() <= 2 and diff.mean() < 0.05, (name, diff.max(), diff.mean())


# --------------------------------------------------------------------------- errors


BAD = [
    ('version = 1\nname = = "t"\n', "TOML syntax error: .*line 2"),
    (HEADER + "colour = 3\n", "unknown key 'colour'"),
    ('name = "t"\ndescription = "d"\n', "missing key 'version'"),
    ('version = 2\nname = "t"\ndescription = "d"\n', "'version' must be 1, got 2"),
    ('version = 1\ndescription = "d"\n', "missing key 'name'"),
    ('version = 1\nname = "t"\n', "missing key 'description'"),
    ('version = 1\nname = "t"\ndescription = "two\\nlines"\n', "'description' must be one line"),
    ('version = 1\nname = ""\ndescription = "d"\n', "'name' must be a non-empty string"),
    (HEADER + "vector = 3\n", "'vector' must be an array of tables"),
    (HEADER + VECTOR + "wobble = 1\n", r"vector #1: unknown key 'wobble' \(allowed: anchor"),
    (HEADER + VECTOR.replace("anchor = 48", "anchor = 68"), "index 68 is out of range"),
    (HEADER + VECTOR.replace("anchor = 48", "anchor = -1"), "index -1 is out of range"),
    (HEADER + VECTOR.replace("anchor = 48", "anchor = [48, 99]"), "index 99 is out of range"),
    (HEADER + VECTOR.replace("anchor = 48", "anchor = { 70 = 1.0 }"), "70 is out of range"),
    (HEADER + VECTOR.replace("anchor = 48", "anchor = { a = 1.0 }"), "must be landmark indices"),
    (HEADER + VECTOR.replace("anchor = 48", "anchor = { 48 = 0.0 }"), "must sum to more than 0"),
    (HEADER + VECTOR.replace("anchor = 48", 'anchor = "48"'), "must be an integer 0-67"),
    (HEADER + VECTOR.replace("anchor = 48", "anchor = 4.5"), "must be an integer 0-67"),
    (HEADER + VECTOR.replace("anchor = 48", "anchor = []"), "at least one landmark"),
    (HEADER + VECTOR.replace("anchor = 48\n", ""), "missing key 'anchor'"),
    (HEADER + VECTOR.replace("sigma = 0.2", "sigma = 0.0"), "'sigma' must be > 0"),
    (HEADER + VECTOR.replace("d0 = 0.1", "d0 = -0.1"), "'d0' must be >= 0"),
    (HEADER + VECTOR.replace("d0 = 0.1", "d0 = nan"), "'d0' must be finite"),
    (HEADER + VECTOR.replace("d0 = 0.1", 'd0 = "big"'), "'d0' must be a number"),
    (HEADER + VECTOR + "sigma_q = -1.0\n", "'sigma_q' must be > 0"),
    (HEADER + VECTOR + "toward = 54\n", "give only one of 'angle'"),
    (HEADER + VECTOR.replace("angle = 150.0\n", ""), "give a direction"),
    (HEADER + VECTOR.replace("angle = 150.0", "toward = 80"), "'toward' landmark index 80"),
    (HEADER + VECTOR.replace("angle = 150.0", "toward = 48"), "is the vector's own point"),
    (HEADER + VECTOR + "toward_offset = [0.0, 1.0]\n", "'toward_offset' needs 'toward'"),
    (HEADER + VECTOR + "offset = [1.0]\n", r"'offset' must be \[dx, dy\]"),
    (HEADER + VECTOR + "mirror = 1\n", "'mirror' must be true or false"),
    (HEADER + VECTOR + "goal = 8\n", "give exactly one of 'd0'"),
    (HEADER + VECTOR + "reach = 0.5\n", "'reach' needs 'goal'"),
    (HEADER + VECTOR.replace("d0 = 0.1", "goal = 8\nreach = 0.0"), "'reach' must be > 0"),
    (HEADER + VECTOR.replace("d0 = 0.1", "goal = 90"), "'goal' landmark index 90"),
    (HEADER + VECTOR + "label = 3\n", "'label' must be a one-line string"),
    (HEADER + "detail = 1\n", r"\[detail\]: must be a table"),
    (HEADER + "[detail]\nlevels = 2\n", r"give at least one \[\[detail.region\]\]"),
    (HEADER + "[detail]\nblur = 2\n", r"\[detail\]: unknown key 'blur'"),
    (HEADER + '[detail]\nphoto = "nope.png"\n', "is neither a bundled face"),
    (HEADER + '[detail]\nlandmarks = "p.json"\n', "'landmarks' needs 'photo'"),
    (HEADER + "[detail]\nlevels = 0\n", "'levels' must be an integer 1-8"),
    (HEADER + "[detail]\nlevels = 2\nfirst_level = 2\n", "'first_level' must be an integer 0-1"),
    (HEADER + '[detail]\nmode = "hsv"\n', "'mode' must be one of rgb, luma"),
    (HEADER + "[detail]\nstrength = -1\n", "'strength' must be >= 0"),
    (HEADER + "[detail]\n[[detail.region]]\npoints = [1, 2]\n", "at least 3 polygon points"),
    (HEADER + "[detail]\n[[detail.region]]\npoints = [1, 2, 99]\n", "point #3: .*99 is out"),
    (
        HEADER + "[detail]\n[[detail.region]]\npoints = [1, 2, { anchor = 3, off = 1 }]\n",
        "point #3: unknown key 'off'",
    ),
    (HEADER + "[detail]\n[[detail.region]]\npoints = [1, 2, 3]\nx = 1\n", "unknown key 'x'"),
]


@pytest.mark.parametrize(("text", "message"), BAD)
def test_loading_errors_are_one_line_and_name_the_file(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(UserError) as info:
        ps.load_preset(path)
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith(str(path)), text
    assert re.search(message, text), text


def test_unreadable_preset_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(UserError, match="cannot read preset file"):
        ps.load_preset(path)


def test_region_degenerate_on_this_face(tmp_path):
    text = (
        HEADER
        + VECTOR
        + '[detail]\nphoto = "astronaut"\n[[detail.region]]\npoints = [27, 27, 28]\n'
    )
    preset = ps.load_preset(_write(tmp_path, text))
    _, _, points = _face("hopper")
    with pytest.raises(UserError, match=r"region #1 on this face: is degenerate"):
        preset.place(points)


def _model_moves(preset: str, face: str) -> dict[str, float]:
    """How far the preset moves a bundled face's features at intensity 1, in IOD (up and
    apart positive), from the warp's own maps at the input's landmarks: each point moved
    by the sheet of its side where the mouth opens, else by the one-sided field."""
    from elasticgl.core.reference import displacement
    from elasticgl.face import mouth_shape as msh
    from elasticgl.face.mouth import moved_landmarks

    _, _, pts = _face(face)
    placed = ps.load_preset(preset).place(pts, use_detail=False, mouth=True)
    both, layer = msh.opened_layer(
        pts, placed.controls, placed.sides, placed.jaw, close=placed.close
    )
    if layer is None:
        moved = pts + displacement(pts, placed.controls)
    else:
        moved = moved_landmarks(pts, both, layer)
    iod = float(np.linalg.norm(pts[36:42].mean(axis=0) - pts[42:48].mean(axis=0)))

    def up(idx: list[int]) -> float:
        return float(-(moved[idx, 1] - pts[idx, 1]).mean() / iod)

    def apart(a: int, b: int) -> float:
        return float((np.linalg.norm(moved[b] - moved[a]) - np.linalg.norm(pts[b] - pts[a])) / iod)

    return {
        "upper_lid": up([37, 38, 43, 44]),
        "lower_lid": up([40, 41, 46, 47]),
        "inner_brow": up([21, 22]),
        "brows_apart": apart(21, 22),
        "mouth_width": apart(48, 54),
        "chin": up([8]),
    }


@pytest.mark.parametrize("face", FACES)
def test_surprise_and_fear_read_apart(face):
    """Surprise widens the eyes (the upper lids rise at least 0.07 IOD, so the white shows
    above the iris, and the lower lids do not rise) and narrows the mouth to an oval; fear
    draws the raised brows together, tenses the lower lids against surprise's and stretches
    the lips sideways. Measured on the warp's own maps (0.035 IOD of lid rise before the
    surprise preset took AU5 at E)."""
    surprise, fear = _model_moves("surprise", face), _model_moves("fear", face)
    assert surprise["upper_lid"] >= 0.07 and surprise["lower_lid"] <= 0.0
    assert surprise["mouth_width"] <= -0.05
    assert fear["upper_lid"] >= 0.07 and fear["inner_brow"] >= 0.1
    assert fear["brows_apart"] <= -0.1 <= surprise["brows_apart"]
    assert fear["lower_lid"] >= surprise["lower_lid"] + 0.01
    assert fear["mouth_width"] >= 0.1


@pytest.mark.parametrize("face", FACES)
def test_anger_lowers_the_brows_hard_and_sad_raises_the_chin(face):
    """Anger's inner brows come down at least 0.18 IOD and together (AU4 alone: 0.15);
    sad's chin rises (AU17) while its inner brows go up (AU1)."""
    anger, sad = _model_moves("anger", face), _model_moves("sad", face)
    assert anger["inner_brow"] <= -0.18 and anger["brows_apart"] <= -0.1
    assert sad["chin"] >= 0.02 and sad["inner_brow"] >= 0.1

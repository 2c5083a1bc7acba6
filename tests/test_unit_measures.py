"""What a warp itself does to a face (elasticgl.face.unit_measures): the moved landmarks, the
share of an eye opening left showing (against the area of the polygon mapped through the
forward field), and the closed-eye units' ``[unit.own_check]``."""

from __future__ import annotations

import numpy as np
import pytest

from elasticgl.core.controls import ControlVector
from elasticgl.core.reference import displacement
from elasticgl.errors import UserError
from elasticgl.face import action_units as au
from elasticgl.face import unit_expressions as ue
from elasticgl.face import unit_measures as um
from elasticgl.face.landmarks import bundled_faces, load_landmarks
from elasticgl.face.measures import CheckReport, check_expression


def _face(name: str) -> np.ndarray:
    return load_landmarks(bundled_faces()[name][1])


def _controls(code: str, points: np.ndarray) -> list[ControlVector]:
    return list(ue.compose(au.parse_units([code])).place(points, use_detail=False).controls)


def _mapped_area_ratio(points: np.ndarray, controls, eye: str) -> float:
    """Independent reference: the shoelace area of the eye polygon's outline (densely
    resampled, 200 points an edge) carried by the forward map, over the polygon's own."""
    polygon = points[um.EYES[eye]]
    t = np.linspace(0.0, 1.0, 200, endpoint=False)[:, None]
    outline = np.concatenate(
        [a + t * (b - a) for a, b in zip(polygon, np.roll(polygon, -1, axis=0), strict=True)]
    )

    def area(p: np.ndarray) -> float:
        x, y = p[:, 0], p[:, 1]
        return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))

    return area(outline + displacement(outline, controls)) / area(polygon)


def test_moved_landmarks_follow_the_forward_field():
    points = _face("hopper")
    controls = _controls("43", points)
    moved = um.moved_landmarks(points, controls)
    np.testing.assert_allclose(moved - points, displacement(points, controls), atol=1e-9)
    assert moved[37, 1] > points[37, 1] + 1.0  # the upper lid comes down


@pytest.mark.parametrize("face", ["hopper", "astronaut"])
@pytest.mark.parametrize("code", ["43", "5", "46"])
def test_opening_shown_is_the_mapped_opening_area(face, code):
    # The area change of a fold-free map integrated over the polygon equals the area of the
    # mapped polygon; 4 x 4 samples a pixel leave under 2 % of quantisation on these eyes.
    points = _face(face)
    controls = _controls(code, points)
    for eye in ("right", "left"):
        shown = um.opening_shown(points, controls, eye=eye)
        assert shown == pytest.approx(_mapped_area_ratio(points, controls, eye), abs=0.02)


def test_an_eye_nothing_moves_shows_all_its_opening():
    points = _face("hopper")
    assert um.opening_shown(points, [], eye="right") == 1.0
    assert um.opening_shown(points, _controls("12", points), eye="left") == pytest.approx(1.0)
    with pytest.raises(ValueError, match="eye must be"):
        um.opening_shown(points, [], eye="middle")


@pytest.mark.parametrize("face", ["hopper", "astronaut"])
def test_lid_units_pass_their_own_check_and_a_weak_or_open_lid_fails(face):
    points = _face(face)
    lib = au.load_library()
    for number in (43, 45, 6, 7):
        check = lib.unit(number).own_requirements(None)
        assert check.opening and check.requirements
        passed, text = check.judge(points, _controls(str(number), points))
        assert passed, text
        # at a trace intensity the lids hardly move: the own check must see it
        assert not check.judge(points, _controls(f"{number}A", points))[0]
        assert not check.judge(points, _controls("5", points))[0]
        assert not check.judge(points, [])[0]


def test_closing_is_stronger_than_narrowing():
    # 43 closes the eye, 6 and 7 narrow it: 43's own check asks more than 6's and 7's hold
    points = _face("hopper")
    check = au.load_library().unit(43).own_requirements(None)
    for code in ("6", "7"):
        assert not check.judge(points, _controls(code, points))[0]


def test_the_wink_is_judged_on_its_own_eye():
    points = _face("hopper")
    unit = au.load_library().unit(46)
    right, left = unit.own_requirements(None), unit.own_requirements("L")
    assert [eye for eye, _ in right.opening] == ["right"]
    assert [eye for eye, _ in left.opening] == ["left"]
    assert right.judge(points, _controls("46", points))[0]
    assert left.judge(points, _controls("L46", points))[0]
    assert not right.judge(points, _controls("L46", points))[0]


def test_one_side_of_a_closed_eye_unit_keeps_that_eye():
    check = au.load_library().unit(43).own_requirements("R")
    assert [eye for eye, _ in check.opening] == ["right"]
    assert [r.measure for r in check.requirements] == ["eye_aperture_right"]


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"opening_shown": 1.5}, "'opening_shown' must be a share in"),
        ({"opening_shown_left": True}, "'opening_shown_left' must be a share in"),
        ({}, "at least one measure"),
        ({"eye_gap": -0.1}, "unknown measure 'eye_gap'"),
    ],
)
def test_own_check_errors_name_the_key(table, message):
    with pytest.raises(UserError, match=message):
        um.parse_own_check(table, where="units.toml: unit #1 (AU43): [own_check]")


def test_an_own_check_in_a_library_file_names_the_file(tmp_path):
    path = tmp_path / "units.toml"
    unit = (
        'version = 1\n[[unit]]\nnumber = 43\nname = "Eyes Closed"\nregion = "eyes"\n'
        'moves = "lids down"\n[[unit.vector]]\nanchor = [37, 38]\nangle = 270.0\n'
        "sigma = 0.08\nd0 = 0.05\nmirror = true\n[unit.own_check]\n"
    )
    path.write_text(unit + "eye_aperture = -0.05\nopening_shown = 0.6\n", encoding="utf-8")
    (parsed,) = au.load_library(path)
    assert parsed.own_check.opening == (("right", 0.6), ("left", 0.6))
    path.write_text(unit + "opening_shown = 0\n", encoding="utf-8")
    with pytest.raises(UserError, match=r"unit #1 \(AU43\): \[own_check\]: 'opening_shown'") as e:
        au.load_library(path)
    assert str(path) in str(e.value) and "\n" not in str(e.value)


def _report(points: np.ndarray, rendered: np.ndarray, preset) -> CheckReport:
    return check_expression(points, rendered, preset.check, preset=preset.name)


def test_with_own_checks_judge_the_lid_measures_by_the_warp():
    points = _face("hopper")
    preset = ue.compose(au.parse_units(["43", "12"]))
    controls = list(preset.place(points, use_detail=False).controls)
    shut = points.copy()
    shut[[37, 38, 43, 44], 1] += 20.0  # a detector that reads the lids shut...
    shut[[48, 54], 1] -= 10.0  # ...and the corners raised
    # the warp closes the lids: 43's own check judges eye_aperture, 12 stays dlib's
    report = au.with_own_checks(_report(points, points, preset), preset, points, controls)
    assert [o.unit for o in report.own] == ["AU43"] and report.own[0].passed
    assert set(report.own[0].measures) == {"eye_aperture_right", "eye_aperture_left"}
    assert not report.passed and not report.dlib_passed  # dlib: no smile (points unmoved)
    assert [r.measure for r in report.failures] == [
        "mouth_corner_rise_right",
        "mouth_corner_rise_left",
    ]
    # dlib reads both, but the warp has no vectors: the own check fails the render
    report = au.with_own_checks(_report(points, shut, preset), preset, points, [])
    assert report.dlib_passed and not report.passed and not report.own[0].passed
    # at C the check scales as [check] does: the amount and the closure both at 0.6
    preset_c = ue.compose(au.parse_units(["43C"]))
    scaled = au.load_library().unit(43).own_requirements(None).scaled(0.6)
    assert scaled.requirements[0].amount == pytest.approx(-0.03)
    assert dict(scaled.opening)["right"] == pytest.approx(1 - 0.4 * 0.6)
    controls_c = list(preset_c.place(points, use_detail=False).controls)
    assert au.with_own_checks(_report(points, shut, preset_c), preset_c, points, controls_c).passed
    # below the check's least intensity (A) nothing is asked, so nothing is judged
    preset_a = ue.compose(au.parse_units(["43A"]))
    assert not au.with_own_checks(_report(points, shut, preset_a), preset_a, points, []).own

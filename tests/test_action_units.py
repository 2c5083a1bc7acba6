"""FACS action units: the bundled library and its format, unit codes and intensities, the
sides (L/R), the composition rules, and each unit fold-free on the bundled faces."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from elasticgl.core.controls import ControlVector
from elasticgl.core.folds import find_folds
from elasticgl.core.reference import displacement
from elasticgl.errors import UserError
from elasticgl.face import action_units as au
from elasticgl.face import unit_expressions as ue
from elasticgl.face.frame import CANONICAL_SHAPE
from elasticgl.face.landmarks import bundled_faces, load_landmarks, mirror_landmarks
from elasticgl.io.images import read_image

#: The units issue 24 asks for.
REQUIRED = (1, 2, 4, 5, 6, 7, 9, 10, 11, 12, 14, 15, 16, 17, 18, 20, 22, 23, 24, 25, 26, 27,
            28, 43, 45, 46, 61, 62, 63, 64)  # fmt: skip
#: A face of 100 px IOD on which the canonical units are measured.
FACE = CANONICAL_SHAPE * 100.0 + np.array([300.0, 200.0])


def _field(preset, points=FACE, probe=None) -> np.ndarray:
    """The displacement (pixels) of ``preset`` placed on ``points`` at ``probe`` points."""
    controls = preset.place(points, pose=False, use_detail=False).controls
    where = points if probe is None else probe
    if not controls:
        return np.zeros_like(where)
    return displacement(where, controls)


def _grid() -> np.ndarray:
    ys, xs = np.mgrid[60:420:6, 160:440:6]
    return np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64) + 0.5


# --------------------------------------------------------------------------- the library


def test_the_bundled_library_has_every_required_unit():
    lib = au.load_library()
    assert set(REQUIRED) <= set(lib.units)
    assert lib.path == au.library_path() and lib.path.parent.parent.name == "presets"
    for unit in lib:
        assert unit.name and unit.region and unit.moves and unit.vectors
        assert len(unit.features) == len(unit.vectors)
    assert lib.unit(12).name == "Lip Corner Puller" and lib.unit(46).one_sided
    assert all(lib.unit(n).unsided and lib.unit(n).region == "gaze" for n in (61, 62, 63, 64))
    lines = au.unit_names(lib)
    assert len(lines) == len(lib) and lines[0].startswith("AU1 ")
    assert "Inner Brow Raiser" in lines[0]


def test_the_library_is_not_listed_as_a_preset():
    from elasticgl.face.presets import bundled_preset_names

    assert "action_units" not in bundled_preset_names()


def _library(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "units.toml"
    path.write_text(text, encoding="utf-8")
    return path


UNIT = (
    'version = 1\n[[unit]]\nnumber = 12\nname = "Lip Corner Puller"\nregion = "mouth"\n'
    'moves = "corners up"\n[[unit.vector]]\nfeature = "mouth_corner"\nanchor = 48\n'
    "angle = 145.0\nsigma = 0.2\nd0 = 0.1\nmirror = true\n"
)


def test_a_minimal_library_parses(tmp_path):
    lib = au.load_library(_library(tmp_path, UNIT))
    (unit,) = lib
    assert unit.number == 12 and unit.features == ("mouth_corner",) and not unit.check
    assert unit.vectors[0].mirror and unit.vectors[0].d0 == 0.1


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("number = 12", "number = 0"), "'number' must be a FACS unit number 1-999, got 0"),
        (("region", "colour"), "unknown key 'colour'"),
        (('feature = "mouth_corner"', 'feature = "mouth corner"'), "'feature' must be a name"),
        (("anchor = 48", "anchor = 68"), "vector #1: 'anchor' landmark index 68 is out of range"),
        (("d0 = 0.1", "d0 = -0.1"), "vector #1: 'd0' must be >= 0"),
        (("version = 1", "version = 2"), "'version' must be 1, got 2"),
    ],
)
def test_library_errors_name_the_file_and_field(tmp_path, change, message):
    path = _library(tmp_path, UNIT.replace(*change))
    with pytest.raises(UserError, match=message) as info:
        au.load_library(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("rule", "message"),
    [
        ('units = [12, 15]\nfeature = "mouth_corner"\nmode = "sum"', "names AU15, which this"),
        ('units = [12]\nfeature = "mouth_corner"\nmode = "sum"', "two or more different"),
        ('units = [12, 13]\nfeature = "x"\nmode = "sum"', "names AU13"),
        ('units = [12, 6]\nfeature = "lips"\nmode = "sum"', "AU12 has no vector with feature"),
        ('units = [12, 6]\nfeature = "mouth_corner"\nmode = "avg"', "'mode' must be one of"),
    ],
)
def test_rule_errors(tmp_path, rule, message):
    six = UNIT.replace("version = 1\n", "").replace("12", "6")
    text = UNIT + six + "[[rule]]\n" + rule + '\nwhy = "test"\n'
    with pytest.raises(UserError, match=message):
        au.load_library(_library(tmp_path, text))


# --------------------------------------------------------------------------- codes


@pytest.mark.parametrize(
    ("text", "number", "side", "intensity"),
    [
        ("12", 12, None, 1.0),
        ("AU12", 12, None, 1.0),
        ("au6c", 6, None, 0.6),
        ("6:C", 6, None, 0.6),
        ("R12A", 12, "R", 0.2),
        ("L14:0.3", 14, "L", 0.3),
        ("5B", 5, None, 0.4),
        ("26:0", 26, None, 0.0),
        ("46", 46, None, 1.0),
    ],
)
def test_unit_codes(text, number, side, intensity):
    spec = au.parse_unit(text)
    assert (spec.number, spec.side, spec.intensity) == (number, side, intensity)


def test_codes_print_back_in_facs_style():
    specs = au.parse_units(["R12A", "R14:0.2", "6", "5:0.4", "15:0.33"])
    assert au.format_units(specs) == "R12A+R14A+6+5B+15:0.33"
    assert [s.key for s in specs] == ["R12", "R14", "6", "5", "15"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("13", r"--au 13: unknown action unit 13 \(known: 1, 2, 4, 5, .*'elasticgl aus' lists"),
        ("12:1.5", r"intensity 1.5 is out of range \(a number in \[0, 1\] or a FACS letter A-E"),
        ("12:-0.1", "intensity -0.1 is out of range"),
        ("12:F", "intensity 'F' must be a number in"),
        ("12C:0.5", "give the intensity once"),
        ("X12", r"not an action unit code \(allowed: \[L\|R\]NUMBER\[A-E\]\[:INTENSITY\]"),
        ("R61", "AU61 has no left/right variants"),
        ("12:nan", "out of range"),
    ],
)
def test_bad_codes_are_one_line_errors_listing_what_is_allowed(text, message):
    with pytest.raises(UserError, match=message) as info:
        au.parse_unit(text)
    assert "\n" not in str(info.value)


def test_a_unit_may_be_given_once_per_side():
    assert len(au.parse_units(["R12", "L12:0.3"])) == 2
    with pytest.raises(UserError, match="AU12 is given twice for one side"):
        au.parse_units(["12", "L12"])


# --------------------------------------------------------------------------- sides


@pytest.mark.parametrize("number", [n for n in REQUIRED if n < 61 and n != 46])
def test_both_sides_add_up_to_the_unit_and_l_mirrors_r(number):
    """R + L is the bilateral unit (a midline vector at half d0 on each); and L is the mirror
    image of R: placed on mirrored landmarks, R gives L's vectors mirrored."""
    lib = au.load_library()
    both = ue.compose([au.UnitSpec(number)], library=lib)
    right = ue.compose([au.UnitSpec(number, "R")], library=lib)
    left = ue.compose([au.UnitSpec(number, "L")], library=lib)
    grid = _grid()
    np.testing.assert_allclose(
        _field(right, probe=grid) + _field(left, probe=grid),
        _field(both, probe=grid),
        atol=1e-9,
        rtol=0,
    )
    assert np.abs(_field(right, probe=grid)).max() > 0.5  # it moves something
    width = 600.0
    flipped = mirror_landmarks(FACE, width)
    a = right.place(flipped, pose=False).controls
    b = left.place(FACE, pose=False).controls
    mirrored = [
        ControlVector(width - c.x, c.y, c.sigma, c.d0, angle=180.0 - c.theta, sigma_q=c.sigma_q)
        for c in b
    ]
    rows = lambda cs: np.array(sorted((c.x, c.y, *c.direction, c.sigma, c.d0) for c in cs))  # noqa: E731
    np.testing.assert_allclose(rows(a), rows(mirrored), atol=1e-6, rtol=0)


@pytest.mark.parametrize("code", ["R12", "R15", "R4", "R20", "R2", "R6"])
def test_a_one_sided_code_moves_only_its_side(code):
    """The subject's right is the image's left: 0.3 IOD past the midline only the tails of
    the vectors move, at under a tenth of the near side's motion."""
    grid = _grid()
    moved = np.hypot(*_field(ue.compose(au.parse_units([code])), probe=grid).T)
    near, far = moved[grid[:, 0] < 300 - 30], moved[grid[:, 0] > 300 + 30]
    assert near.max() > 2.0 and far.max() < 0.1 * near.max(), (near.max(), far.max())


def test_wink_is_the_right_eye_and_l46_the_left():
    grid = _grid()
    right = _field(ue.compose(au.parse_units(["46"])), probe=grid)
    left = _field(ue.compose(au.parse_units(["L46"])), probe=grid)
    moved_r = grid[np.hypot(*right.T) > 0.5]
    moved_l = grid[np.hypot(*left.T) > 0.5]
    assert moved_r[:, 0].max() < 300 and moved_l[:, 0].min() > 300


def test_gaze_moves_both_irises_the_same_way():
    """Both irises the same way, on a face of 100 px IOD: sideways by more than 2.5 px; up
    and down by more than 1.5 px (toward a lid the field must fall to zero within the eye,
    which compresses the iris: a smaller shift keeps it fold-free and inside the eye)."""
    cases = (("61", (1, 0), 2.5), ("62", (-1, 0), 2.5), ("63", (0, -1), 1.5), ("64", (0, 1), 1.5))
    for code, direction, least in cases:
        centres = np.array([FACE[36:42].mean(axis=0), FACE[42:48].mean(axis=0)])
        d = _field(ue.compose(au.parse_units([code])), probe=centres)
        for v in d:
            assert np.dot(v, direction) > least, code
            assert abs(v[0] * direction[1] - v[1] * direction[0]) < 1e-6, code


# --------------------------------------------------------------------------- intensity, rules


def test_intensity_scales_every_displacement():
    """Intensity multiplies d0 (and a goal's reach and max_d0): the field scales with it."""
    grid = _grid()
    for code in ("12", "4", "15", "43", "26"):
        full = _field(ue.compose(au.parse_units([code])), probe=grid)
        part = _field(ue.compose(au.parse_units([f"{code}:0.35"])), probe=grid)
        np.testing.assert_allclose(part, 0.35 * full, atol=1e-9, rtol=0)
    assert not ue.compose(au.parse_units(["12:0"])).vectors


def test_units_on_different_features_add():
    grid = _grid()
    a, b = (ue.compose(au.parse_units([c])) for c in ("1", "12"))
    both = ue.compose(au.parse_units(["1", "12"]))
    np.testing.assert_allclose(
        _field(both, probe=grid), _field(a, probe=grid) + _field(b, probe=grid), atol=1e-9
    )


def test_12_and_15_sum_on_the_corners():
    grid = _grid()
    a, b = (ue.compose(au.parse_units([c])) for c in ("12", "15"))
    both = ue.compose(au.parse_units(["12", "15"]))
    np.testing.assert_allclose(
        _field(both, probe=grid), _field(a, probe=grid) + _field(b, probe=grid), atol=1e-9
    )


def _lid_vectors(preset) -> list:
    return [v for v in preset.vectors if v.label and "upper lid" in v.label]


def test_5_and_43_are_opposed_on_the_upper_lid():
    lib = au.load_library()
    equal = ue.compose(au.parse_units(["5", "43"]), library=lib)
    assert not _lid_vectors(equal)  # equal intensities: the lid stays
    stronger = ue.compose(au.parse_units(["43", "5B"]), library=lib)
    alone = ue.compose(au.parse_units(["43:0.6"]), library=lib)
    assert _lid_vectors(stronger) == _lid_vectors(alone)  # 43 at E minus 5 at B
    wide = ue.compose(au.parse_units(["5", "43A"]), library=lib)
    assert _lid_vectors(wide) == _lid_vectors(ue.compose(au.parse_units(["5D"]), library=lib))


def test_5_takes_the_upper_lid_from_7_and_6_or_7_the_lower_lid():
    lib = au.load_library()
    both = ue.compose(au.parse_units(["5", "7"]), library=lib)
    upper = [v for v in both.vectors if v.label == "upper lid"]
    assert upper and all(v.angle == 90.0 for v in upper)  # 5's raise, not 7's lowering
    lower = [v for v in ue.compose(au.parse_units(["6", "7C"]), library=lib).vectors]
    lids = [v for v in lower if v.label == "lower lid"]
    six = next(v for v in lib.unit(6).vectors if v.label == "lower lid")
    assert lids and all(v.sigma == six.sigma for v in lids)  # the stronger (6) only


def test_closing_units_never_stack_on_a_lid():
    lib = au.load_library()
    once = ue.compose(au.parse_units(["43"]), library=lib)
    twice = ue.compose(au.parse_units(["43", "45", "6", "7"]), library=lib)
    assert _lid_vectors(twice) == _lid_vectors(once)
    report = find_folds(twice.place(FACE, pose=False).controls, (600, 600), step=2.0)
    assert not report.folds


# --------------------------------------------------------------------------- checks


def test_composed_check_sides_intensity_and_conflicts():
    lib = au.load_library()
    one = au.composed_check(au.parse_units(["R12"]), lib)
    assert [r.measure for r in one] == ["mouth_corner_rise_right"]
    half = au.composed_check(au.parse_units(["12:0.5"]), lib)
    assert {r.measure: r.amount for r in half} == {
        "mouth_corner_rise_right": 0.015,
        "mouth_corner_rise_left": 0.015,
    }
    assert au.composed_check(au.parse_units(["12A"]), lib) == ()  # under the detector's noise
    assert au.composed_check(au.parse_units(["12", "15"]), lib) == ()  # opposite ways: dropped
    wink = au.composed_check(au.parse_units(["L46"]), lib)
    assert [r.measure for r in wink] == ["eye_aperture_left"]


def test_every_unit_but_gaze_and_11_declares_a_check():
    for unit in au.load_library():
        if unit.region == "gaze" or unit.number == 11:
            assert not unit.check
        else:
            assert unit.check, unit.number


# --------------------------------------------------------------------------- on faces


def _fold_report(controls, shape):
    """The fold check at every pixel, in the box where the vectors reach (5 sigma)."""
    reach = 5 * max(max(c.sigma, c.sigma_q) for c in controls)
    xs, ys = [c.x for c in controls], [c.y for c in controls]
    x0, y0 = max(0, int(min(xs) - reach)), max(0, int(min(ys) - reach))
    x1, y1 = min(shape[1], int(max(xs) + reach) + 1), min(shape[0], int(max(ys) + reach) + 1)
    shifted = [c.replace(x=c.x - x0, y=c.y - y0) for c in controls]
    return find_folds(shifted, (y1 - y0, x1 - x0), step=1.0)


@pytest.mark.parametrize("face", ["hopper", "astronaut"])
def test_every_unit_is_fold_free_on_the_bundled_faces(face):
    image_path, points_path = bundled_faces()[face]
    points = load_landmarks(points_path)
    shape = read_image(image_path).shape[:2]
    for unit in au.load_library():
        preset = ue.compose([au.UnitSpec(unit.number)])
        controls = preset.place(points, image_path=image_path).controls
        report = _fold_report(controls, shape)
        assert not report.folds, (unit.number, report.describe(controls))


# --------------------------------------------------------------------------- presets of units


def test_a_preset_written_as_units(tmp_path):
    """``units = [...]`` in a preset: the units' vectors first, then its own; its [check]
    is the units' when it has none; saving writes the units back, not their vectors."""
    from elasticgl.face.presets import load_preset, save_preset

    path = tmp_path / "smirk.toml"
    path.write_text(
        'version = 1\nname = "smirk"\ndescription = "a test"\nunits = ["R12", "6:0.5"]\n'
        "[[vector]]\nanchor = 8\nangle = 90.0\nsigma = 0.2\nd0 = 0.03\n",
        encoding="utf-8",
    )
    preset = load_preset(path)
    composed = au.composed_vectors(au.parse_units(["R12", "6:0.5"]))
    assert preset.units == ("R12", "6:0.5")
    assert preset.vectors[: len(composed)] == composed and len(preset.vectors) == len(composed) + 1
    assert preset.check == au.composed_check(au.parse_units(["R12", "6:0.5"]))
    again = tmp_path / "again.toml"
    save_preset(again, preset)
    text = again.read_text(encoding="utf-8")
    assert 'units = ["R12", "6:0.5"]' in text and text.count("[[vector]]") == 1
    assert load_preset(again).vectors == preset.vectors


def test_a_preset_with_a_bad_unit_names_the_file(tmp_path):
    from elasticgl.face.presets import load_preset

    path = tmp_path / "bad.toml"
    path.write_text('version = 1\nname = "b"\ndescription = "d"\nunits = ["13"]\n')
    with pytest.raises(UserError, match=r"bad.toml: 'units' 13: unknown action unit 13"):
        load_preset(path)
    path.write_text('version = 1\nname = "b"\ndescription = "d"\nunits = "12"\n')
    with pytest.raises(UserError, match="'units' must be a list of unit codes"):
        load_preset(path)


def test_nearest_units_recover_a_composition():
    specs, residual = ue.nearest_units(ue.compose(au.parse_units(["12C", "4", "R20:0.5"])))
    found = {(s.number, s.side): s.intensity for s in specs}
    assert found == pytest.approx({(4, None): 1.0, (12, None): 0.6, (20, "R"): 0.5}, abs=0.03)
    assert residual < 0.02
    assert ue.nearest_units(ue.compose(())) == ((), 0.0)


def test_aus_nearest_prints_the_codes(capsys):
    from elasticgl.apps.cli.command import main

    assert main(["aus", "--nearest", "happy"]) == 0
    assert capsys.readouterr().out.startswith("happy: 6+12  (residual 0%")


def test_units_on_a_preset_replace_its_own_per_side():
    from elasticgl.face.presets import load_preset

    specs = ue.merge_units(au.parse_units(["6", "12"]), au.parse_units(["L12:0.3", "15"]))
    assert au.format_units(specs) == "6+R12+L12:0.3+15"
    happy = load_preset("happy")
    half = ue.with_units(happy, ["12:0.5"])
    assert half.units == ("6", "12:0.5") and half.name == "happy+AU12:0.5"
    assert half.detail == happy.detail and half.path is None
    # happy's own vectors are those that only open the mouth (docs/mouth.md)
    own = tuple(v for v in half.vectors if not v.open_only)
    assert own == ue.compose(au.parse_units(["6", "12:0.5"])).vectors
    added = ue.with_units(happy, ["4"])  # only adds: happy's check and 4's
    assert set(added.check) == set(happy.check) | set(au.composed_check(au.parse_units(["4"])))
    plain = ue.with_units(load_preset("neutral"), ["12"])  # a vector-level preset: summed
    assert plain.vectors == ue.compose(au.parse_units(["12"])).vectors
    with pytest.raises(UserError, match="--au 13: unknown action unit 13"):
        ue.with_units(happy, ["13"])


# --------------------------------------------------------------------------- units that open


def test_opening_units_compose_one_jaw():
    lib = au.load_library()
    assert {u.number for u in lib if u.mouth is not None} == {25, 26, 27}
    jaw26, jaw27 = lib.unit(26).mouth.jaw, lib.unit(27).mouth.jaw
    assert lib.unit(25).mouth.jaw == 0.0 and 0.0 < jaw26 < jaw27
    assert au.composed_mouth(au.parse_units(["12", "4"])) is None
    assert au.composed_mouth(au.parse_units(["25"])).jaw == 0.0  # opens: the lips part
    assert au.composed_mouth(au.parse_units(["26:0.5"])).jaw == pytest.approx(jaw26 / 2)
    assert au.composed_mouth(au.parse_units(["R26"])).jaw == pytest.approx(jaw26 / 2)
    assert au.composed_mouth(au.parse_units(["26", "27B"])).jaw == pytest.approx(
        max(jaw26, 0.4 * jaw27)
    )
    assert au.composed_mouth(au.parse_units(["26:0"])) is None
    assert ue.compose(au.parse_units(["6", "26"])).mouth.jaw == pytest.approx(jaw26)
    with pytest.raises(UserError, match=r"AU26\): \[mouth\]: a unit takes only 'jaw'"):
        au.parse_library(
            {"version": 1, "unit": [{**_unit_table(26), "mouth": {"jaw": 0.1, "source": "auto"}}]},
            path=Path("lib.toml"),
        )


def _unit_table(number: int) -> dict:
    return {
        "number": number,
        "name": "a unit",
        "region": "jaw",
        "moves": "the jaw",
        "vector": [{"anchor": 8, "angle": 270.0, "sigma": 0.3, "d0": 0.1}],
    }


def test_opening_units_on_a_preset_take_the_larger_jaw():
    from elasticgl.face.presets import load_preset

    surprise = load_preset("surprise")
    jaw27 = au.load_library().unit(27).mouth.jaw
    assert surprise.mouth is not None and surprise.mouth.jaw < jaw27
    assert ue.with_units(surprise, ["27"]).mouth.jaw == pytest.approx(jaw27)
    assert ue.with_units(surprise, ["27A"]).mouth == surprise.mouth  # 0.2 x 27: smaller
    assert ue.with_units(load_preset("sad"), ["26"]).mouth.jaw == pytest.approx(
        au.load_library().unit(26).mouth.jaw
    )
    # a unit's jaw on a preset keeps the preset's least gap, its closing and its interior
    fear = load_preset("fear")
    opened = ue.with_units(fear, ["27"]).mouth
    assert fear.mouth is not None and fear.mouth.gap > 0 and fear.mouth.close > 0
    assert (opened.gap, opened.close, opened.source) == (
        fear.mouth.gap,
        fear.mouth.close,
        fear.mouth.source,
    )
    # a unit that does not open keeps the preset's own table (sad's closes a smiling start)
    sad = load_preset("sad")
    assert ue.with_units(sad, ["12"]).mouth == sad.mouth
    assert ue.with_units(load_preset("neutral"), ["12"]).mouth is None


def _opening(face: str, code: str, mouth: str = "auto") -> tuple[dict[str, float], object]:
    """The warp's own change of the inner-lip gap and the chin's drop (IOD) for ``code`` on
    a bundled face: the inner lips and the chin moved by their sheets (docs/mouth.md), or by
    the one-sided field when the mouth stays closed."""
    from elasticgl.core.mouth import sheet
    from elasticgl.expression import ExpressionRequest, build_expression
    from elasticgl.face.measures import measure

    image_path, points_path = bundled_faces()[face]
    points = load_landmarks(points_path)
    shape = read_image(image_path).shape
    request = ExpressionRequest(
        action_units=(code,), faces=(points,), use_detail=False, mouth=mouth
    )
    expr = build_expression(request, shape=shape)
    moved = points.copy()
    for side, idx in (("upper", [61, 62, 63]), ("lower", [65, 66, 67, 8])):
        if expr.mouth is None:
            d = displacement(points[idx], expr.controls)
            if expr.mobility is not None:
                cols, rows = points[idx, 0].astype(int), points[idx, 1].astype(int)
                d = d * expr.mobility[rows, cols][:, None]
        else:
            d, _ = sheet(points[idx], expr.controls, expr.mouth, side, mobility=expr.mobility)
        moved[idx] = points[idx] + d
    before, after = measure(points), measure(moved)
    return {k: after[k] - before[k] for k in ("mouth_opening", "jaw_drop")}, expr


@pytest.mark.parametrize("face", ["hopper", "astronaut"])
def test_25_26_27_open_the_mouth_and_26_drops_the_jaw(face):
    """Issue 24: 25 parts the lips, 26 drops the jaw >= 0.3 IOD at E, 27 further, through the
    mouth opening (the inner lips move apart on their sheets); neither sheet folds."""
    gap25, _ = _opening(face, "25")
    gap26, expr26 = _opening(face, "26")
    gap27, expr27 = _opening(face, "27")
    assert expr26.mouth is not None and expr26.mouth.jaw is not None
    assert gap25["mouth_opening"] >= 0.06 and abs(gap25["jaw_drop"]) < 0.01
    assert gap26["jaw_drop"] >= 0.3 and gap26["mouth_opening"] >= 0.2
    assert gap27["jaw_drop"] > gap26["jaw_drop"]
    assert gap27["mouth_opening"] > gap26["mouth_opening"]
    for expr in (expr26, expr27):
        assert not expr.fold_report.folds and not expr.mouth_folds.folds


@pytest.mark.parametrize("code", ["25", "26", "27"])
def test_mouth_closed_keeps_the_opening_units_closed(code):
    """``--mouth closed``: no mouth layer; the one-sided field moves the inner lips apart by
    less than the seam's closed gap (they stretch, they do not part)."""
    from elasticgl.core.mouth import CLOSED_GAP

    gap, expr = _opening("hopper", code, mouth="closed")
    assert expr.mouth is None
    opened, _ = _opening("hopper", code)
    assert gap["mouth_opening"] < CLOSED_GAP < opened["mouth_opening"]


#: Each gaze unit's direction on screen and its least iris shift at E (IOD).
GAZE = {61: ((1, 0), 0.025), 62: ((-1, 0), 0.025), 63: ((0, -1), 0.012), 64: ((0, 1), 0.012)}


@pytest.mark.parametrize("face", ["hopper", "astronaut"])
@pytest.mark.parametrize("number", sorted(GAZE))
def test_gaze_moves_nothing_outside_the_eyes(face, number):
    """Issue 24: the irises move inside the eyes and nothing outside them: outside the eye
    openings (the polygons 36-41, 42-47) the largest displacement is under 2 % of the
    largest inside, and the irises move the unit's way by a visible shift."""
    from elasticgl.face.detail import Region, rasterize_mask
    from elasticgl.face.frame import interocular_distance

    image_path, points_path = bundled_faces()[face]
    points = load_landmarks(points_path)
    shape = read_image(image_path).shape[:2]
    controls = ue.compose([au.UnitSpec(number)]).place(points, use_detail=False).controls
    iod = interocular_distance(points)
    inside = rasterize_mask(shape, [Region(points[36:42], 0.0), Region(points[42:48], 0.0)]) > 0.5
    lo = np.floor(points[17:48].min(axis=0) - 0.5 * iod).astype(int)
    hi = np.ceil(points[17:48].max(axis=0) + 0.5 * iod).astype(int)
    ys, xs = np.mgrid[lo[1] : hi[1], lo[0] : hi[0]]
    probe = np.stack([xs.ravel(), ys.ravel()], axis=1) + 0.5
    with np.errstate(under="ignore"):  # far Gaussian tails underflow to 0: harmless
        d = np.hypot(*displacement(probe, controls).T)
    mask = inside[ys.ravel(), xs.ravel()]
    assert d[~mask].max() < 0.02 * d[mask].max()
    centres = np.array([points[36:42].mean(axis=0), points[42:48].mean(axis=0)])
    direction, least = GAZE[number]
    shift = displacement(centres, controls) / iod
    along = shift @ np.array(direction, dtype=np.float64)
    across = shift @ np.array([-direction[1], direction[0]], dtype=np.float64)
    assert np.all(along >= least) and np.all(np.abs(across) < 0.01)

"""``elasticgl aus``: the unit list, the contact sheet, and their errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from elasticgl.apps.cli.command import main
from elasticgl.face.action_units import load_library
from elasticgl.face.landmarks import bundled_faces, load_landmarks
from elasticgl.face.contact_sheet import TILE
from elasticgl.io.images import read_image


@pytest.fixture(autouse=True)
def _underflow_is_harmless():
    """The fold check's far-field terms underflow to 0 (harmless; see test_cli_presets)."""
    with np.errstate(under="ignore"):
        yield


def _error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("elasticgl: error: ") and "Traceback" not in err
    return lines[0]


def test_aus_lists_number_name_and_region(capsys):
    assert main(["aus"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    lib = load_library()
    assert len(lines) == len(lib)
    for line, unit in zip(lines, lib, strict=True):
        assert line.split()[0] == f"AU{unit.number}"
        assert unit.name in line and line.rstrip().endswith(unit.region)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["aus", "photo.jpg"], "PHOTO needs --sheet OUT.png"),
        (["aus", "--units", "12"], "--units needs --sheet OUT.png"),
        (["aus", "--sheet", "s.png", "--units", "12,13"], "--units 13: unknown action unit 13"),
        (["aus", "--sheet", "s.png", "--intensity", "1.2"], "--intensity: intensity 1.2 is out"),
        (["aus", "--sheet", "s.gif"], "unknown output extension '.gif'"),
    ],
)
def test_aus_errors_are_one_line(capsys, tmp_path, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert message in _error_line(capsys)
    assert not list(tmp_path.iterdir())  # nothing written


@pytest.mark.gl
def test_aus_sheet_shows_each_unit_where_it_acts(tmp_path, capsys):
    """Tiles in order: the photo, then each unit; AU12 changes the mouth and not the eyes,
    L46 the image-right eye (the subject's left) and not the other eye or the mouth."""
    image_path, points_path = bundled_faces()["hopper"]
    image = read_image(image_path)[140:364, 150:374]
    points = load_landmarks(points_path) - [150, 140]
    Image.fromarray(image).save(tmp_path / "face.png")
    (tmp_path / "face.json").write_text(json.dumps({"landmarks": points.tolist()}))
    out = tmp_path / "sheet.png"
    argv = ["aus", str(tmp_path / "face.png"), "--landmarks", str(tmp_path / "face.json")]
    assert main([*argv, "--sheet", str(out), "--units", "12,L46", "--columns", "3", "-q"]) == 0
    assert capsys.readouterr().err == ""
    sheet = read_image(out).astype(np.float64)
    w, h = TILE
    # tiles sit under their labels, one row of three: find them by the white gaps
    ink = (sheet < 250).any(axis=2)
    rows = np.nonzero(ink[:, :].sum(axis=1) > 0.9 * 3 * w)[0]
    top = rows[0]
    tiles = []
    for k in range(3):
        x = 4 + k * (w + 4)
        tiles.append(sheet[top : top + h, x : x + w])
    photo, smile, wink = tiles

    def moved(tile, y0, y1, x0, x1):  # mean absolute change in a box of the tile (fractions)
        box = (slice(int(y0 * h), int(y1 * h)), slice(int(x0 * w), int(x1 * w)))
        return float(np.abs(tile[box] - photo[box]).mean())

    eyes_l, eyes_r = (0.1, 0.4, 0.15, 0.5), (0.1, 0.4, 0.5, 0.85)
    mouth = (0.55, 0.75, 0.3, 0.7)
    assert moved(smile, *mouth) > 4 * max(moved(smile, *eyes_l), moved(smile, *eyes_r), 0.5)
    assert moved(wink, *eyes_r) > 4 * max(moved(wink, *eyes_l), moved(wink, *mouth), 0.5)


# --------------------------------------------------------------------------- --au on render


@pytest.fixture
def face(tmp_path):
    """A 224x224 crop of the hopper portrait and its landmarks file."""
    image_path, points_path = bundled_faces()["hopper"]
    image = read_image(image_path)[140:364, 150:374]
    points = load_landmarks(points_path) - [150, 140]
    Image.fromarray(image).save(tmp_path / "face.png")
    (tmp_path / "face.json").write_text(json.dumps({"landmarks": points.tolist()}))
    return tmp_path


def _render(face, name, *args) -> np.ndarray:
    out = face / f"{name}.png"
    argv = ["render", str(face / "face.png"), "--landmarks", str(face / "face.json")]
    assert main([*argv, *args, "-o", str(out), "-q"]) == 0
    return read_image(out)


@pytest.mark.gl
def test_render_au_is_the_units_preset(face):
    """--au alone renders the units' preset (the same pixels as --preset AU12 and as the
    units written out); on a preset written as units, a unit given again replaces its own:
    happy (6+12) with 12 at 0 is 6 alone."""
    au = _render(face, "au", "--au", "12", "--au", "6:C")
    np.testing.assert_array_equal(au, _render(face, "named", "--preset", "AU12", "--au", "6C"))
    (face / "u.toml").write_text(
        'version = 1\nname = "u"\ndescription = "d"\nunits = ["12", "6C"]\n', encoding="utf-8"
    )
    np.testing.assert_array_equal(au, _render(face, "file", "--preset", str(face / "u.toml")))
    six = _render(face, "six", "--au", "6", "--no-detail")
    happy = _render(  # happy's closed variant: its units alone
        face, "happy0", "--preset", "happy", "--au", "12:0", "--no-detail", "--mouth", "closed"
    )
    np.testing.assert_array_equal(six, happy)
    plain = read_image(face / "face.png")
    assert np.abs(six.astype(int) - plain).max() > 20  # it moved


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--au", "13"], "--au 13: unknown action unit 13 (known: 1, 2, 4,"),
        (["--au", "12:1.5"], "--au 12:1.5: intensity 1.5 is out of range (a number in [0, 1]"),
        (["--au", "12", "--au", "L12"], "--au L12: AU12 is given twice for one side"),
        (["--au", "R62"], "--au R62: AU62 has no left/right variants"),
    ],
)
def test_render_au_errors(face, capsys, args, message):
    argv = ["render", str(face / "face.png"), "--landmarks", str(face / "face.json")]
    assert main([*argv, *args, "-o", str(face / "x.png")]) == 2
    assert message in _error_line(capsys)
    assert not (face / "x.png").exists()


def test_render_au_not_with_a_scene(capsys, tmp_path):
    from elasticgl.resources import data_dir

    scene = data_dir() / "hopper_smile.toml"
    assert (
        main(["render", "--controls", str(scene), "--au", "12", "-o", str(tmp_path / "x.png")]) == 2
    )
    assert "--au places action units on the landmarks: not with --controls" in _error_line(capsys)


# --------------------------------------------------------------------------- animate, timelines


def _frames(folder) -> list[np.ndarray]:
    return [read_image(p) for p in sorted(folder.iterdir())]


@pytest.mark.gl
def test_animate_au_ends_on_the_units_still(face):
    """animate --au goes from neutral into the units: its last frame is render --au's still;
    with --preset, into the preset with the units on top (render --preset P --au U)."""
    argv = ["animate", str(face / "face.png"), "--landmarks", str(face / "face.json")]
    frames = face / "frames"
    assert main([*argv, "--au", "12", "--au", "L46", "--duration", "0.5", "--fps", "4",
                 "-o", f"{frames}/", "-q"]) == 0  # fmt: skip
    got = _frames(frames)
    assert len(got) == 2
    np.testing.assert_array_equal(got[-1], _render(face, "still", "--au", "12", "--au", "L46"))
    on = face / "on"
    assert main([*argv, "--preset", "sad", "--au", "43", "--no-detail", "--duration", "0.5",
                 "--fps", "4", "-o", f"{on}/", "-q"]) == 0  # fmt: skip
    sad = _render(face, "sad43", "--preset", "sad", "--au", "43", "--no-detail")
    np.testing.assert_array_equal(_frames(on)[-1], sad)


@pytest.mark.gl
def test_a_timeline_keys_units_by_name(face):
    """preset = "AU12" in a timeline key is the unit (its intensity the key's): the frame at
    that key is render --au 12:0.6's still."""
    (face / "t.toml").write_text(
        'version = 1\n[[key]]\nt = 0.0\npreset = "neutral"\n'
        '[[key]]\nt = 0.5\npreset = "AU12"\nintensity = 0.6\n'
        '[[key]]\nt = 1.0\npreset = "AUR46"\n',
        encoding="utf-8",
    )
    argv = ["animate", str(face / "face.png"), "--landmarks", str(face / "face.json")]
    frames = face / "frames"
    assert main([*argv, "--timeline", str(face / "t.toml"), "--fps", "5", "-o", f"{frames}/",
                 "-q", "--no-fade"]) == 0  # fmt: skip
    got = _frames(frames)
    assert len(got) == 5  # t = 0, 0.25, 0.5, 0.75, 1
    np.testing.assert_array_equal(got[2], _render(face, "twelve", "--au", "12:0.6", "--no-fade"))
    # with the face's fade (docs/method.md 4.12) the clip has one fade, as wide as its
    # strongest key needs, the still its own: one level apart at most, in the fade's zone
    faded = face / "faded"
    assert main([*argv, "--timeline", str(face / "t.toml"), "--fps", "5", "-o", f"{faded}/",
                 "-q"]) == 0  # fmt: skip
    still = _render(face, "twelve_faded", "--au", "12:0.6").astype(int)
    assert np.abs(_frames(faded)[2].astype(int) - still).max() <= 1


def test_animate_au_not_with_a_timeline(face, capsys):
    (face / "t.toml").write_text('version = 1\n[[key]]\nt = 0.5\npreset = "AU12"\n')
    argv = ["animate", str(face / "face.png"), "--timeline", str(face / "t.toml")]
    assert main([*argv, "--au", "12", "-o", str(face / "x.gif")]) == 2
    assert "give --preset/--au or --timeline, not both" in _error_line(capsys)


# --------------------------------------------------------------------------- batch


@pytest.mark.gl
def test_batch_renders_a_continuum_of_a_unit_with_a_column_per_unit(face, capsys):
    """--au 12:0:1:0.5 --au 6C: three items (12 at 0, 0.5, 1, each with 6 at C), named by
    their units, the manifest's au12 and au6 columns their intensities; each image is
    render --au's still; a second run finds them done."""
    import csv

    out = face / "out"
    argv = ["batch", str(face / "face.png"), "--landmarks", str(face / "face.json")]
    args = [*argv, "--au", "12:0:1:0.5", "--au", "6C", "-o", str(out), "-q"]
    assert main(args) == 0
    with (out / "manifest.csv").open(encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["au12"], r["au6"], r["action_units"]) for r in rows] == [
        ("0.0", "0.6", "12:0+6:0.6"),
        ("0.5", "0.6", "12:0.5+6:0.6"),
        ("1.0", "0.6", "12:1+6:0.6"),
    ]
    assert all(r["status"] == "ok" and r["preset"] == "units" for r in rows)
    last = read_image(out / rows[2]["output"])
    assert rows[2]["output"] == "face_units_au12-1_au6-0.6_1.00_0.png"
    np.testing.assert_array_equal(last, _render(face, "s", "--au", "12", "--au", "6C"))
    capsys.readouterr()
    assert main(args) == 0
    assert "3 of 3 outputs were already done" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("au", "message"),
    [
        ("12:1:0:0.5", "--au 12:1:0:0.5: a range is CODE:START:STOP:STEP with 0 <= START"),
        ("12:0:1.5:0.5", "--au 12:0:1.5:0.5: intensity 1.5 is out of range"),
        ("13:0:1:0.5", "--au 13: unknown action unit 13"),
    ],
)
def test_batch_au_errors(face, capsys, au, message):
    argv = ["batch", str(face / "face.png"), "--landmarks", str(face / "face.json")]
    assert main([*argv, "--au", au, "-o", str(face / "out")]) == 2
    assert message in _error_line(capsys)


@pytest.mark.gl
def test_aus_sheet_tiles_are_what_render_au_writes(face):
    """A sheet's tile is the crop of what ``render --au`` writes: for AU26 the mouth opens
    (the tile differs from the closed variant's crop inside the mouth, not at the eyes)."""
    from elasticgl.face.contact_sheet import face_crop

    out = face / "sheet.png"
    argv = ["aus", str(face / "face.png"), "--landmarks", str(face / "face.json")]
    assert main([*argv, "--sheet", str(out), "--units", "26", "--columns", "2", "-q"]) == 0
    points = load_landmarks(face / "face.json")
    opened = np.asarray(face_crop(_render(face, "open", "--au", "26"), points, TILE))
    closed = np.asarray(
        face_crop(_render(face, "closed", "--au", "26", "--mouth", "closed"), points, TILE)
    )
    sheet = read_image(out)
    w, h = TILE
    ink = (sheet < 250).any(axis=2)
    top = np.nonzero(ink.sum(axis=1) > 0.9 * 2 * w)[0][0]
    tile = sheet[top : top + h, 4 + w + 4 : 4 + 2 * w + 4].astype(np.float64)
    # the sheet is the same render, cropped (PNG of a resampled crop: equal to a level)
    assert np.abs(tile - opened).max() <= 1.0
    mouth = (slice(int(0.55 * h), int(0.8 * h)), slice(int(0.3 * w), int(0.7 * w)))
    eyes = (slice(int(0.1 * h), int(0.4 * h)), slice(int(0.15 * w), int(0.85 * w)))
    assert np.abs(tile[mouth] - closed[mouth]).mean() > 5.0
    assert np.abs(tile[eyes] - closed[eyes]).mean() < 0.5

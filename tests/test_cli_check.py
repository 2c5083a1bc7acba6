"""`elasticgl check`, `render --check` and `batch --check` (elasticgl.apps.cli.check)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from elasticgl.apps.cli.command import main
from elasticgl.face.landmarks import bundled_faces, detector_available, load_landmarks
from elasticgl.face.presets import load_preset, warped_landmarks

#: Small copies of real portraits the presets were not made on (tests/data/README.md).
TEST_FACES = Path(__file__).resolve().parent / "data"


@pytest.fixture(autouse=True)
def _underflow_is_harmless():
    """The fold check's far-field terms underflow to 0 (harmless) in these in-process runs."""
    with np.errstate(under="ignore"):
        yield


def _points_file(path: Path, points: np.ndarray) -> Path:
    path.write_text(json.dumps({"landmarks": np.asarray(points).tolist()}), encoding="utf-8")
    return path


@pytest.fixture
def happy_points(tmp_path):
    """Hopper's landmarks and those the happy warp moves them to, as files."""
    image, points_path = bundled_faces()["hopper"]
    points = load_landmarks(points_path)
    placed = load_preset("happy").place(points, use_detail=False)
    moved = warped_landmarks(points, placed.controls)
    return (
        image,
        _points_file(tmp_path / "n.json", points),
        _points_file(tmp_path / "r.json", moved),
    )


def test_check_from_landmark_files_passes_and_fails(happy_points, capsys):
    image, neutral, rendered = happy_points
    args = ["check", str(image), str(image), "--landmarks-neutral", str(neutral)]
    args += ["--landmarks-rendered", str(rendered)]
    assert main([*args, "--preset", "happy"]) == 0
    out = capsys.readouterr().out
    assert "mouth_corner_rise_right" in out and "pass" in out
    assert out.strip().splitlines()[-1].startswith("preset happy: PASS")
    assert main([*args, "--preset", "sad"]) == 1  # a smile does not pass for sad
    out = capsys.readouterr().out
    assert "FAIL" in out.strip().splitlines()[-1]
    assert main([*args, "--preset", "happy", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["passed"] is True and report["units"] == "IOD"
    assert report["measures"]["mouth_corner_rise_left"]["change"] >= 0.03
    assert main(args) == 0  # no preset: measures only
    assert "no requirements" in capsys.readouterr().out


def test_check_errors_are_one_line(happy_points, tmp_path, capsys):
    image, neutral, rendered = happy_points
    base = ["check", str(image), str(image), "--landmarks-neutral", str(neutral)]
    base += ["--landmarks-rendered", str(rendered)]
    assert main([*base, "--preset", "smirk"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("elasticgl: error: unknown preset 'smirk'") and "\n" not in err
    bad = tmp_path / "bad.toml"
    bad.write_text('version = 1\nname = "b"\ndescription = "d"\n[check]\nsmile = 1\n')
    assert main([*base, "--preset", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "bad.toml: [check]: unknown measure 'smile'" in err and "\n" not in err
    assert main(["check", str(tmp_path / "none.png"), str(image)]) == 2
    assert "none.png" in capsys.readouterr().err


def test_render_check_needs_a_preset(tmp_path, capsys):
    assert main(["render", "--check", "-o", str(tmp_path / "o.png")]) == 2
    assert "--check needs --preset" in capsys.readouterr().err


@pytest.mark.gl
@pytest.mark.skipif(not detector_available(), reason="the elasticgl[landmarks] extra is absent")
def test_check_with_the_detector_on_a_development_face(tmp_path, capsys):
    """A face the presets were not made on: render with --check (detected landmarks on
    both images), batch --check's listing, and check against another preset failing."""
    face = TEST_FACES / "obama3_neutral.jpg"  # 346x384: small, the detector runs 14 times
    out = tmp_path / "surprise.png"
    assert main(["render", str(face), "--preset", "surprise", "-o", str(out), "--check"]) == 0
    text = capsys.readouterr().out
    assert "preset surprise: PASS" in text and "brow_inner_height_left" in text
    # the report says what the render was built from (the expression's provenance)
    assert "rendered from preset surprise on 1 face at intensity 1" in text
    assert main(["check", str(face), str(out), "--preset", "sad"]) == 1  # no frown there
    capsys.readouterr()
    folder = tmp_path / "batch"
    assert main(["batch", str(face), "--preset", "sad", "-o", str(folder), "--check"]) == 0
    with open(folder / "check.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 1 and rows[0]["preset"] == "sad" and rows[0]["passed"] == "yes"
    assert float(rows[0]["mouth_corner_rise_right"]) <= -0.02
    assert (folder / "obama3_neutral.png").is_file()


@pytest.mark.gl
@pytest.mark.skipif(not detector_available(), reason="the elasticgl[landmarks] extra is absent")
def test_a_render_the_detector_misses_is_checked_in_the_photos_face_box(
    tmp_path, capsys, monkeypatch
):
    import elasticgl.face.detection as det
    import elasticgl.face.landmarks as lm
    from elasticgl.io.images import read_image

    photo = bundled_faces()["hopper"][0]
    out = tmp_path / "surprise.png"
    # the fallback is under test, not the layers: without creases (in the photo's box the
    # shape predictor reads the left inner brow 0.003 IOD under the preset's threshold
    # with them, against 0.15 IOD over it when the detector finds the rendered face)
    args = ["render", str(photo), "--preset", "surprise", "--creases", "0", "-o", str(out)]
    assert main(args) == 0
    capsys.readouterr()
    neutral = read_image(photo)
    found = det._find_faces

    def photo_only(rgb, hint):  # the detector finds the photo's face, not the render's
        predictor, rects = found(rgb, hint)
        seen = np.array_equal(rgb, neutral) or np.array_equal(rgb, neutral[:, ::-1])
        return predictor, rects if seen else []

    monkeypatch.setattr(det, "_find_faces", photo_only)
    assert main(["check", str(photo), str(out), "--preset", "surprise"]) == 0
    captured = capsys.readouterr()
    assert "preset surprise: PASS" in captured.out
    assert captured.err.splitlines() == [
        f"elasticgl: warning: {out}: the face detector found no face; the landmarks are "
        "placed in the face box of the photo it was rendered from"
    ]
    # given the render's points as a file instead, nothing falls back and nothing warns
    points = _points_file(tmp_path / "r.json", lm.detect_landmarks_mirrored(read_image(photo)))
    main(["check", str(photo), str(out), "--landmarks-rendered", str(points)])
    assert capsys.readouterr().err == ""


@pytest.mark.gl
@pytest.mark.skipif(not detector_available(), reason="the elasticgl[landmarks] extra is absent")
def test_batch_check_detects_each_input_once(tmp_path, capsys, monkeypatch):
    import elasticgl.face.landmarks as lm
    from elasticgl.apps.cli.check import check_images
    from elasticgl.io.images import read_image

    photo = bundled_faces()["hopper"][0]
    neutral = read_image(photo)
    seen: list[bool] = []
    detect = lm.detect_landmarks_mirrored

    def counting(image, **kwargs):
        seen.append(np.array_equal(image, neutral))
        return detect(image, **kwargs)

    monkeypatch.setattr(lm, "detect_landmarks_mirrored", counting)
    folder = tmp_path / "batch"
    # without the crease layer: with it, dlib reads hopper's left corner 0.007 IOD under
    # happy's check (docs/presets.md), and this test is about how often faces are detected
    argv = ["batch", str(photo), "--preset", "happy", "--preset", "sad", "-o", str(folder)]
    argv += ["--creases", "0"]
    assert main([*argv, "--check"]) == 0
    assert sorted(seen) == [False, False, True]  # the photo once, each render once
    with open(folder / "check.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert sorted(r["preset"] for r in rows) == ["happy", "sad"]
    for row in rows:  # the same figures as a check of each render on its own
        alone = check_images(photo, folder / row["output"], preset=row["preset"])
        assert row["passed"] == ("yes" if alone.passed else "no")
        assert float(row["nose_lip_distance"]) == pytest.approx(
            alone.row("nose_lip_distance").change, abs=1e-4
        )


def _units_preset(path: Path, *codes: str) -> Path:
    units = ", ".join(f'"{c}"' for c in codes)
    text = f'version = 1\nname = "u"\ndescription = "d"\nunits = [{units}]\n'
    path.write_text(text, encoding="utf-8")
    return path


def test_check_judges_the_lid_units_by_the_warps_own_motion(tmp_path, capsys):
    """A render whose lids dlib reads as unchanged (the rendered landmarks are the neutral
    ones, as on King's closed eyes): 43's eye_aperture is judged by the warp of the preset
    placed on NEUTRAL's landmarks, dlib's FAIL printed beside; a unit with no own check
    (5) and a preset's own [check] (anger's) stay dlib's."""
    image, points_path = bundled_faces()["hopper"]
    neutral = _points_file(tmp_path / "n.json", load_landmarks(points_path))
    base = ["check", str(image), str(image), "--landmarks-neutral", str(neutral)]
    base += ["--landmarks-rendered", str(neutral)]
    assert main([*base, "--preset", str(_units_preset(tmp_path / "c.toml", "43"))]) == 0
    out = capsys.readouterr().out
    assert "dlib fail (judged by the warp's own motion, below)" in out
    assert "AU43 own check: eye_aperture_right -0.0" in out and "opening shown 0.3" in out
    assert "PASS (2 of 2 requirements; dlib alone: FAIL)" in out
    assert main([*base, "--preset", str(_units_preset(tmp_path / "w.toml", "5"))]) == 1
    assert "own check" not in capsys.readouterr().out
    # happy's [check] is its units' (6+12): 6's own check judges its lids; anger's
    # [check] is its own (not 4+5B+7+23's), so its lids stay dlib's
    assert main([*base, "--preset", "happy"]) == 1  # dlib sees no smile
    assert "AU6 own check:" in capsys.readouterr().out
    assert main([*base, "--preset", "anger"]) == 1
    assert "own check" not in capsys.readouterr().out


@pytest.mark.gl
@pytest.mark.skipif(not detector_available(), reason="the elasticgl[landmarks] extra is absent")
def test_render_check_judges_closed_eyes_by_the_rendered_warp(tmp_path, capsys):
    """render --au 43 --check on a bundled face judges its lids by the render's own warp:
    it passes at intensity 1; at --intensity 0.3 (the check still asks E's closure) the
    warp's lids close too little and the check fails, whatever dlib reads."""
    image, _ = bundled_faces()["hopper"]
    out = tmp_path / "closed.png"
    assert main(["render", str(image), "--au", "43", "-o", str(out), "--check"]) == 0
    text = capsys.readouterr().out
    assert "AU43 own check:" in text and "preset AU43: PASS" in text and "dlib alone:" in text
    weak = ["render", str(image), "--au", "43", "--intensity", "0.3", "-o", str(out)]
    assert main([*weak, "--check"]) == 1
    text = capsys.readouterr().out
    assert "(needs <= -0.050)" in text and "AU43 own check:" in text

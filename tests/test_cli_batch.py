"""`elasticgl batch`: one expression on many photos, one GL context, failures skipped."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from elasticgl.apps.cli.command import main
from elasticgl.io.images import read_image

pytestmark = pytest.mark.gl

SCENE = "[[control]]\nx = 20\ny = 16\nsigma = 6\nd0 = 4\nangle = 45\n"


@pytest.fixture
def photos(tmp_path, rng):
    paths = []
    for name in ("a", "b"):
        image = rng.integers(0, 256, (32, 40, 3), dtype=np.uint8)
        Image.fromarray(image).save(tmp_path / f"{name}.png")
        paths.append(tmp_path / f"{name}.png")
    (tmp_path / "scene.toml").write_text(SCENE)
    return tmp_path, paths


def test_batch_equals_render_for_each_image(photos):
    tmp, paths = photos
    scene = str(tmp / "scene.toml")
    code = main(
        ["batch", *map(str, paths), "--controls", scene, "-o", str(tmp / "out"), "--suffix", "_w"]
    )
    assert code == 0
    for path in paths:
        assert main(["render", str(path), "--controls", scene, "-o", str(tmp / "one.png")]) == 0
        np.testing.assert_array_equal(
            read_image(tmp / "out" / f"{path.stem}_w.png"), read_image(tmp / "one.png")
        )


def test_batch_skips_a_bad_image_and_exits_2(photos, capsys):
    tmp, paths = photos
    (tmp / "bad.png").write_text("not an image")
    code = main(
        [
            "batch",
            str(paths[0]),
            str(tmp / "bad.png"),
            str(paths[1]),
            "--controls",
            str(tmp / "scene.toml"),
            "-o",
            str(tmp / "out"),
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "bad.png: not an image" in err and "1 of 3 images failed" in err
    assert sorted(p.name for p in (tmp / "out").iterdir()) == ["a.png", "b.png"]


def test_batch_refuses_colliding_outputs_before_any_work(photos, capsys):
    tmp, paths = photos
    (tmp / "sub").mkdir()
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(tmp / "sub" / "a.png")
    code = main(
        [
            "batch",
            str(paths[0]),
            str(tmp / "sub" / "a.png"),
            "-o",
            str(tmp / "out"),
            "--controls",
            str(tmp / "scene.toml"),
        ]
    )
    assert code == 2
    assert "would both be written to" in capsys.readouterr().err
    assert not list((tmp / "out").iterdir())


def test_batch_output_must_be_a_folder(photos, capsys):
    _, paths = photos
    assert main(["batch", str(paths[0]), "-o", str(paths[1])]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_face_index_must_be_nonnegative_and_needs_detection(photos, capsys):
    tmp, paths = photos
    with pytest.raises(SystemExit) as info:
        main(["render", "--preset", "happy", "--face", "-1", "-o", str(tmp / "o.png")])
    assert info.value.code == 2
    (tmp / "pts.json").write_text(
        '{"landmarks": ' + str([[10.0 + i % 9, 10.0 + i // 9] for i in range(68)]) + "}"
    )
    code = main(
        [
            "render",
            str(paths[0]),
            "--preset",
            "happy",
            "--face",
            "1",
            "--landmarks",
            str(tmp / "pts.json"),
            "-o",
            str(tmp / "o.png"),
        ]
    )
    assert code == 2
    assert "not with --landmarks" in capsys.readouterr().err


# --- the mouth source per row (docs/mouth.md) ------------------------------------------------


@pytest.mark.gl
def test_batch_manifest_records_each_rows_mouth_source(tmp_path):
    """The manifest's ``mouth`` column names the interior's source of each row: the one
    ``--mouth`` picks for a preset that opens, nothing for one that does not or for
    ``--mouth closed``; a scene with a [mouth] table opens on the photo's face too."""
    import csv

    from elasticgl.face.landmarks import bundled_faces, load_landmarks

    image_path, landmarks_path = bundled_faces()["hopper"]

    def rows(*extra: str) -> dict[str, dict[str, str]]:
        out = tmp_path / f"out{len(list(tmp_path.iterdir()))}"
        args = ["batch", str(image_path), "--landmarks", str(landmarks_path), *extra]
        assert main([*args, "--creases", "0", "--manifest", "-o", str(out), "-q"]) == 0
        with (out / "manifest.csv").open(newline="") as handle:
            return {row["preset"]: row for row in csv.DictReader(handle)}

    auto = rows("--preset", "surprise", "--preset", "sad")
    assert auto["surprise"]["mouth"] not in ("", "closed") and auto["sad"]["mouth"] == ""
    donor = rows("--preset", "surprise", "--mouth", "donor:open")
    assert "open" in donor["surprise"]["mouth"]
    closed = rows("--preset", "surprise", "--mouth", "closed")
    assert closed["surprise"]["mouth"] == ""
    assert closed["surprise"]["output_sha256"] != auto["surprise"]["output_sha256"]
    pts = load_landmarks(landmarks_path)
    scene = tmp_path / "lips.toml"
    scene.write_text(
        "version = 1\n[mouth]\njaw = 0.2\n"
        f"[[control]]\nx = {float(pts[57][0])!r}\ny = {float(pts[57][1])!r}\n"
        "sigma = 16.0\nd0 = 7.0\nangle = 270.0\n"
    )
    (row,) = rows("--controls", str(scene)).values()
    assert row["mouth"] not in ("", "closed")
    (row,) = rows("--controls", str(scene), "--mouth", "closed").values()
    assert row["mouth"] == ""

"""``--detail-mode bands|ratio`` (docs/method.md E8) through the presets, the scenes, the
expression builder and the command line, and the bundled ratio pair."""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from elasticgl.apps.cli.command import main
from elasticgl.errors import UserError
from elasticgl.expression import ExpressionRequest, build_expression
from elasticgl.face.detail import detail_change, rasterize_mask
from elasticgl.face.landmarks import bundled_faces, load_landmarks
from elasticgl.face.preset_format import parse_preset
from elasticgl.face.preset_sources import RATIO_PHOTOS, bundled_ratio_photos
from elasticgl.face.presets import dumps_preset, load_preset
from elasticgl.io.images import read_image
from elasticgl.resources import data_dir


@pytest.fixture(scope="module")
def hopper():
    image_path, landmarks_path = bundled_faces()["hopper"]
    return image_path, read_image(image_path), load_landmarks(landmarks_path)


def _build(hopper, preset: str = "happy", **request) -> object:
    path, image, points = hopper
    return build_expression(
        ExpressionRequest(
            presets=((preset, 1.0),), faces=(points,), image_path=path, mouth="closed", **request
        ),
        shape=image.shape,
    )


def test_the_bundled_ratio_pair_is_public_domain_with_landmarks():
    readme = (data_dir() / "ratio" / "README.md").read_text(encoding="utf-8")
    photos = bundled_ratio_photos()
    assert set(photos) == set(RATIO_PHOTOS) == {"obama_smiling", "obama_neutral"}
    for image_path, landmarks_path in photos.values():
        row = next(line for line in readme.splitlines() if f"`{image_path.name}`" in line)
        assert re.search(r"public domain|CC0", row)
        image = read_image(image_path)
        assert max(image.shape[:2]) <= 400  # small: cropped to the face and reduced
        points = np.array(json.loads(landmarks_path.read_text())["landmarks"])
        assert points.shape == (68, 2)
        assert np.all(points - np.floor(points) == 0.5)  # as detected, not edited by hand
        assert np.all((points > 0) & (points < [image.shape[1], image.shape[0]]))


def test_happy_names_the_pair_and_only_happy_does():
    happy = load_preset("happy").detail
    assert happy.transfer == "bands"  # bands stays the default
    assert (happy.ratio_photo, happy.ratio_neutral) == ("obama_smiling", "obama_neutral")
    for name in ("sad", "surprise", "fear", "anger", "disgust"):
        detail = load_preset(name).detail
        assert detail is None or detail.ratio_photo is None, name


@pytest.mark.gl
def test_ratio_mode_changes_the_fine_band_and_keeps_the_blotch_under_4(hopper, renderer):
    _, image, points = hopper
    built = _build(hopper, detail_mode="ratio")
    spec = built.detail
    assert spec.transfer == "ratio" and built.provenance.detail_mode == "ratio"
    assert built.provenance.to_dict()["detail_mode"] == "ratio"
    assert "ratio detail from" in built.provenance.describe()
    prepared = spec.prepared(image)
    assert prepared.transfer == "ratio"
    with_detail = renderer.render(image, built.controls, detail=spec)
    without = renderer.render(image, built.controls)
    region = rasterize_mask(image.shape[:2], spec.regions)
    change = detail_change(with_detail, without, points, region=region)
    assert change.blotch <= 4.0  # the do-no-harm figure (bench/detail_harm.py)
    assert change.fine >= 2.0  # and the fine band visibly changes (measured 6.5)
    bands = _build(hopper, detail_mode="bands")
    assert bands.detail.transfer == "bands"
    assert not np.array_equal(
        renderer.render(image, bands.controls, detail=bands.detail), with_detail
    )


def test_a_preset_without_a_pair_renders_without_detail_and_says_so(hopper):
    built = _build(hopper, "sad", detail_mode="ratio")
    assert built.detail is None
    assert any("no ratio-image source" in text for _, text in built.messages)


def test_ratio_mode_refuses_a_single_detail_photo_in_one_line(hopper):
    astronaut, _ = bundled_faces()["astronaut"]
    with pytest.raises(UserError, match=r"^--detail PHOTO gives one photo; .*bands with --detail$"):
        _build(hopper, detail_mode="ratio", detail_photo=astronaut)


def test_preset_ratio_keys_are_checked_and_round_trip(tmp_path):
    text = (Path(load_preset("happy").path)).read_text(encoding="utf-8")
    data = tomllib.loads(text)
    preset = parse_preset(data, path=tmp_path / "p.toml")
    again = parse_preset(tomllib.loads(dumps_preset(preset)), path=tmp_path / "p.toml")
    assert again.detail == preset.detail
    bad = dict(data, detail=dict(data["detail"], transfer="blend"))
    with pytest.raises(UserError, match=r"'transfer' must be one of bands, ratio, got 'blend'"):
        parse_preset(bad, path=tmp_path / "p.toml")
    half = dict(data, detail={k: v for k, v in data["detail"].items() if k != "ratio_neutral"})
    with pytest.raises(UserError, match="give both 'ratio_photo' and 'ratio_neutral'"):
        parse_preset(half, path=tmp_path / "p.toml")
    none = {k: v for k, v in data["detail"].items() if not k.startswith("ratio_")}
    with pytest.raises(UserError, match="needs 'ratio_photo' and 'ratio_neutral'"):
        parse_preset(dict(data, detail=dict(none, transfer="ratio")), path=tmp_path / "p.toml")
    missing = dict(data, detail=dict(data["detail"], ratio_photo="nobody.jpg"))
    with pytest.raises(UserError, match=r"'ratio_photo' 'nobody\.jpg' is neither a bundled"):
        parse_preset(missing, path=tmp_path / "p.toml")
    # a preset whose own default is the ratio
    own = parse_preset(
        dict(data, detail=dict(data["detail"], transfer="ratio")), path=tmp_path / "p.toml"
    )
    assert own.detail.transfer == "ratio"
    assert 'transfer = "ratio"' in dumps_preset(own)


def test_a_scene_takes_a_ratio_pair(tmp_path, hopper):
    photos = bundled_ratio_photos()
    smile, smile_pts = photos["obama_smiling"]
    neutral, neutral_pts = photos["obama_neutral"]
    eyes = [36, 39, 42, 45, 30, 48, 54]
    src = load_landmarks(smile_pts)[eyes].tolist()
    neu = load_landmarks(neutral_pts)[eyes].tolist()
    _, image, points = hopper
    tgt = points[eyes].tolist()
    scene = tmp_path / "s.toml"
    scene.write_text(
        "version = 1\n"
        f"[detail]\nsource = {json.dumps(str(smile))}\nneutral = {json.dumps(str(neutral))}\n"
        f'transfer = "ratio"\npoints_source = {src}\npoints_neutral = {neu}\n'
        f"points_target = {tgt}\n"
        "[[detail.region]]\npolygon = [[200.0, 236.0], [246.0, 242.0], [220.0, 304.0]]\n",
        encoding="utf-8",
    )
    built = build_expression(ExpressionRequest(scene=scene), shape=image.shape)
    assert built.detail.transfer == "ratio"
    prepared = built.detail.prepared(image)
    assert prepared.transfer == "ratio" and prepared.mask.max() > 0.5
    assert np.abs(prepared.ratio).max() > 0.01
    bands = build_expression(ExpressionRequest(scene=scene, detail_mode="bands"), shape=image.shape)
    assert bands.detail.transfer == "bands"
    lines = scene.read_text().splitlines(keepends=True)
    scene.write_text("".join(x for x in lines if not x.startswith("neutral")), encoding="utf-8")
    with pytest.raises(UserError, match="a ratio transfer needs 'neutral'"):
        build_expression(ExpressionRequest(scene=scene), shape=image.shape)


@pytest.mark.gl
def test_render_takes_detail_mode_and_a_wrong_one_is_one_line(tmp_path, hopper, capsys):
    path = hopper[0]
    outs = {}
    for mode in ("bands", "ratio"):
        out = tmp_path / f"{mode}.png"
        args = ["render", str(path), "--preset", "happy", "--detail-mode", mode, "-o", str(out)]
        assert main([*args, "--creases", "0", "-q"]) == 0
        outs[mode] = read_image(out)
    default = tmp_path / "default.png"
    assert (
        main(["render", str(path), "--preset", "happy", "--creases", "0", "-q", "-o", str(default)])
        == 0
    )
    assert np.array_equal(read_image(default), outs["bands"])  # bands is the default
    assert not np.array_equal(outs["bands"], outs["ratio"])
    with pytest.raises(SystemExit) as exit_info:
        main(["render", str(path), "--preset", "happy", "--detail-mode", "blend", "-o", "x.png"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--detail-mode" in err and "Traceback" not in err


@pytest.mark.gl
def test_batch_takes_detail_mode_and_its_manifest_records_it(tmp_path, hopper, capsys):
    import csv

    path = hopper[0]
    _, landmarks_path = bundled_faces()["hopper"]
    rows = {}
    for mode in ("bands", "ratio"):
        out = tmp_path / mode
        args = ["batch", str(path), "--preset", "happy", "--landmarks", str(landmarks_path)]
        assert main([*args, "--detail-mode", mode, "--manifest", "-q", "-o", str(out)]) == 0
        with (out / "manifest.csv").open(newline="") as handle:
            (rows[mode],) = list(csv.DictReader(handle))
    for mode, row in rows.items():
        assert json.loads(row["provenance"])["detail_mode"] == mode
    assert rows["bands"]["output_sha256"] != rows["ratio"]["output_sha256"]
    assert rows["bands"]["key"] != rows["ratio"]["key"]  # a resumed job renders the new mode
    job = tmp_path / "job.toml"
    job.write_text(f'inputs = ["{path}"]\npresets = ["happy"]\ndetail_mode = "blend"\n')
    assert main(["batch", "--job", str(job), "-o", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "detail_mode must be one of bands, ratio, got 'blend'" in err and "Traceback" not in err


def test_animate_places_its_presets_with_the_detail_mode(hopper):
    from elasticgl.animate import place_presets

    path, image, points = hopper
    for mode in ("bands", "ratio"):
        placed = place_presets(
            ["happy"], points, image_path=path, shape=image.shape, detail_mode=mode
        )
        assert placed["happy"].detail.transfer == mode
    args = ["animate", str(path), "--preset", "happy", "--detail-mode", "ratio", "-o", "x.gif"]
    from elasticgl.apps.cli.command import build_parser

    assert build_parser().parse_args(args).detail_mode == "ratio"
    for command in ("render", "batch", "preview"):
        parsed = build_parser().parse_args([command, str(path), "--detail-mode", "ratio"])
        assert parsed.detail_mode == "ratio", command

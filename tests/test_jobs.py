"""elasticgl.jobs: job specs, items, jitter, the manifest, resuming, engines, field export."""

from __future__ import annotations

import csv
import hashlib
import importlib.util
import io
import json
import sys

import numpy as np
import pytest

from elasticgl.apps.cli.command import main
from elasticgl.core import reference
from elasticgl.core.controls import ControlVector
from elasticgl.errors import UserError
from elasticgl.face.frame import interocular_distance
from elasticgl.io.images import read_image
from elasticgl.jobs.run import run_job
from elasticgl.jobs.spec import load_job
from elasticgl.jobs.fields import flo_bytes, read_flo
from elasticgl.jobs.spec import (
    Jitter,
    expand_items,
    jitter_controls,
    parse_expression,
    parse_intensities,
    parse_jitter,
)
from elasticgl.resources import data_dir

HOPPER = data_dir() / "hopper.jpg"
ASTRONAUT = data_dir() / "astronaut.png"


def _rows(folder):
    with (folder / "manifest.csv").open(newline="") as handle:
        return list(csv.DictReader(handle))


# --------------------------------------------------------------------------- parsing


def test_intensity_ranges_lists_and_numbers():
    assert parse_intensities("0:1:0.2") == (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
    assert parse_intensities("0,0.5,1") == (0.0, 0.5, 1.0)
    assert parse_intensities(["0.5", 1]) == (0.5, 1.0)
    assert parse_intensities(0.25) == (0.25,)
    for bad in ("1:0:0.1", "0:1", "-1", "0,0", "x"):
        with pytest.raises(UserError):
            parse_intensities(bad)


def test_jitter_forms_and_expressions():
    assert parse_jitter("d0=0.1,angle=5") == Jitter(d0=0.1, angle=5.0)
    assert parse_jitter(0.1) == Jitter(d0=0.1, angle=pytest.approx(5.7296, abs=1e-4), sigma=0.1)
    with pytest.raises(UserError, match="allowed: d0, angle, sigma"):
        parse_jitter("size=1")
    assert parse_expression("happy") == (("happy", 1.0),)
    assert parse_expression("happy+surprise*0.5") == (("happy", 1.0), ("surprise", 0.5))


def test_jitter_is_seeded_and_keeps_vectors_valid():
    controls = [ControlVector(50, 40, 10, 6, angle=30), ControlVector(20, 20, 8, 0, angle=90)]
    spread = Jitter(d0=0.2, angle=10, sigma=0.2)
    a = jitter_controls(controls, spread, 5)
    assert a == jitter_controls(controls, spread, 5)
    assert a != jitter_controls(controls, spread, 6)
    assert a[1].d0 == 0.0 and a[0].d0 != 6  # a zero d0 stays zero
    assert (a[0].x, a[0].y) == (50, 40)  # jitter never moves the control point
    assert jitter_controls(controls, Jitter(), 5) == tuple(controls)


def test_items_are_the_product_in_order_with_seeds_shared_across_intensities(tmp_path):
    spec = load_job(
        None,
        {
            "output": tmp_path / "out",
            "presets": ["happy", "sad"],
            "intensity": ["0:1:0.5"],
            "variants": 2,
            "jitter": "0.1",
            "seed": 3,
        },
        inputs=[HOPPER, ASTRONAUT],
    )
    items = expand_items(spec, ["aa", "bb"])
    assert len(items) == 2 * 2 * 3 * 2
    assert [i.output.name for i in items[:3]] == [
        "hopper_happy_0.00_0.png",
        "hopper_happy_0.00_1.png",
        "hopper_happy_0.50_0.png",
    ]
    assert items[0].seed == items[2].seed != items[1].seed  # variant 0 at every intensity
    again = expand_items(spec, ["aa", "bb"])
    assert [i.key for i in again] == [i.key for i in items]
    assert expand_items(spec, ["aa", "cc"])[12].seed != items[12].seed  # another photo


def test_job_file_options_and_errors(tmp_path):
    (tmp_path / "job.toml").write_text(
        'inputs = ["faces/*.png"]\noutput = "out"\npresets = ["happy"]\n'
        'intensity = "0:1:0.5"\ntemplate = "{preset}/{stem}_{intensity:.1f}"\n'
    )
    (tmp_path / "faces").mkdir()
    (tmp_path / "faces" / "a.png").write_bytes(ASTRONAUT.read_bytes())
    spec = load_job(tmp_path / "job.toml", {"seed": 4})
    assert spec.output == tmp_path / "out" and spec.seed == 4 and spec.writes_manifest
    assert [i.output.as_posix() for i in expand_items(spec, ["x"])] == [
        "happy/a_0.0.png",
        "happy/a_0.5.png",
        "happy/a_1.0.png",
    ]
    with pytest.raises(UserError, match="needs --jitter"):
        load_job(tmp_path / "job.toml", {"variants": 2})
    (tmp_path / "bad.toml").write_text('output = "o"\ncolour = 1\n')
    with pytest.raises(UserError, match="colour"):
        load_job(tmp_path / "bad.toml", {})


def test_input_csv_with_landmark_column(tmp_path):
    (tmp_path / "list.csv").write_text(f"path,landmarks\n{HOPPER},{tmp_path / 'h.json'}\n")
    spec = load_job(None, {"output": tmp_path / "o"}, inputs=[tmp_path / "list.csv"])
    assert spec.inputs[0].path == HOPPER and spec.inputs[0].landmarks == tmp_path / "h.json"


def test_flo_file_is_the_flow_to_the_source(tmp_path, rng):
    field = rng.uniform(0, 30, (5, 7, 2)).astype(np.float32)
    (tmp_path / "f.flo").write_bytes(flo_bytes(field))
    flow = read_flo(tmp_path / "f.flo")
    centres = np.stack(np.meshgrid(np.arange(7) + 0.5, np.arange(5) + 0.5), -1)
    np.testing.assert_allclose(flow + centres, field, atol=1e-5)


# --------------------------------------------------------------------------- GL jobs

#: 2 inputs x 1 preset x 3 intensities x 2 variants = 12 items (one preset: a second one
#: doubled every job's renders and no check here looks across presets)
SMALL_JOB = {
    "presets": ["surprise"],
    "intensity": ["0:1:0.5"],
    "variants": 2,
    "jitter": "d0=0.15,angle=6,sigma=0.1",
    "seed": 11,
    "size": 96,
}


def _small(tmp_path, name, **extra):
    return load_job(
        None, {"output": tmp_path / name, **SMALL_JOB, **extra}, inputs=[HOPPER, ASTRONAUT]
    )


@pytest.mark.gl
def test_a_job_writes_every_output_and_a_manifest(tmp_path, gl):
    summary = run_job(_small(tmp_path, "out"), renderer=gl, progress=False)
    assert (summary.total, summary.rendered, summary.failed) == (12, 12, 0)
    rows = _rows(tmp_path / "out")
    assert [int(r["item"]) for r in rows] == list(range(12))
    for row in rows:
        assert row["status"] == "ok"
        data = (tmp_path / "out" / row["output"]).read_bytes()
        assert hashlib.sha256(data).hexdigest() == row["output_sha256"]
        assert len(json.loads(row["landmarks"])) == 68
        # the expression's provenance, as the builder recorded it
        provenance = json.loads(row["provenance"])
        assert provenance["presets"] == [row["preset"]] and provenance["faces"] == 1
        assert provenance["intensity"] == float(row["intensity"])
    assert list(rows[0])[-3:] == ["status", "error", "provenance"]  # the old columns kept
    zero = [r for r in rows if r["intensity"] == "0.0"]
    assert all(json.loads(r["controls"])[0][3] == 0.0 for r in zero)
    # variants differ, intensity 0 gives the (downscaled) input for every variant
    a, b = (read_image(tmp_path / "out" / f"hopper_surprise_1.00_{v}.png") for v in (0, 1))
    assert np.abs(a.astype(int) - b).max() > 10
    if importlib.util.find_spec("pyarrow") is not None:
        import pyarrow.parquet as pq

        table = pq.read_table(tmp_path / "out" / "manifest.parquet")
        assert table.num_rows == 12 and table.column("intensity").to_pylist()[2] == 0.5


@pytest.mark.gl
def test_an_interrupted_job_resumes_without_redoing_finished_items(tmp_path, gl):
    spec = _small(tmp_path, "out")
    seen = []

    def stop_after_five(result):
        seen.append(result.index)
        if len(seen) == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_job(spec, renderer=gl, progress=False, on_result=stop_after_five)
    rows = _rows(tmp_path / "out")
    assert len(rows) == 5 and all(r["status"] == "ok" for r in rows)
    done = {r["output"]: (tmp_path / "out" / r["output"]).stat().st_mtime_ns for r in rows}
    # a damaged output is redone; the other four are kept as they are
    damaged = rows[0]["output"]
    (tmp_path / "out" / damaged).write_bytes(b"truncated")
    summary = run_job(spec, renderer=gl, progress=False)
    assert (summary.skipped, summary.rendered) == (4, 8)
    for name, mtime in done.items():
        if name != damaged:
            assert (tmp_path / "out" / name).stat().st_mtime_ns == mtime
    fresh = run_job(_small(tmp_path, "fresh"), renderer=gl, progress=False)
    assert fresh.rendered == 12
    assert _rows(tmp_path / "out") == _rows(tmp_path / "fresh")  # resumed = uninterrupted
    assert run_job(spec, renderer=gl, progress=False).skipped == 12


@pytest.mark.gl
def test_failures_are_rows_and_are_retried(tmp_path, gl):
    (tmp_path / "bad.png").write_text("not an image")
    spec = load_job(
        None,
        {"output": tmp_path / "out", "presets": ["happy"], "intensity": ["0,1"], "size": 64},
        inputs=[tmp_path / "bad.png", ASTRONAUT],
    )
    summary = run_job(spec, renderer=gl, progress=False, stream=io.StringIO())
    assert (summary.rendered, summary.failed) == (2, 2)
    failed = [r for r in _rows(tmp_path / "out") if r["status"] == "failed"]
    assert len(failed) == 2 and "not an image" in failed[0]["error"]
    (tmp_path / "bad.png").write_bytes(ASTRONAUT.read_bytes())
    again = run_job(spec, renderer=gl, progress=False)
    assert (again.skipped, again.rendered, again.failed) == (2, 2, 0)


@pytest.mark.gl
def test_batch_of_a_preset_equals_render(tmp_path):
    out = tmp_path / "out"
    assert (
        main(["batch", str(HOPPER), "--preset", "happy", "--intensity", "0.6", "-o", str(out)]) == 0
    )
    one = tmp_path / "one.png"
    assert (
        main(["render", str(HOPPER), "--preset", "happy", "--intensity", "0.6", "-o", str(one)])
        == 0
    )
    np.testing.assert_array_equal(read_image(out / "hopper.png"), read_image(one))
    assert sorted(p.name for p in out.iterdir()) == ["hopper.png"]  # the old form: no manifest


@pytest.mark.gl
def test_template_collisions_are_refused_before_any_work(tmp_path, capsys):
    code = main(
        [
            "batch",
            str(ASTRONAUT),
            "--preset",
            "happy",
            "--intensity",
            "0,1",
            "--template",
            "{stem}",
            "-o",
            str(tmp_path / "out"),
        ]
    )
    assert code == 2
    assert "put {preset}, {intensity} and {variant} in --template" in capsys.readouterr().err
    assert not list((tmp_path / "out").iterdir())


# --------------------------------------------------------------------------- fields


@pytest.mark.gl
def test_renderer_field_is_the_inverse_map(gl):
    controls = [ControlVector(30, 26, 9, 6, angle=40), ControlVector(14, 30, 6, 3, angle=200)]
    field = gl.field((48, 56, 3), controls)
    assert field.dtype == np.float32 and field.shape == (48, 56, 2)
    np.testing.assert_array_equal(field, gl.inverse_map((48, 56), controls)[..., :2])
    expected = reference.inverse_map((48, 56), controls)
    assert np.abs(field - expected).max() < 0.1  # the field-grid bound of the README


@pytest.mark.gl
def test_exported_fields_reproduce_the_renders(tmp_path, gl):
    spec = load_job(
        None,
        {
            "output": tmp_path / "out",
            "presets": ["surprise", "happy"],
            "intensity": ["0.5,1"],
            "no_detail": True,
            "creases": 0,  # the field moves pixels; detail and creases shade them
            "export_field": True,
            "mouth": "closed",  # one source position per pixel
            "flo": True,
        },
        inputs=[HOPPER],
    )
    run_job(spec, renderer=gl, progress=False)
    image = read_image(HOPPER).astype(np.float64)
    for row in _rows(tmp_path / "out"):
        out = read_image(tmp_path / "out" / row["output"])
        field = np.load(tmp_path / "out" / row["field"])
        assert field.dtype == np.float32 and field.shape == (*out.shape[:2], 2)
        sampled = reference.bilinear_sample(image, field.astype(np.float64))
        # 8-bit rounding of the render and the GPU's own bilinear weights: 2 levels
        assert np.abs(np.rint(sampled) - out).max() <= 2, row["output"]
        flo = read_flo(tmp_path / "out" / row["output"].replace(".png", ".flo"))
        np.testing.assert_allclose(flo[10, 20] + (20.5, 10.5), field[10, 20], atol=1e-4)


@pytest.mark.gl
def test_pushed_forward_landmarks_are_where_the_detector_finds_them(tmp_path, gl):
    pytest.importorskip("dlib")
    from elasticgl.face.landmarks import detect_landmarks, save_landmarks

    image = read_image(HOPPER)
    detected = detect_landmarks(image)
    save_landmarks(tmp_path / "hopper.json", detected)
    spec = load_job(
        None,
        {
            "output": tmp_path / "out",
            "presets": ["surprise"],
            "no_detail": True,
            "landmarks": tmp_path / "hopper.json",
            "export_field": True,
            "mouth": "closed",  # one source position per pixel
            # shading only: the crease layer's surprise folds (lids, brows) move dlib's
            # points on the render by more than its own spread (measured 0.039 IOD mean
            # against 0.032 allowed), which is the detector's error, not the field's
            "creases": 0,
        },
        inputs=[HOPPER],
    )
    run_job(spec, renderer=gl, progress=False)
    row = _rows(tmp_path / "out")[0]
    pushed = np.array(json.loads(row["output_landmarks"]))
    found = detect_landmarks(read_image(tmp_path / "out" / row["output"]))
    iod = interocular_distance(detected)
    # exact: the exported field takes every pushed-forward landmark back to the input's
    field = np.load(tmp_path / "out" / row["field"]).astype(np.float64)
    back = reference.bilinear_sample(field, pushed)
    assert np.abs(back - detected).max() < 0.15
    # the detector on the render follows the motion; its own spread on a warped face is
    # several % of IOD (measured 1.6-4.4 % mean over 6 presets on 5 frontal faces), so the
    # bound is the measured one, and the pushed points must beat the unmoved ones by 2x
    moved = np.linalg.norm(detected - found, axis=1).mean() / iod
    error = np.linalg.norm(pushed - found, axis=1).mean() / iod
    assert error < 0.05 and error < 0.5 * moved


# --------------------------------------------------------------------------- engines


@pytest.mark.gl
@pytest.mark.slow
def test_two_processes_and_ray_give_the_same_bytes_and_manifest(tmp_path, gl):
    # a copy of Hopper is not a bundled face: its landmarks go through each engine's
    # detection stage (Ray Data CPU tasks on Ray), the astronaut's come from the bundle
    pytest.importorskip("dlib")
    photo = tmp_path / "photo.jpg"
    photo.write_bytes(HOPPER.read_bytes())

    def job(name, **extra):
        options = {"output": tmp_path / name, **SMALL_JOB, **extra}
        return load_job(None, options, inputs=[photo, ASTRONAUT])

    summary = run_job(job("one"), renderer=gl, progress=False)
    assert summary.detected == 1
    reference_rows = _rows(tmp_path / "one")
    names = [r["output"] for r in reference_rows]
    engines = [("two", {"workers": 2})]
    pytest.importorskip("ray.data")  # the ray extra (in .[all], so CI runs this)
    engines.append(("ray", {"engine": "ray", "workers": 2}))
    for folder, options in engines:
        stream = io.StringIO()
        summary = run_job(job(folder, **options), progress=False, stream=stream)
        assert (summary.rendered, summary.detected) == (12, 1), folder
        # only elasticgl's own messages: no Ray Data progress bars, banners or logs
        assert all(line.startswith("elasticgl: ") for line in stream.getvalue().splitlines())
        assert _rows(tmp_path / folder) == reference_rows, folder
        for name in names:
            assert (tmp_path / folder / name).read_bytes() == (
                tmp_path / "one" / name
            ).read_bytes(), (folder, name)


def test_ray_engine_errors_are_one_line(tmp_path, monkeypatch):
    import socket

    from elasticgl.jobs.engines import check_reachable, import_ray

    monkeypatch.setitem(sys.modules, "ray.data", None)  # Ray without its Data extra
    with pytest.raises(UserError, match=r"^--engine ray needs Ray Data: pip install"):
        import_ray()
    with socket.socket() as closed:  # a free port that nothing listens on
        closed.bind(("127.0.0.1", 0))
        port = closed.getsockname()[1]
    with pytest.raises(UserError, match=rf"^--address 127.0.0.1:{port}: cannot reach") as err:
        check_reachable(f"127.0.0.1:{port}")
    assert "\n" not in str(err.value)

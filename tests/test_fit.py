"""Tests for elasticgl.face.fit: control vectors fitted from an example pair (docs/method.md E4)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import elasticgl
from elasticgl.apps.cli import command as cli
from elasticgl.core.folds import find_folds
from elasticgl.errors import UserError
from elasticgl.face.frame import Similarity, interocular_distance
from elasticgl.face.fit import MIN_JACOBIAN_DET, SIGMA_SET, FitResult, fit
from elasticgl.io.images import read_image, write_image
from elasticgl.face.landmarks import (
    JAW,
    LEFT_BROW,
    MOUTH_OUTER,
    RIGHT_BROW,
    sample_landmarks,
    save_landmarks,
)
from elasticgl.face.presets import Anchor, Preset, PresetVector, load_preset, save_preset
from elasticgl.core.reference import displacement
from elasticgl.resources import data_dir

HOPPER = data_dir() / "hopper.jpg"
#: Where the random presets put their vectors: the lips, the lower jaw, the brows: places
#: expressions move. (Vectors on the eye corners or the nose bridge move the points the
#: head-motion similarity is fitted on, so part of their motion is, by design, taken for
#: head motion; see docs/fit.md.)
MOVING_SITES = (*MOUTH_OUTER, *JAW[5:12])
BROW_SITES = (*RIGHT_BROW, *LEFT_BROW)
#: Eye corners, nose bridge, upper jaw: the random presets of the round-trip tests leave them
#: (nearly) still; the robust head motion copes without that, see the head-motion tests.
STABLE = [36, 39, 42, 45, 27, 28, 29, 30, 0, 1, 15, 16]


@pytest.fixture(scope="module")
def hopper() -> np.ndarray:
    return sample_landmarks("hopper")


@pytest.fixture(scope="module")
def photo() -> np.ndarray:
    return read_image(HOPPER)


def random_preset(
    rng: np.random.Generator, points: np.ndarray, count: int
) -> tuple[Preset, tuple[elasticgl.ControlVector, ...]]:
    """A random landmark-anchored preset and its placement on ``points``.

    Vectors sit on distinct landmarks of :data:`MOVING_SITES` (sigma 0.08-0.18 IOD) or of
    the brows (0.08-0.12 IOD), with random directions and d0 = 0.2-0.6 sigma; drawn again
    until the placed warp is fold-free and moves the head-motion points by < 0.3% IOD.
    """
    iod = interocular_distance(points)
    stable = STABLE
    while True:
        vectors = []
        for site in rng.choice([*MOVING_SITES, *BROW_SITES], count, replace=False):
            sigmas = SIGMA_SET[:3] if site in MOVING_SITES else SIGMA_SET[:2]
            sigma = float(rng.choice(sigmas))
            vectors.append(
                PresetVector(
                    anchor=Anchor.of(int(site)),
                    sigma=sigma,
                    d0=float(rng.uniform(0.2, 0.6) * sigma),
                    angle=float(rng.uniform(-180.0, 180.0)),
                )
            )
        preset = Preset("truth", "random vectors", tuple(vectors))
        controls = preset.place(points, use_detail=False).controls
        moved = np.hypot(*displacement(points[stable], controls).T).max()
        if moved < 0.003 * iod and not _folds(controls, (600, 512), step=3.0):
            return preset, controls


def _folds(controls, shape, *, step: float) -> bool:
    return find_folds(controls, shape, step=step).folds


def _face_box(points: np.ndarray) -> tuple[slice, slice]:
    x0, y0 = np.floor(points.min(axis=0)).astype(int) - 10
    x1, y1 = np.ceil(points.max(axis=0)).astype(int) + 10
    return slice(y0, y1), slice(x0, x1)


# --------------------------------------------------------------------------- round trip


@pytest.mark.gl
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_round_trip_reproduces_a_random_preset(gl, hopper, photo, tmp_path, seed):
    """A random 6-vector preset applied to the sample's landmarks is fitted back.

    Landmark residual below 1% of the IOD, and the two presets render nearly the same
    image: the mean absolute difference over the face (the landmarks' box + 10 px) is
    below 0.25 grey levels and below 10% of the no-warp difference. Measured on 20 seeds
    of this generator (llvmpipe): at most 0.08 grey levels, 3% of the no-warp difference;
    the fitted preset goes through the TOML file unchanged.
    """
    rng = np.random.default_rng(seed)
    _truth, controls = random_preset(rng, hopper, 6)
    expressive = hopper + displacement(hopper, controls)
    result = fit(hopper, expressive)
    assert isinstance(result, FitResult)
    assert result.rms_before_pct > 1.0
    assert result.rms_after_pct < 1.0
    assert result.min_det >= MIN_JACOBIAN_DET

    path = tmp_path / "fitted.toml"
    save_preset(path, result.preset)
    placed = load_preset(path).place(hopper, use_detail=False).controls
    np.testing.assert_allclose(
        displacement(hopper, placed), displacement(hopper, result.controls), atol=1e-9
    )

    want = gl.warp(photo, controls).astype(np.float64)
    got = gl.warp(photo, placed).astype(np.float64)
    rows, cols = _face_box(hopper)
    diff = np.abs(want - got)[rows, cols].mean()
    no_warp = np.abs(want - photo)[rows, cols].mean()
    assert diff < 0.25, (diff, no_warp)
    assert diff < 0.1 * no_warp, (diff, no_warp)


def test_fit_recovers_a_sparse_preset_exactly(hopper):
    """Vectors on the candidate sites and sigmas come back: same landmarks, same sigmas."""
    rng = np.random.default_rng(3)
    truth, controls = random_preset(rng, hopper, 6)
    result = fit(hopper, hopper + displacement(hopper, controls), vectors=6)
    got = sorted((v.anchor.indices, v.sigma) for v in result.preset.expanded_vectors)
    want = sorted((v.anchor.indices, v.sigma) for v in truth.vectors)
    assert got == want
    for v in result.preset.vectors:
        t = next(u for u in truth.vectors if u.anchor == v.anchor and u.sigma == v.sigma)
        assert v.d0 == pytest.approx(t.d0, rel=0.03)
        assert math.remainder(v.angle - t.angle, 360.0) == pytest.approx(0.0, abs=2.0)


# --------------------------------------------------------------------------- invariance


def _similar(a: FitResult, b: FitResult) -> None:
    ta = [v.to_table() for v in a.preset.vectors]
    tb = [v.to_table() for v in b.preset.vectors]
    assert [t["anchor"] for t in ta] == [t["anchor"] for t in tb]
    assert [t.get("mirror", False) for t in ta] == [t.get("mirror", False) for t in tb]
    for key in ("sigma", "d0", "angle"):
        np.testing.assert_allclose([t[key] for t in ta], [t[key] for t in tb], atol=1e-7)
    assert a.rms_after_px == pytest.approx(b.rms_after_px, abs=1e-7)
    assert a.rms_before_px == pytest.approx(b.rms_before_px, abs=1e-7)


def test_a_similarity_on_the_expressive_landmarks_changes_nothing(hopper):
    """Head motion (move, turn, zoom) of the expressive photo is removed exactly."""
    rng = np.random.default_rng(4)
    _truth, controls = random_preset(rng, hopper, 5)
    expressive = hopper + displacement(hopper, controls)
    base = fit(hopper, expressive)
    moved = Similarity(1.12, math.radians(-7.0), (25.0, -14.0)).apply(expressive)
    _similar(base, fit(hopper, moved))


def test_a_similarity_on_both_faces_gives_the_same_preset(hopper):
    """The preset is in canonical units: scaling or turning the whole pair does not matter."""
    rng = np.random.default_rng(5)
    _truth, controls = random_preset(rng, hopper, 5)
    expressive = hopper + displacement(hopper, controls)
    base = fit(hopper, expressive)
    sim = Similarity(0.6, math.radians(12.0), (-40.0, 30.0))
    other = fit(sim.apply(hopper), sim.apply(expressive))
    for a, b in zip(base.preset.vectors, other.preset.vectors, strict=True):
        assert a.anchor == b.anchor and a.sigma == b.sigma
        assert a.d0 == pytest.approx(b.d0, abs=1e-7)
        assert a.angle == pytest.approx(b.angle, abs=1e-5)
    assert base.rms_after_pct == pytest.approx(other.rms_after_pct, abs=1e-6)


# --------------------------------------------------------------------------- noise


def test_landmark_noise_grows_the_error_gracefully(hopper):
    """Gaussian landmark noise of RMS n% IOD: the fitted motion stays within n% of the truth.

    The residual against the noisy targets is about the noise itself (noise cannot be
    fitted by smooth vectors); the error against the noise-free motion is smaller than the
    noise (the fit averages it), grows with it, and the warp stays fold-free.
    """
    rng = np.random.default_rng(6)
    _truth, controls = random_preset(rng, hopper, 6)
    clean = hopper + displacement(hopper, controls)
    iod = interocular_distance(hopper)
    errors = []
    for noise in (0.5, 1.0, 2.0):
        jitter = np.random.default_rng(60).normal(0.0, noise / 100 * iod / math.sqrt(2), (68, 2))
        result = fit(hopper, clean + jitter)
        error = 100 * np.sqrt(np.mean(np.sum((result.fitted - clean) ** 2, axis=1))) / iod
        assert error < noise, (noise, error)
        assert result.rms_after_pct < 1.5 * noise + 0.2, (noise, result.rms_after_pct)
        assert result.min_det >= MIN_JACOBIAN_DET
        errors.append(error)
    assert errors[0] < errors[2]


# --------------------------------------------------------------------------- special cases


def test_identical_pair_gives_an_empty_preset(hopper):
    result = fit(hopper, hopper)
    assert result.preset.vectors == ()
    assert result.controls == ()
    assert result.rms_before_px < 1e-9 and result.rms_after_px < 1e-9
    # a pure head motion is no expression either
    moved = fit(hopper, Similarity(1.3, 0.2, (9.0, -4.0)).apply(hopper))
    assert moved.preset.vectors == ()
    assert moved.rms_before_px < 1e-9


def test_vectors_limit_and_zero(hopper):
    rng = np.random.default_rng(7)
    _truth, controls = random_preset(rng, hopper, 6)
    expressive = hopper + displacement(hopper, controls)
    for n in (0, 1, 3):
        result = fit(hopper, expressive, vectors=n)
        assert result.vector_count <= n
    assert fit(hopper, expressive, vectors=0).preset.vectors == ()
    assert (
        fit(hopper, expressive, vectors=3).rms_after_px
        < fit(hopper, expressive, vectors=1).rms_after_px
    )


def test_one_sigma_given(hopper):
    rng = np.random.default_rng(8)
    _truth, controls = random_preset(rng, hopper, 4)
    result = fit(hopper, hopper + displacement(hopper, controls), sigma=0.15)
    assert result.preset.vectors
    assert {v.sigma for v in result.preset.vectors} == {0.15}
    assert result.rms_after_pct < 0.6 * result.rms_before_pct


def test_symmetric_motion_is_written_with_mirror(hopper):
    """A preset of mirrored vectors comes back as mirrored vectors."""
    vectors = (
        PresetVector(anchor=Anchor.of(48), sigma=0.18, d0=0.09, angle=150.0, mirror=True),
        PresetVector(anchor=Anchor.of(58), sigma=0.12, d0=0.04, angle=-70.0, mirror=True),
    )
    controls = Preset("smile", "symmetric", vectors).place(hopper, use_detail=False).controls
    result = fit(hopper, hopper + displacement(hopper, controls))
    assert result.rms_after_pct < 0.1
    mirrored = [v for v in result.preset.vectors if v.mirror]
    assert len(mirrored) >= 2
    assert {v.anchor.indices[0] for v in mirrored} >= {48, 58}


def test_a_motion_that_would_fold_is_shrunk_until_fold_free(hopper):
    """Upper and lower lips crossing each other: the fit must not fold the skin."""
    iod = interocular_distance(hopper)
    expressive = hopper.copy()
    expressive[[50, 51, 52, 61, 62, 63]] += (0.0, 0.25 * iod)  # upper lip far down
    expressive[[56, 57, 58, 65, 66, 67]] -= (0.0, 0.25 * iod)  # lower lip far up
    # single vectors: cross-validation sees no smooth motion here (mirrored ones predict a
    # held-out lip point from its twin, so the automatic symmetric fit places a few)
    auto = fit(hopper, expressive, symmetric="off")
    assert auto.preset.vectors == () and "cross-validation" in auto.notes[0]
    symmetric = fit(hopper, expressive)
    assert symmetric.min_det >= MIN_JACOBIAN_DET
    assert not _folds(symmetric.controls, (600, 512), step=1.0)
    result = fit(hopper, expressive, vectors=8)
    assert any("fold check" in note for note in result.notes)
    assert result.min_det >= MIN_JACOBIAN_DET
    assert not _folds(result.controls, (600, 512), step=1.0)
    assert result.rms_after_px < result.rms_before_px


# --------------------------------------------------------------------------- errors


def test_bad_landmarks_are_one_line_user_errors(hopper):
    for bad, words in (
        (hopper[:67], "68 (x, y) points"),
        (np.zeros((68, 3)), "68 (x, y) points"),
        ("not points", "68 (x, y) points"),
    ):
        with pytest.raises(UserError, match=r"expressive landmarks") as info:
            fit(hopper, bad)
        assert words in str(info.value)
        assert "\n" not in str(info.value)
    nan = hopper.copy()
    nan[30, 1] = np.nan
    with pytest.raises(UserError, match=r"neutral landmarks: landmark 30 has a non-finite"):
        fit(nan, hopper)
    with pytest.raises(UserError, match=r"vectors must be"):
        fit(hopper, hopper, vectors=-1)
    with pytest.raises(UserError, match=r"vectors must be"):
        fit(hopper, hopper, vectors=2.5)  # type: ignore[arg-type]
    with pytest.raises(UserError, match=r"sigma must be"):
        fit(hopper, hopper, sigma=0.0)
    with pytest.raises(UserError, match=r"sigma must be"):
        fit(hopper, hopper, sigma="wide")


def _run(capsys, *argv) -> tuple[int, str, str]:
    status = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def test_cli_errors_exit_2_with_one_line(tmp_path, capsys, hopper):
    out = tmp_path / "fit.toml"
    status, _, err = _run(capsys, "fit", tmp_path / "missing.jpg", HOPPER, "-o", out)
    assert status == 2 and err.count("\n") == 1 and "missing.jpg: no such file" in err
    short = tmp_path / "short.json"
    short.write_text('{"landmarks": ' + str(hopper[:67].tolist()) + "}")
    status, _, err = _run(capsys, "fit", HOPPER, HOPPER, "--landmarks-expressive", short, "-o", out)
    assert status == 2 and err.count("\n") == 1 and "67 landmark points" in err
    gone = tmp_path / "gone.txt"
    status, _, err = _run(capsys, "fit", HOPPER, HOPPER, "--landmarks-neutral", gone, "-o", out)
    assert status == 2 and err.count("\n") == 1 and "gone.txt: no such landmark file" in err
    status, _, err = _run(capsys, "fit", HOPPER, HOPPER, "-o", tmp_path / "fit.png")
    assert status == 2 and "allowed: .toml" in err
    status, _, err = _run(capsys, "fit", HOPPER, HOPPER, "-o", out, "--report", tmp_path / "r.x")
    assert status == 2 and "unknown output extension" in err
    assert not out.exists()
    with pytest.raises(SystemExit) as info:
        cli.main(["fit", str(HOPPER), str(HOPPER), "-o", str(out), "--sigma", "-1"])
    assert info.value.code == 2


@pytest.mark.gl
@pytest.mark.slow  # 3-5 s: a dense fit, the same-person check and two renders
def test_cli_fit_report_and_transfer(gl, tmp_path, capsys, hopper, photo):
    """The whole user path: a pair of photos -> a preset and a report -> another face."""
    rng = np.random.default_rng(9)
    _truth, controls = random_preset(rng, hopper, 5)
    expressive = hopper + displacement(hopper, controls)
    smile = tmp_path / "smile.png"
    write_image(smile, gl.warp(photo, controls))
    # the expressive landmarks as a CK+ text file, the neutral ones as JSON
    ck = tmp_path / "smile_landmarks.txt"
    ck.write_text("".join(f"   {x:.7e}   {y:.7e}\n" for x, y in expressive))
    neutral_json = tmp_path / "neutral.json"
    save_landmarks(neutral_json, hopper)
    preset_path = tmp_path / "mine.toml"
    report = tmp_path / "report.png"
    status, out, err = _run(
        capsys,
        "fit",
        HOPPER,
        smile,
        "--landmarks-neutral",
        neutral_json,
        "--landmarks-expressive",
        ck,
        "-o",
        preset_path,
        "--report",
        report,
        "--sigma",  # one sigma and a fixed count keep the dense fit quick
        "0.18",
        "--vectors",
        "8",
    )  # not -q: it silences the summary
    assert status == 0, err
    assert "residual RMS after the fit" in out
    from elasticgl.face.flow import flow_available

    assert ("dense residual" in out) == flow_available()
    assert "warning" not in err  # the same person: no warning
    preset = load_preset(preset_path)
    assert preset.name == "mine" and preset.vectors
    picture = read_image(report)
    assert picture.shape[0] > 600 and picture.shape[1] > 600
    # the preset applies to another face in one more command
    astronaut = data_dir() / "astronaut.png"
    rendered = tmp_path / "astronaut_mine.png"
    status, _, err = _run(
        capsys, "render", astronaut, "--preset", preset_path, "-q", "-o", rendered
    )
    assert status == 0, err
    assert read_image(rendered).shape == read_image(astronaut).shape


# --------------------------------------------------------------------------- head motion


def _eye_corner_expression(points: np.ndarray) -> tuple[elasticgl.ControlVector, ...]:
    """Lids and brows that pull the four eye corners outward and up by 6-9% IOD."""
    vectors = (
        PresetVector(anchor=Anchor.of(36), sigma=0.12, d0=0.09, angle=160.0, mirror=True),
        PresetVector(anchor=Anchor.of(39), sigma=0.08, d0=0.05, angle=60.0, mirror=True),
        PresetVector(anchor=Anchor.of(19), sigma=0.12, d0=0.06, angle=90.0, mirror=True),
    )
    return Preset("eyes", "eye corners", vectors).place(points, use_detail=False).controls


def test_an_expression_that_moves_the_eye_corners_is_not_read_as_zoom(hopper):
    """The robust head motion: the eye corners move outward, which a fit on them reads as zoom.

    The old estimate (a similarity on the eye corners, nose bridge and upper jaw) reads a
    zoom of over 2%; the robust one (LMedS + Tukey over all landmarks) finds the head
    motion that was applied (here none, then a known one) within 0.1% and 0.05 degrees, and
    gives the moved eye corners weight 0.
    """
    from elasticgl.face.frame import fit_similarity
    from elasticgl.face.head_motion import estimate_head_motion

    expressive = hopper + displacement(hopper, _eye_corner_expression(hopper))
    corners = [36, 39, 42, 45]
    old = np.zeros(68)
    old[[*corners, 27, 28, 29, 30]] = 1.0
    old[[0, 1, 15, 16]] = 0.5
    assert abs(fit_similarity(expressive, hopper, weights=old).s - 1.0) > 0.02
    for applied in (Similarity(), Similarity(1.06, math.radians(-4.0), (15.0, -9.0))):
        head = estimate_head_motion(hopper, applied.apply(expressive))
        removed = head.similarity.compose(applied)  # should be the identity
        assert removed.s == pytest.approx(1.0, abs=1e-3)
        assert math.degrees(removed.angle) == pytest.approx(0.0, abs=0.05)
        np.testing.assert_allclose(removed.t, (0.0, 0.0), atol=0.3)
        assert np.all(head.weights[corners] == 0.0)
    result = fit(hopper, Similarity(1.06, 0.1, (4.0, 2.0)).apply(expressive))
    assert result.rms_after_pct < 0.3 < result.rms_before_pct
    head_line = next(line for line in result.summary() if line.startswith("head motion"))
    assert "scale 0.943" in head_line  # 1 / 1.06


def test_aligned_removes_no_head_motion(hopper, tmp_path, capsys):
    """``aligned=True`` / ``--aligned``: a pure zoom stays in the targets and is fitted."""
    zoomed = Similarity(1.03, 0.0, (-0.03 * 256, -0.03 * 300)).apply(hopper)
    assert fit(hopper, zoomed).preset.vectors == ()  # head motion: nothing to fit
    result = fit(hopper, zoomed, aligned=True)
    assert result.head is not None and result.head.aligned
    assert result.head_motion == Similarity()
    np.testing.assert_array_equal(result.target, zoomed)
    assert result.preset.vectors and result.rms_after_pct < 0.5 * result.rms_before_pct
    # the command line: landmark files, no photos needed beyond the sample
    marks = tmp_path / "zoomed.json"
    save_landmarks(marks, zoomed)
    status, out, err = _run(
        capsys, "fit", HOPPER, HOPPER, "--landmarks-expressive", marks, "--aligned",
        "--landmarks-only", "--force", "-o", tmp_path / "zoom.toml",
    )  # fmt: skip
    assert status == 0, err
    assert "head motion removed: none (--aligned" in out
    assert load_preset(tmp_path / "zoom.toml").vectors


# --------------------------------------------------------------------------- dense fit


@pytest.fixture(scope="module")
def small_pair():
    """Hopper at half size and the same photo warped by vectors between the landmarks.

    The hidden vectors sit on the cheeks and the forehead, off every landmark, so the
    landmarks barely see them: the flow must.
    """
    from elasticgl.core.controls import ControlVector
    from elasticgl.core.reference import warp

    image = read_image(HOPPER)[::2, ::2].copy()
    points = sample_landmarks("hopper") / 2.0
    iod = interocular_distance(points)
    cheek_r = 0.5 * (points[3] + points[48]) + (0.0, -0.1 * iod)
    cheek_l = 0.5 * (points[13] + points[54]) + (0.0, -0.1 * iod)
    controls = (
        ControlVector(*cheek_r, 0.2 * iod, 0.06 * iod, angle=80.0),
        ControlVector(*cheek_l, 0.2 * iod, 0.06 * iod, angle=100.0),
        ControlVector(*(points[51] + (0.0, 0.15 * iod)), 0.15 * iod, 0.04 * iod, angle=-90.0),
    )
    with np.errstate(under="ignore"):
        moved = np.clip(np.rint(255 * warp(image, controls)), 0, 255).astype(np.uint8)
        expressive = points + displacement(points, controls)
    return image, moved, points, expressive, controls


def test_dense_fit_follows_the_flow_between_the_landmarks(small_pair):
    """With OpenCV the flow inside the face is fitted: the field between the landmarks is right.

    One sigma keeps it fast. The dense fit's field at the flow samples is closer to the
    hidden one than the landmark-only fit's, and its residual against the flow drops.
    """
    pytest.importorskip("cv2", reason="the fit extra (opencv-python-headless) is absent")
    from elasticgl.face.fit import fit_photos

    image, moved, points, expressive, controls = small_pair
    dense = fit_photos(image, moved, points, expressive, aligned=True, sigma=0.18, vectors=8)
    sparse = fit_photos(
        image, moved, points, expressive, aligned=True, sigma=0.18, vectors=8, dense=False
    )
    assert dense.dense and not sparse.dense and dense.flow is not None
    samples = dense.samples
    assert samples is not None and samples.used.sum() > 300
    assert dense.dense_after_pct < 0.4 * dense.dense_before_pct
    with np.errstate(under="ignore"):
        truth = displacement(samples.points, controls)
        lonely = displacement(samples.points, sparse.controls)
    err_dense = np.hypot(*(dense.sample_fit - truth).T).mean()
    err_sparse = np.hypot(*(lonely - truth).T).mean()
    # measured: 0.103 px against 0.171 (0.60; the landmark-only fit ties its cheek vectors
    # into mirrored pairs, --symmetric auto, which brings it a little closer than before)
    assert err_dense < 0.65 * err_sparse, (err_dense, err_sparse)
    assert any(v.offset != (0.0, 0.0) for v in dense.preset.vectors)  # grid sites are used
    assert "dense residual" in dense.summary()[2]


def test_without_the_fit_extra_the_landmark_fit_stays_and_says_so(
    small_pair, monkeypatch, tmp_path, capsys
):
    """No OpenCV: landmarks only and one note line; asking for the dense fit is a UserError."""
    import sys

    from elasticgl.face import flow
    from elasticgl.face.fit import fit_photos

    monkeypatch.setitem(sys.modules, "cv2", None)  # `import cv2` raises ImportError
    assert not flow.flow_available()
    image, moved, points, expressive, _controls = small_pair
    result = fit_photos(image, moved, points, expressive, sigma=0.18, vectors=4)
    assert not result.dense
    assert result.notes[0].startswith("landmarks only: the dense fit needs optical flow")
    assert "elasticgl[fit]" in result.notes[0] and "\n" not in result.notes[0]
    with pytest.raises(UserError, match=r"needs OpenCV: pip install 'elasticgl\[fit\]'"):
        fit_photos(image, moved, points, expressive, dense=True)
    # the command says it on one line and still writes the preset
    photo, marks = tmp_path / "smile.png", tmp_path / "smile.json"
    write_image(photo, moved)
    save_landmarks(marks, expressive)
    neutral, neutral_marks = tmp_path / "neutral.png", tmp_path / "neutral.json"
    write_image(neutral, image)
    save_landmarks(neutral_marks, points)
    status, out, err = _run(
        capsys, "fit", neutral, photo, "--landmarks-neutral", neutral_marks,
        "--landmarks-expressive", marks, "--vectors", "4", "--sigma", "0.18", "-o",
        tmp_path / "smile.toml",
    )  # fmt: skip
    assert status == 0, err
    assert sum("landmarks only" in line for line in out.splitlines()) == 1
    assert (tmp_path / "smile.toml").exists()


# --------------------------------------------------------------------------- same person

#: Small copies of real portraits (tests/data/README.md): a same-person pair and another person.
FACES = Path(__file__).resolve().parent / "data"


def _small_face(name: str) -> tuple[np.ndarray, np.ndarray]:
    from PIL import Image

    from elasticgl.face.landmarks import detect_landmarks

    image = Image.open(FACES / f"{name}.jpg").convert("RGB")
    image.thumbnail((280, 280))
    array = np.asarray(image).copy()
    return array, detect_landmarks(array)


@pytest.mark.slow  # 2-3 s: three detections, five descriptors
def test_two_people_get_the_same_person_warning():
    """dlib's face distance: one person below 0.6 (no warning), two people above (warning).

    The test photographs of tests/data reduced to 280 px (the descriptor works on a 150 px
    face chip): measured 0.34 for obama3_neutral/obama_smiling and 0.85 for
    obama3_neutral/biden_turned_smiling (0.33 and 0.85 on the 1024 px originals).
    """
    pytest.importorskip("dlib", reason="the landmarks extra (dlib) is absent")
    from elasticgl.face.identity import SAME_PERSON_DISTANCE, face_descriptor, same_person_warning

    neutral = _small_face("obama3_neutral")
    smiling = _small_face("obama_smiling")
    other = _small_face("biden_turned_smiling")
    a, b, c = (face_descriptor(*face) for face in (neutral, smiling, other))
    assert np.linalg.norm(a - b) < SAME_PERSON_DISTANCE - 0.1
    assert np.linalg.norm(a - c) > SAME_PERSON_DISTANCE + 0.1
    assert same_person_warning("a.jpg", *neutral, "b.jpg", *smiling) is None
    warning = same_person_warning("a.jpg", *neutral, "c.jpg", *other)
    assert warning is not None and "\n" not in warning
    assert "a.jpg and c.jpg look like two different people" in warning
    assert "--force" in warning


def test_cli_warns_about_two_people_unless_forced(tmp_path, capsys):
    """The bundled hopper and astronaut are two people: one warning line; --force: none."""
    pytest.importorskip("dlib", reason="the landmarks extra (dlib) is absent")
    astronaut = data_dir() / "astronaut.png"
    out = tmp_path / "two.toml"
    status, _, err = _run(capsys, "fit", HOPPER, astronaut, "--landmarks-only", "-q", "-o", out)
    assert status == 0
    assert err.count("\n") == 1 and "look like two different people" in err
    status, _, err = _run(
        capsys,
        "fit",
        HOPPER,
        astronaut,
        "--landmarks-only",
        "--force",
        "-q",
        "-o",
        tmp_path / "f.toml",
    )
    assert status == 0 and err == ""

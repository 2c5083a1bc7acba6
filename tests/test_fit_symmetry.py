"""Tests for elasticgl.face.fit_symmetry: the fit's mirrored pairs (``--symmetric``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from elasticgl.apps.cli import command as cli
from elasticgl.core.reference import displacement
from elasticgl.errors import UserError
from elasticgl.face.fit import fit
from elasticgl.face.fit_symmetry import (
    ASYMMETRY_THRESHOLD,
    MIRRORED,
    SINGLE,
    decide,
    pair_asymmetry,
)
from elasticgl.face.frame import CANONICAL_SHAPE, canonical_to_image, interocular_distance
from elasticgl.face.landmark_schema import MIRROR_INDEX
from elasticgl.face.landmarks import sample_landmarks, save_landmarks
from elasticgl.face.presets import Anchor, Preset, PresetVector, load_preset
from elasticgl.resources import data_dir

HOPPER = data_dir() / "hopper.jpg"
#: A face that is exactly mirror-symmetric about x = 300 px (the canonical shape, 100 px IOD
#: up to the shape's own scale): a preset placed on it is symmetric exactly when its
#: vectors are mirrored pairs.
SYMMETRIC_FACE = CANONICAL_SHAPE * (100.0, 100.0) + (300.0, 320.0)
PAIRED = np.array(MIRROR_INDEX) != np.arange(68)
MOUTH_CORNERS = (48, 54)


@pytest.fixture(scope="module")
def hopper() -> np.ndarray:
    return sample_landmarks("hopper")


def _smile() -> Preset:
    """A symmetric smile: both corners up and out, the lower lip down a little."""
    vectors = (
        PresetVector(anchor=Anchor.of(48), sigma=0.18, d0=0.08, angle=150.0, mirror=True),
        PresetVector(anchor=Anchor.of(59), sigma=0.12, d0=0.03, angle=-80.0, mirror=True),
    )
    return Preset("smile", "symmetric", vectors)


def _noisy(points: np.ndarray, seed: int, pct: float) -> np.ndarray:
    """``points`` with Gaussian noise of ``pct`` % of the IOD per coordinate (a detector)."""
    rng = np.random.default_rng(seed)
    return points + rng.normal(0.0, pct / 100 * interocular_distance(points), points.shape)


def _canonical_motion(face: np.ndarray, preset: Preset) -> np.ndarray:
    """(68, 2) the preset's displacement placed on ``face``, in its canonical frame (IOD)."""
    controls = preset.place(face, use_detail=False).controls
    with np.errstate(under="ignore"):
        d = displacement(face, controls)
    return canonical_to_image(face).inverse().apply_vectors(d)


def _mirror_error(motion: np.ndarray) -> float:
    """RMS over the paired landmarks of ``m_i - M m_twin`` (IOD): 0 for a symmetric motion."""
    twin = motion[list(MIRROR_INDEX)] * (-1.0, 1.0)
    return float(np.sqrt(np.mean(np.sum((motion - twin)[PAIRED] ** 2, axis=1))))


def test_the_measure_reads_mirror_images_0_and_one_sided_1():
    m = np.zeros((68, 2))
    m[48], m[54] = (-0.1, -0.05), (0.1, -0.05)  # mirror images
    m[36] = (0.0, 0.1)  # its twin 45 still
    m[17], m[26] = (0.1, 0.0), (0.1, 0.0)  # a copy across the midline: a sideways shift
    a = pair_asymmetry(m)
    assert a[48] == pytest.approx(0.0) and a[54] == pytest.approx(0.0)
    assert a[36] == pytest.approx(1.0) and a[45] == pytest.approx(1.0)
    assert a[17] == pytest.approx(2.0)
    assert a[30] == 0.0  # the nose tip is its own twin
    kind = decide(CANONICAL_SHAPE, m).kind
    assert kind[48] == kind[54] == MIRRORED and kind[36] == kind[45] == SINGLE
    assert kind[17] == SINGLE
    assert 0.0 < ASYMMETRY_THRESHOLD < 1.0


def test_a_symmetric_smile_comes_back_mirrored_and_transfers_symmetric(hopper):
    """A symmetric smile with detector noise: mirrored vectors, a symmetric placement."""
    smile = _smile()
    expressive = _noisy(hopper + displacement(hopper, smile.place(hopper).controls), 1, 0.4)
    auto = fit(hopper, expressive)
    single = fit(hopper, expressive, symmetric="off")
    assert auto.symmetry is not None and auto.symmetry.mode == "auto"
    assert auto.symmetry.mirrored[list(MOUTH_CORNERS)].all()
    moving = [v for v in auto.preset.vectors if v.d0 > 0.01]
    assert moving and all(v.mirror for v in moving), [v.label for v in moving]
    assert not any(v.mirror for v in single.preset.vectors)
    # placed on an exactly symmetric face, the mirrored fit moves both sides alike
    # (1e-9: the mirrored twin is placed by the same formula, only float rounding differs)
    got = _canonical_motion(SYMMETRIC_FACE, auto.preset)
    assert _mirror_error(got) < 1e-9
    # single vectors copy the noise's asymmetry (small on this clean pair: 4e-4 IOD)
    assert _mirror_error(_canonical_motion(SYMMETRIC_FACE, single.preset)) > 1e-4
    # and it is the smile: the corners go up and out by what the true smile moves them
    want = _canonical_motion(SYMMETRIC_FACE, smile)
    np.testing.assert_allclose(got[list(MOUTH_CORNERS)], want[list(MOUTH_CORNERS)], atol=0.01)
    assert "symmetric auto" in " ".join(auto.summary())


def test_a_one_sided_smirk_stays_one_sided(hopper):
    """One corner up: single vectors; placed on a symmetric face the other corner stays."""
    smirk = Preset(
        "smirk",
        "one-sided",
        (PresetVector(anchor=Anchor.of(54), sigma=0.18, d0=0.09, angle=40.0),),
    )
    expressive = _noisy(hopper + displacement(hopper, smirk.place(hopper).controls), 2, 0.2)
    result = fit(hopper, expressive)
    assert result.symmetry is not None
    assert not result.symmetry.mirrored[list(MOUTH_CORNERS)].any()
    assert not any(v.mirror for v in result.preset.vectors if v.d0 > 0.01)
    got = np.hypot(*_canonical_motion(SYMMETRIC_FACE, result.preset)[list(MOUTH_CORNERS)].T)
    want = np.hypot(*_canonical_motion(SYMMETRIC_FACE, smirk)[list(MOUTH_CORNERS)].T)
    assert got[1] == pytest.approx(want[1], rel=0.1)  # the moving corner, 54
    assert got[0] < 0.1 * got[1]  # the quiet one
    # forced on, the smirk is split over both sides: the mode does what it says
    forced = fit(hopper, expressive, symmetric="on")
    both = np.hypot(*_canonical_motion(SYMMETRIC_FACE, forced.preset)[list(MOUTH_CORNERS)].T)
    assert both[0] == pytest.approx(both[1], rel=1e-6)


def test_the_shift_and_roll_a_head_turn_leaves_are_not_read_as_asymmetry():
    """A symmetric smile plus a sideways shift and a 3 degree roll: after a head turn the
    rigid part is removed before measuring (the corners read symmetric); without a turn
    it is motion like any other."""
    q = CANONICAL_SHAPE
    smile = np.zeros((68, 2))
    smile[[48, 60]] = (-0.08, -0.06)
    smile[[54, 64]] = (0.08, -0.06)
    centre = q.mean(axis=0)
    roll = math.radians(3.0)
    rigid = np.column_stack([0.06 - roll * (q[:, 1] - centre[1]), roll * (q[:, 0] - centre[0])])
    turned = decide(q, smile + rigid, turned=True)
    assert turned.shift == pytest.approx(0.06, abs=0.005)
    assert turned.roll_deg == pytest.approx(3.0, abs=0.3)
    assert turned.mirrored[[48, 54, 60, 64]].all()
    assert f"roll {turned.roll_deg:+.1f} deg" in turned.line()
    flat = decide(q, smile + rigid)
    assert flat.shift == 0.0 and flat.roll_deg == 0.0
    assert not flat.mirrored[[48, 54]].all()
    assert decide(q, smile + rigid, "off", turned=True).rigid(q).max() == 0.0


def test_bad_mode_is_a_one_line_user_error(hopper, tmp_path, capsys):
    with pytest.raises(UserError, match=r"symmetric: 'both' is not one of auto, on, off"):
        fit(hopper, hopper, symmetric="both")
    with pytest.raises(SystemExit) as info:
        cli.main(["fit", str(HOPPER), str(HOPPER), "-o", str(tmp_path / "f.toml"),
                  "--symmetric", "maybe"])  # fmt: skip
    assert info.value.code == 2
    assert "--symmetric" in capsys.readouterr().err


def test_cli_records_the_choice_in_the_preset(hopper, tmp_path, capsys):
    """``--symmetric``: the preset's description says which; off writes no mirror."""
    smile = _smile()
    marks = tmp_path / "smile.json"
    save_landmarks(
        marks, _noisy(hopper + displacement(hopper, smile.place(hopper).controls), 3, 0.2)
    )
    written = {}
    for mode in ("auto", "off"):
        out = tmp_path / f"{mode}.toml"
        status = cli.main(
            ["fit", str(HOPPER), str(HOPPER), "--landmarks-expressive", str(marks),
             "--aligned", "--landmarks-only", "--force", "--symmetric", mode, "-o", str(out)]
        )  # fmt: skip
        stdout = capsys.readouterr().out
        assert status == 0
        assert f"symmetric {mode}" in stdout
        written[mode] = load_preset(out)
    assert "symmetric auto: mirrored vectors on" in written["auto"].description
    assert any(v.mirror for v in written["auto"].vectors)
    assert "symmetric off" in written["off"].description
    assert not any(v.mirror for v in written["off"].vectors)

"""Tests for elasticgl.face.fit_mouth: where the example's lips are apart, the fit opens them.

Synthetic pairs built here: a known two-sided expression (vectors that move the upper or
the lower side of the mouth, and a jaw drop) placed on a closed neutral face, read as a
render reads it (:func:`elasticgl.face.mouth.moved_landmarks`), plus a known head motion.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from elasticgl.apps.cli import command as cli
from elasticgl.face.fit import fit
from elasticgl.face.fit_mouth import inner_gap, opens
from elasticgl.face.fit_pose import lift_neutral, rotation
from elasticgl.face.fit_pose import RigidPose
from elasticgl.face.frame import Similarity, interocular_distance
from elasticgl.face.landmarks import sample_landmarks, save_landmarks
from elasticgl.face.mouth import mouth_geometry, moved_landmarks
from elasticgl.face.mouth_spec import PresetMouth
from elasticgl.face.presets import Anchor, Preset, PresetVector, load_preset
from elasticgl.resources import data_dir

HOPPER = data_dir() / "hopper.jpg"


@pytest.fixture(scope="module")
def hopper() -> np.ndarray:
    return sample_landmarks("hopper")


def _opening(points: np.ndarray, jaw: float = 0.12) -> np.ndarray:
    """Landmarks of a smile that parts the lips: the upper lip up, the lower lip down (one
    side each), the corners out and up (both sides), and a jaw drop of ``jaw`` IOD."""
    vectors = (
        PresetVector(anchor=Anchor.of(62), sigma=0.12, d0=0.05, angle=90.0, side="upper"),
        PresetVector(anchor=Anchor.of(66), sigma=0.12, d0=0.05, angle=-90.0, side="lower"),
        PresetVector(anchor=Anchor.of(48), sigma=0.18, d0=0.06, angle=150.0, mirror=True),
    )
    preset = Preset("open", "test", vectors, mouth=PresetMouth(jaw=jaw))
    placed = preset.place(points, use_detail=False, mouth=True, pose=False)
    both, layer = mouth_geometry(points, placed.controls, placed.sides, placed.jaw)
    assert layer is not None
    with np.errstate(under="ignore"):
        return moved_landmarks(points, both, layer)


def test_a_known_opening_comes_back_as_an_opening(hopper):
    """The fit of an opened pair is two-sided: the preset has a ``[mouth]`` table, its
    vectors near the lips move their own side, the jaw drop is the chin's, and the fitted
    landmarks (read as a render reads them) part the lips as the example does."""
    opened = _opening(hopper)
    assert opens(hopper, opened) and inner_gap(opened) - inner_gap(hopper) > 0.15
    result = fit(hopper, opened)
    preset = result.preset
    assert preset.mouth is not None
    assert preset.mouth.jaw == pytest.approx(0.12, abs=0.03)
    sides = {v.side for v in preset.vectors}
    assert None not in sides and sides & {"upper", "lower"}
    assert inner_gap(result.fitted) == pytest.approx(inner_gap(opened), abs=0.02)
    assert result.rms_after_pct < 1.0 < result.rms_before_pct
    assert "mouth: inner lips" in " ".join(result.summary())
    # the one-sided fit of the same pair cannot part them: a continuous warp only stretches
    closed = fit(hopper, opened, mouth=False)
    assert closed.preset.mouth is None and all(v.side is None for v in closed.preset.vectors)
    assert inner_gap(closed.fitted) < inner_gap(opened) - 0.1


def test_an_opening_under_a_head_turn_comes_back_without_the_turn(hopper):
    """The same opening, then the head turns 15 degrees, tilts, rolls and zooms: the fit
    opens the mouth as far and puts no vector on the jaw line or the nose."""
    iod = interocular_distance(hopper)
    opened = _opening(hopper, jaw=0.1)
    depth, _face = lift_neutral(hopper)
    rot = rotation(np.radians([4.0, 0.0, 0.0])) @ rotation(np.radians([0.0, 15.0, 0.0]))
    rot = rotation(np.radians([0.0, 0.0, -3.0])) @ rot
    motion = RigidPose(1.08, rot, np.array([-20.0, 9.0]))
    expressive = motion.project(np.column_stack([opened, depth]))
    result = fit(hopper, expressive)
    assert np.hypot(*(result.target - opened).T).max() < 0.003 * iod
    assert result.preset.mouth is not None
    assert result.preset.mouth.jaw == pytest.approx(0.1, abs=0.03)
    assert inner_gap(result.fitted) == pytest.approx(inner_gap(opened), abs=0.02)
    rigid = {*range(17), *range(27, 36)}
    assert not {v.anchor.indices[0] for v in result.preset.vectors} & rigid


def test_a_closed_example_keeps_the_preset_closed(hopper):
    """A smile whose lips stay together: no ``[mouth]`` table, no sides (as before)."""
    vectors = (PresetVector(anchor=Anchor.of(48), sigma=0.18, d0=0.06, angle=150.0, mirror=True),)
    placed = Preset("smile", "t", vectors).place(hopper, use_detail=False, pose=False)
    from elasticgl.core.reference import displacement

    smile = hopper + displacement(hopper, placed.controls)
    assert not opens(hopper, smile)
    result = fit(Similarity(1.02, math.radians(2.0), (3.0, 1.0)).apply(hopper), smile)
    assert result.preset.mouth is None
    assert all(v.side is None for v in result.preset.vectors)


def test_cli_fit_opens_the_mouth_and_takes_the_example_as_its_source(tmp_path, capsys, hopper):
    """``elasticgl fit`` on an opened pair: the preset file has a ``[mouth]`` table whose
    source is the example photo (relative to the preset), and sides on its vectors."""
    example = tmp_path / "example.json"
    save_landmarks(example, _opening(hopper))
    neutral = tmp_path / "neutral.json"
    save_landmarks(neutral, hopper)
    out = tmp_path / "presets" / "opened.toml"
    out.parent.mkdir()
    argv = ["fit", HOPPER, HOPPER, "--landmarks-neutral", neutral]
    argv += ["--landmarks-expressive", example, "--landmarks-only", "--force", "-o", out]
    status = cli.main([str(a) for a in argv])
    _out, err = capsys.readouterr()
    assert status == 0, err
    assert "opens the mouth" in err
    preset = load_preset(out)
    assert preset.mouth is not None and preset.mouth.jaw > 0.05
    assert preset.mouth.source is not None
    assert (out.parent / preset.mouth.source).resolve() == HOPPER.resolve()
    assert {v.side for v in preset.vectors} & {"upper", "lower"}

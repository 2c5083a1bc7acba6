"""Tests for elasticgl.face.fit_pose: the fit removes a turned head before fitting.

Synthetic pairs built here: a known expression (landmark-anchored vectors on the mouth and
brows) plus a known rigid head motion (a 3-D turn of the neutral face lifted with the
module's generic depth, or an in-plane similarity). The fit must give back the expression
without the turn: its targets, its vectors (none on the still jaw line or nose) and the
field they place on the neutral face.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from elasticgl.core.reference import displacement
from elasticgl.face.fit import fit
from elasticgl.face.fit_pose import STABLE, RigidPose, estimate_head_pose, lift_neutral, rotation
from elasticgl.face.frame import Similarity, interocular_distance
from elasticgl.face.landmark_schema import GROUPS
from elasticgl.face.landmarks import sample_landmarks
from elasticgl.face.presets import Anchor, Preset, PresetVector

RIGID = {*GROUPS["jaw"], *GROUPS["nose"]}


@pytest.fixture(scope="module")
def hopper() -> np.ndarray:
    return sample_landmarks("hopper")


def _smile(points: np.ndarray) -> np.ndarray:
    """A smile of mirrored vectors on the mouth corners, the upper lip and the brows (moving
    no stable landmark by more than 0.2% IOD): the landmarks it gives the face."""
    vectors = (
        PresetVector(anchor=Anchor.of(48), sigma=0.18, d0=0.08, angle=150.0, mirror=True),
        PresetVector(anchor=Anchor.of(51), sigma=0.12, d0=0.04, angle=90.0),
        PresetVector(anchor=Anchor.of(19), sigma=0.12, d0=0.04, angle=90.0, mirror=True),
    )
    placed = Preset("smile", "test", vectors).place(points, use_detail=False, pose=False)
    moved = points + displacement(points, placed.controls)
    iod = interocular_distance(points)
    assert np.hypot(*(moved - points)[list(STABLE)].T).max() < 0.002 * iod
    return moved


def _turned(points: np.ndarray, depth: np.ndarray, motion: RigidPose) -> np.ndarray:
    """``points`` (68, 2) at ``depth`` (68,) moved by the rigid ``motion``."""
    return motion.project(np.column_stack([points, depth]))


def _turn(yaw: float, pitch: float, roll: float, scale: float, shift) -> RigidPose:
    rot = rotation(np.radians([0.0, yaw, 0.0]))
    rot = rotation(np.radians([pitch, 0.0, 0.0])) @ rot
    rot = rotation(np.radians([0.0, 0.0, roll])) @ rot
    return RigidPose(scale, rot, np.asarray(shift, dtype=np.float64))


def test_a_known_head_turn_is_removed_and_the_expression_comes_back(hopper):
    """A 20-degree turn (and a tilt, a roll, a zoom, a shift) on top of a smile.

    The neutral face is lifted with the generic depth, the smile moves its landmarks in the
    image plane, the head turns: the pose removes the turn within 0.2% IOD (the data are
    exact, so this is the solver's precision); the fit then matches the smile within 0.5%
    IOD and puts no vector on the jaw line or the nose. A similarity alone leaves the turn
    in the targets (more than 4% IOD on the jaw line) and the fit spends vectors there.
    """
    iod = interocular_distance(hopper)
    smile = _smile(hopper)
    depth, _face = lift_neutral(hopper)
    motion = _turn(20.0, 6.0, 4.0, 0.9, (25.0, -12.0))
    expressive = _turned(smile, depth, motion)

    pose = estimate_head_pose(hopper, expressive)
    yaw, pitch, roll = pose.angles()
    assert abs(abs(yaw) - 20.0) < 0.5 and abs(abs(pitch) - 6.0) < 0.5
    assert abs(abs(roll) - 4.0) < 0.5
    back = pose.landmarks_to_neutral(expressive)
    assert np.hypot(*(back - smile).T).max() < 0.002 * iod

    result = fit(hopper, expressive)
    assert result.head is not None and result.head.pose is not None
    assert np.hypot(*(result.target - smile).T).max() < 0.002 * iod
    assert result.rms_after_pct < 0.5 < result.rms_before_pct
    error = np.hypot(*(result.fitted - smile).T)
    assert np.sqrt(np.mean(error**2)) < 0.005 * iod
    anchors = {v.anchor.indices[0] for v in result.preset.vectors}
    assert not anchors & RIGID, anchors
    groups = result.group_residuals()
    assert set(groups) == set(GROUPS) and max(groups.values()) < 0.01
    assert "rigid turn" in next(s for s in result.summary() if s.startswith("head motion"))

    similar = fit(hopper, expressive, pose=False)
    jaw = list(GROUPS["jaw"])
    assert np.hypot(*(similar.target - smile)[jaw].T).max() > 0.04 * iod
    wrong = np.hypot(*(similar.fitted - smile).T)
    assert np.sqrt(np.mean(wrong**2)) > 4 * np.sqrt(np.mean(error**2))


def test_a_generic_depth_that_is_off_leaves_a_small_reported_residual(hopper):
    """The person's depth is not the model's: 15% deeper, plus 0.02 IOD of random error
    per landmark, under an 18-degree turn.

    The targets stay within 2% IOD RMS of the smile (a similarity alone leaves over 15%),
    the fitted landmarks on the jaw line and nose stay within 5% IOD of the smile's (the
    similarity's fit misses them by over 15%: the twist it would carry to other faces),
    and what is left is reported per group instead of fitted.
    """
    iod = interocular_distance(hopper)
    smile = _smile(hopper)
    depth, _face = lift_neutral(hopper)
    rng = np.random.default_rng(3)
    person = 1.15 * depth + rng.normal(0.0, 0.02 * iod, depth.shape)
    expressive = _turned(smile, person, _turn(-18.0, 3.0, -2.0, 1.05, (-8.0, 5.0)))
    rigid = sorted(RIGID)

    def rms(v: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.sum(v * v, axis=1)))) / iod

    result = fit(hopper, expressive)
    similar = fit(hopper, expressive, pose=False)
    assert rms(result.target - smile) < 0.02 < 0.15 < rms(similar.target - smile)
    moved = np.hypot(*(result.fitted - smile)[rigid].T).max() / iod
    twisted = np.hypot(*(similar.fitted - smile)[rigid].T).max() / iod
    assert moved < 0.05 < 0.15 < twisted, (moved, twisted)  # 3.3% and 23.9% here
    groups = result.group_residuals()
    assert 0.002 < groups["jaw"] < 0.02
    assert "left unexplained" in " ".join(result.summary())


def test_an_in_plane_head_motion_is_removed_exactly(hopper):
    """A similarity (roll, zoom, shift) is a rigid pose with no turn: removed exactly."""
    smile = _smile(hopper)
    sim = Similarity(1.07, math.radians(-5.0), (14.0, -6.0))
    pose = estimate_head_pose(hopper, sim.apply(smile))
    yaw, pitch, roll = pose.angles()
    assert abs(yaw) < 0.05 and abs(pitch) < 0.05 and roll == pytest.approx(5.0, abs=0.05)
    assert pose.scale == pytest.approx(1 / 1.07, rel=1e-4)
    back = pose.landmarks_to_neutral(sim.apply(smile))
    # exact up to the Gauss-Newton solve (numerical derivatives): 0.02 px, 0.025% IOD
    np.testing.assert_allclose(back, smile, atol=0.02)


def test_depth_interpolates_the_landmarks_and_the_identity_aligns_nothing(hopper):
    """The depth field is the landmarks' own at the landmarks (within the kernel's blur) and
    a photo aligned by a pose of no motion is the photo (bilinear at pixel centres)."""
    from elasticgl.io.images import read_image
    from elasticgl.resources import data_dir

    pose = estimate_head_pose(hopper, hopper)
    assert pose.angles() == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
    depth = pose.depth_at(hopper)
    assert np.corrcoef(depth, pose.depth)[0, 1] > 0.9
    photo = read_image(data_dir() / "hopper.jpg")
    aligned = pose.align_image(photo, photo.shape[:2])
    assert aligned.shape == (*photo.shape[:2], 3)
    assert np.abs(aligned.astype(int) - photo[..., :3].astype(int)).max() <= 1

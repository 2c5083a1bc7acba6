"""The fit's head pose: a rigid 3-D turn between the two photos, from stable landmarks.

A similarity (:mod:`elasticgl.face.head_motion`) cannot explain a head that turns (yaw,
pitch) between the photos: the nose moves against the cheeks and the far side of the face
foreshortens, and a fit that keeps that in its targets reads it as expression (wide jaw,
ear and nose vectors). This module removes it first, with a weak-perspective camera and a
generic face depth:

1. **Depth.** :data:`MODEL_DEPTH` gives each of the 68 landmarks of the canonical face a
   depth (IOD, toward the camera; :func:`model_depth` states the head model). The neutral
   face's own pose against that model (a rigid rotation, a scale and a shift fitted to
   its :data:`STABLE` landmarks) gives each neutral landmark its depth in the neutral
   camera's frame; the neutral's 2-D points are its own, only the depth is the model's.
2. **Relative pose.** The rigid motion ``e = s P R X + t`` (``P`` drops the depth) that
   maps the lifted neutral landmarks ``X = (x, y, z)`` onto the expressive ones is fitted
   by Gauss-Newton over the :data:`STABLE` landmarks (eye corners, nose root, the face
   outline's upper points), started from the robust similarity and reweighted with
   Tukey's biweight (:data:`TUKEY_C`), so a stable landmark the expression moved anyway
   takes no part.
3. **Removal.** An expressive point ``e`` whose neutral depth is ``z`` maps back to
   ``A^-1 (e - b z - t)`` with ``A = s R[:2, :2]`` and ``b = s R[:2, 2]``; a landmark uses
   its own depth, any other point the depth interpolated from the landmarks'
   (:meth:`HeadPose.depth_at`). An in-plane head motion (roll, zoom, shift) is removed
   exactly; a turn is removed as far as the generic depth matches the person's.

NumPy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from elasticgl.face.frame import CANONICAL_SHAPE, Similarity, interocular_distance
from elasticgl.face.landmark_schema import N_LANDMARKS

#: The landmarks the pose is fitted to: the face outline's upper points (0-2, 14-16), the
#: nose root (27, 28) and the eye corners (36, 39, 42, 45); an expression moves them least.
STABLE: tuple[int, ...] = (0, 1, 2, 14, 15, 16, 27, 28, 36, 39, 42, 45)
#: Tukey's biweight constant, in units of the residual scale.
TUKEY_C = 4.685
#: The residual scale is at least this (IOD): detectors are not more precise.
MIN_SCALE_IOD = 0.01
#: Depth interpolation between the landmarks: a Gaussian kernel this wide (IOD).
DEPTH_KERNEL_IOD = 0.3
#: Gauss-Newton steps per fit and Tukey rounds.
STEPS = 30
ROUNDS = 8


def model_depth() -> np.ndarray:
    """The generic face depth of the 68 canonical landmarks, IOD, positive toward the camera.

    A head model, not a measurement: a horizontal ellipse ``z = 1.9 (sqrt(1 - (x/1.15)^2)
    - 1)`` through the canonical face (0 on the midline; the outline's upper points at the
    ears about 1.2 IOD behind it, the outer eye corners 0.3 behind the inner ones), plus the
    nose (0.15 at its root to 0.5 at its tip, 0.15-0.3 at the nostrils), the lips (0.05 at
    the corners to 0.2 in the middle), the chin (0.1) and the brow ridge (0.05).
    """
    x, y = CANONICAL_SHAPE[:, 0], CANONICAL_SHAPE[:, 1]
    ratio = np.minimum(np.abs(x) / 1.15, 0.99)
    z = 1.9 * (np.sqrt(1.0 - ratio**2) - 1.0)
    nose = {27: 0.15, 28: 0.25, 29: 0.35, 30: 0.5, 31: 0.15, 32: 0.25, 33: 0.3, 34: 0.25, 35: 0.15}
    for i, dz in nose.items():
        z[i] += dz
    for i in range(48, 68):
        z[i] += 0.05 + 0.15 * max(0.0, 1.0 - (x[i] / 0.46) ** 2)
    for i in range(6, 11):
        z[i] += 0.1 * max(0.0, 1.0 - (x[i] / 0.51) ** 2)
    z[17:27] += 0.05
    del y
    return z


#: :func:`model_depth`, computed once.
MODEL_DEPTH: np.ndarray = model_depth()


def rotation(v: np.ndarray) -> np.ndarray:
    """The rotation matrix (3, 3) of the rotation vector ``v`` (axis times angle, radians)."""
    v = np.asarray(v, dtype=np.float64)
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.eye(3)
    k = v / angle
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * cross + (1.0 - math.cos(angle)) * cross @ cross


@dataclass(frozen=True)
class RigidPose:
    """A weak-perspective camera: 3-D points ``X`` (N, 3) project to ``s R X [:2] + t``."""

    s: float
    rot: np.ndarray  # (3, 3)
    t: np.ndarray  # (2,)

    def project(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) the projection of ``points`` (N, 3)."""
        out: np.ndarray = self.s * np.asarray(points) @ self.rot[:2].T + self.t
        return out

    def depth(self, points: np.ndarray) -> np.ndarray:
        """(N,) the depth of ``points`` (N, 3) in this camera's frame, same units as ``s X``."""
        out: np.ndarray = self.s * np.asarray(points) @ self.rot[2]
        return out

    def angles(self) -> tuple[float, float, float]:
        """(yaw, pitch, roll) in degrees: about the vertical axis, the horizontal one and
        the view direction (image coordinates, y down)."""
        r = self.rot
        yaw = math.degrees(math.atan2(r[0, 2], r[2, 2]))
        pitch = math.degrees(math.atan2(-r[1, 2], math.hypot(r[0, 2], r[2, 2])))
        roll = math.degrees(math.atan2(r[1, 0], r[0, 0]))
        return yaw, pitch, roll


def _from_similarity(sim: Similarity) -> RigidPose:
    c, d = math.cos(sim.angle), math.sin(sim.angle)
    rot = np.array([[c, -d, 0.0], [d, c, 0.0], [0.0, 0.0, 1.0]])
    return RigidPose(sim.s, rot, np.array(sim.t, dtype=np.float64))


def _residual(params: np.ndarray, base: RigidPose, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    pose = _compose(params, base)
    out: np.ndarray = (pose.project(xs) - ys).reshape(-1)
    return out


def _compose(params: np.ndarray, base: RigidPose) -> RigidPose:
    """``base`` changed by ``params = (rotation vector (3), log scale, shift (2))``."""
    return RigidPose(
        base.s * math.exp(params[3]), rotation(params[:3]) @ base.rot, base.t + params[4:6]
    )


def fit_rigid(
    points3d: np.ndarray,
    points2d: np.ndarray,
    weights: np.ndarray,
    start: RigidPose,
    *,
    steps: int = STEPS,
) -> RigidPose:
    """Weighted least squares ``points2d ~ s R points3d [:2] + t`` by Gauss-Newton.

    ``points3d`` (N, 3) and ``points2d`` (N, 2) in the same units, ``weights`` (N,) >= 0.
    The Jacobian is taken by central differences (six parameters, a dozen points).
    """
    root = np.repeat(np.sqrt(np.asarray(weights, dtype=np.float64)), 2)
    pose = start
    scale = max(float(np.ptp(points2d)), 1.0)
    eps = np.array([1e-6, 1e-6, 1e-6, 1e-6, 1e-6 * scale, 1e-6 * scale])
    for _ in range(steps):
        zero = np.zeros(6)
        r0 = _residual(zero, pose, points3d, points2d) * root
        jac = np.empty((len(r0), 6))
        for k in range(6):
            step = np.zeros(6)
            step[k] = eps[k]
            jac[:, k] = (
                (
                    _residual(step, pose, points3d, points2d)
                    - _residual(-step, pose, points3d, points2d)
                )
                * root
                / (2.0 * eps[k])
            )
        delta = np.linalg.lstsq(jac, -r0, rcond=None)[0]
        pose = _compose(delta, pose)
        if float(np.max(np.abs(delta[:4]))) < 1e-10:
            break
    return pose


def _robust(
    points3d: np.ndarray,
    points2d: np.ndarray,
    prior: np.ndarray,
    start: RigidPose,
    floor: float,
    start_weights: np.ndarray | None = None,
) -> tuple[RigidPose, np.ndarray, float]:
    """:func:`fit_rigid` reweighted by Tukey's biweight; the pose, the weights, the scale.

    The first fit uses ``prior * start_weights`` (the robust similarity's, when it keeps at
    least four of the prior's points); each round then re-estimates the residual scale
    from the median over the prior's points (at least ``floor``), so that fewer than half
    of them moved by the expression take no part.
    """
    weights = prior.copy()
    if start_weights is not None and np.count_nonzero(prior * start_weights) >= 4:
        weights = prior * start_weights
    pose = start
    used = prior > 0
    sigma = floor
    for _ in range(ROUNDS):
        pose = fit_rigid(points3d, points2d, weights, pose)
        r = np.hypot(*(pose.project(points3d) - points2d).T)
        sigma = max(float(np.median(r[used])) / math.sqrt(2.0 * math.log(2.0)), floor)
        cut = TUKEY_C * sigma
        new = prior * np.where(r < cut, (1.0 - (r / cut) ** 2) ** 2, 0.0)
        if np.count_nonzero(new) < 4:
            break
        done = float(np.max(np.abs(new - weights))) < 1e-6
        weights = new
        if done:
            break
    return pose, weights, sigma


@dataclass(frozen=True)
class HeadPose:
    """The rigid head motion from the neutral photo to the expressive one (module docstring).

    Attributes
    ----------
    neutral : (68, 2) the neutral landmarks, pixels
    depth : (68,) their depth in the neutral camera's frame, neutral pixels
    motion : the relative pose: the lifted neutral landmarks ``(x, y, depth)`` onto the
        expressive photo's pixels
    face : the neutral face's own pose against :data:`MODEL_DEPTH`
    weights : (68,) the final Tukey weights (0 outside :data:`STABLE`)
    iod : the neutral face's IOD, pixels
    """

    neutral: np.ndarray
    depth: np.ndarray
    motion: RigidPose
    face: RigidPose
    weights: np.ndarray
    iod: float

    def depth_at(self, points: np.ndarray) -> np.ndarray:
        """(N,) the neutral depth at neutral-photo ``points`` (N, 2), interpolated from the
        landmarks' with a Gaussian kernel :data:`DEPTH_KERNEL_IOD` wide (far from the face,
        the nearest landmarks' depth)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        d2 = np.sum((p[:, None, :] - self.neutral[None, :, :]) ** 2, axis=-1)
        d2 -= d2.min(axis=1, keepdims=True)
        with np.errstate(under="ignore"):
            w = np.exp(-d2 / (2.0 * (DEPTH_KERNEL_IOD * self.iod) ** 2))
        out: np.ndarray = (w @ self.depth) / w.sum(axis=1)
        return out

    def forward(self, points: np.ndarray, depth: np.ndarray | None = None) -> np.ndarray:
        """Where the head motion takes neutral-photo ``points`` (N, 2) in the expressive
        photo (their depth given, or :meth:`depth_at`)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        z = self.depth_at(p) if depth is None else np.asarray(depth, dtype=np.float64)
        return self.motion.project(np.column_stack([p, z]))

    def to_neutral(self, points: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Expressive-photo ``points`` (N, 2) with the head motion removed, given the depth
        (N,) of the neutral points they correspond to: ``A^-1 (e - b z - t)``."""
        m = self.motion
        a = m.s * m.rot[:2, :2]
        b = m.s * m.rot[:2, 2]
        e = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        rhs = e - m.t - np.multiply.outer(np.asarray(depth, dtype=np.float64), b)
        out: np.ndarray = np.linalg.solve(a, rhs.T).T
        return out

    def landmarks_to_neutral(self, expressive: np.ndarray) -> np.ndarray:
        """The 68 expressive landmarks with the head motion removed (each its own depth)."""
        return self.to_neutral(expressive, self.depth)

    def angles(self) -> tuple[float, float, float]:
        """(yaw, pitch, roll) of the head motion removed (expressive onto neutral), degrees
        (:meth:`RigidPose.angles` of the inverse rotation)."""
        return RigidPose(1.0, self.motion.rot.T, np.zeros(2)).angles()

    @property
    def out_of_plane(self) -> float:
        """How far the head turned out of the image plane, degrees (0 for roll alone): the
        angle between the view axis before and after."""
        return math.degrees(math.acos(min(1.0, max(-1.0, float(self.motion.rot[2, 2])))))

    @property
    def scale(self) -> float:
        """The zoom removed (expressive onto neutral; 1: none)."""
        return 1.0 / self.motion.s

    def describe(self) -> str:
        """One line: ``rigid turn: yaw 10.2, pitch 13.7, roll 2.1 deg, scale 1.180 (...)``."""
        yaw, pitch, roll = self.angles()
        used = int(np.count_nonzero(self.weights > 0.5))
        return (
            f"rigid turn: yaw {yaw:.1f}, pitch {pitch:.1f}, roll {roll:.1f} deg, scale "
            f"{self.scale:.3f} (generic depth; {used} of {len(STABLE)} stable landmarks "
            "weighted over 0.5)"
        )

    def align_image(self, image: np.ndarray, shape: tuple[int, int], step: int = 8) -> np.ndarray:
        """``image`` (the expressive photo) resampled onto the neutral photo's pixel grid
        ``shape = (H, W)`` with the head motion removed: output pixel ``y`` shows the
        expressive photo at :meth:`forward` ``(y)`` (bilinear; the map is computed every
        ``step`` pixels and interpolated). uint8 (H, W, 3)."""
        h, w = shape
        gy = np.arange(0, h + step, step, dtype=np.float64)
        gx = np.arange(0, w + step, step, dtype=np.float64)
        grid = np.stack(np.meshgrid(gx + 0.5, gy + 0.5), axis=-1).reshape(-1, 2)
        where = self.forward(grid).reshape(len(gy), len(gx), 2)
        ys = (np.arange(h) + 0.0) / step
        xs = (np.arange(w) + 0.0) / step
        coarse = _bilinear(where, xs[None, :].repeat(h, 0), ys[:, None].repeat(w, 1))
        return _sample(image[..., :3], coarse[..., 0] - 0.5, coarse[..., 1] - 0.5)


def _bilinear(field: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``field`` (h, w, C) at fractional indices ``x`` (columns), ``y`` (rows), clamped."""
    h, w = field.shape[:2]
    x = np.clip(x, 0.0, w - 1.0)
    y = np.clip(y, 0.0, h - 1.0)
    x0 = np.minimum(np.floor(x).astype(int), w - 2) if w > 1 else np.zeros_like(x, int)
    y0 = np.minimum(np.floor(y).astype(int), h - 2) if h > 1 else np.zeros_like(y, int)
    fx = (x - x0)[..., None]
    fy = (y - y0)[..., None]
    x1 = np.minimum(x0 + 1, w - 1)
    y1 = np.minimum(y0 + 1, h - 1)
    top = field[y0, x0] * (1 - fx) + field[y0, x1] * fx
    bottom = field[y1, x0] * (1 - fx) + field[y1, x1] * fx
    out: np.ndarray = top * (1 - fy) + bottom * fy
    return out


def _sample(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """uint8 ``image`` sampled bilinearly at pixel indices ``(x, y)`` (edge clamped)."""
    out = _bilinear(image.astype(np.float64), x, y)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def lift_neutral(
    neutral: np.ndarray, *, weights: np.ndarray | None = None
) -> tuple[np.ndarray, RigidPose]:
    """The neutral landmarks' depth (68,) in their camera's frame (pixels) and the face's
    pose against :data:`MODEL_DEPTH`, fitted to the :data:`STABLE` landmarks."""
    from elasticgl.face.frame import canonical_to_image

    n = np.asarray(neutral, dtype=np.float64)
    model = np.column_stack([CANONICAL_SHAPE, MODEL_DEPTH])
    prior = np.zeros(N_LANDMARKS)
    prior[list(STABLE)] = 1.0
    if weights is not None:
        prior = prior * weights
    start = _from_similarity(canonical_to_image(n))
    face = fit_rigid(model, n, prior, start)
    return face.depth(model), face


def estimate_head_pose(
    neutral: np.ndarray,
    expressive: np.ndarray,
    start: Similarity | None = None,
    start_weights: np.ndarray | None = None,
) -> HeadPose:
    """The rigid head motion from the neutral landmarks (68, 2) to the expressive ones.

    ``start`` is the robust similarity from the expressive landmarks onto the neutral ones
    and ``start_weights`` (68,) its landmark weights
    (:func:`elasticgl.face.head_motion.estimate_head_motion`), the fit's starting point;
    default: a similarity fitted to the stable landmarks, all of them weighted.
    """
    from elasticgl.face.frame import fit_similarity

    n = np.asarray(neutral, dtype=np.float64)
    e = np.asarray(expressive, dtype=np.float64)
    iod = interocular_distance(n)
    depth, face = lift_neutral(n)
    lifted = np.column_stack([n, depth])
    prior = np.zeros(N_LANDMARKS)
    prior[list(STABLE)] = 1.0
    if start is None:
        start = fit_similarity(e, n, weights=prior)
    pose, weights, _sigma = _robust(
        lifted, e, prior, _from_similarity(start.inverse()), MIN_SCALE_IOD * iod, start_weights
    )
    return HeadPose(n, depth, pose, face, weights, iod)

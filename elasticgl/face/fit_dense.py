"""The fit: landmarks (and, for the dense fit, optical-flow samples) to control vectors.

`fit` runs the method of `elasticgl.face.fit` (head motion, canonical frame, the solver of
`elasticgl.face.fit_solver`, the preset) and returns a `FitResult`; `fit_photos` adds the
dense fit's flow samples from two photos (OpenCV) and its head-motion correction.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from elasticgl.core.controls import ControlVector
from elasticgl.errors import UserError
from elasticgl.face.fit_solver import (
    AUTO_NOTE_PCT,
    CV_TOLERANCE,
    GRID_MARGIN,
    GRID_SPACING,
    LAMBDA_GRID,
    LANDMARK_WEIGHT,
    MAX_AUTO_VECTORS,
    MAX_CORRECTION,
    MAX_VECTORS,
    RESIDUAL_FLOOR,
    REACH,
    SIDE_NAMES,
    SIGMA_SET,
    _Atoms,
    _GROUP_OF,
    _Sites,
    _cv_curves,
    _gram,
    _search,
)
from elasticgl.face.fit_folds import _make_fold_free
from elasticgl.face.frame import CANONICAL_SHAPE, Similarity, canonical_to_image
from elasticgl.face.frame import interocular_distance as _iod
from elasticgl.face.fit_mouth import FitMouth, opens
from elasticgl.face.fit_pose import HeadPose, estimate_head_pose
from elasticgl.face.fit_symmetry import Symmetry, check_mode, decide
from elasticgl.face.head_motion import HeadMotion, estimate_head_motion, identity_motion
from elasticgl.face.landmark_schema import GROUPS, MIRROR_INDEX, N_LANDMARKS
from elasticgl.face.measures import Pose, estimate_pose
from elasticgl.face.mouth_spec import PresetMouth
from elasticgl.face.presets import Anchor, Preset, PresetVector

if TYPE_CHECKING:
    from elasticgl.face.flow import FaceFlow, FlowSamples
    from elasticgl.face.placement import PlacedExpression

#: The landmarks that carry no vector unless they move relative to the head: the face
#: outline (jaw, ears) and the nose.
RIGID_LANDMARKS: tuple[int, ...] = (*GROUPS["jaw"], *GROUPS["nose"])
#: ... they move when their motion (head motion and jaw drop removed) is over this (IOD:
#: a detector's precision) ...
MOVING_IOD = 0.01
#: ... and over this many times the RMS the head pose leaves on its stable landmarks.
MOVING_FACTOR = 3.0
#: The rigid head pose replaces the similarity from this turn out of the image plane on
#: (degrees, :attr:`~elasticgl.face.fit_pose.HeadPose.out_of_plane`).
POSE_MIN_DEGREES = 5.0


# --------------------------------------------------------------------------- result


@dataclass(frozen=True)
class FitResult:
    """What :func:`fit` found.

    Attributes
    ----------
    preset : the fitted :class:`~elasticgl.face.presets.Preset` (canonical frame, IOD units)
    controls : the preset placed on the neutral face (pixels), what the report renders
    neutral : (68, 2) neutral landmarks, pixels
    target : (68, 2) expressive landmarks mapped onto the neutral face by ``head_motion``
    fitted : (68, 2) where the fitted warp takes the neutral landmarks, ``y + d(y)``
    head_motion : the similarity from the expressive landmarks onto the neutral ones
    iod_px : the neutral face's interocular distance in pixels (eye centres)
    lam : the ridge weight used
    sigmas : the sigma set searched (IOD)
    cv_rms : leave-landmarks-out RMS of the chosen setting, in IOD (NaN if not run)
    min_det : smallest Jacobian determinant of the fitted warp on the check grid
    notes : one-line remarks: what the fold check changed, an empty automatic fit
    seconds : the time :func:`fit` took
    head : the robust head-motion estimate (its weights; ``aligned`` for ``--aligned``)
    samples : the optical-flow samples of a dense fit (None: landmarks only)
    sample_fit : (N, 2) the fitted warp's displacement at the samples, pixels (or None)
    flow : the flow the samples came from (:func:`fit_photos`; None otherwise)
    symmetry : the mirrored-pair choice (:mod:`elasticgl.face.fit_symmetry`)
    """

    preset: Preset
    controls: tuple[ControlVector, ...]
    neutral: np.ndarray
    target: np.ndarray
    fitted: np.ndarray
    head_motion: Similarity
    iod_px: float
    lam: float
    sigmas: tuple[float, ...]
    cv_rms: float
    min_det: float
    notes: tuple[str, ...]
    seconds: float
    head: HeadMotion | None = None
    samples: FlowSamples | None = None
    sample_fit: np.ndarray | None = None
    flow: FaceFlow | None = None
    symmetry: Symmetry | None = None

    @property
    def residuals(self) -> np.ndarray:
        """(68, 2) target minus fitted landmark positions, pixels."""
        return self.target - self.fitted

    @property
    def rms_before_px(self) -> float:
        """RMS landmark distance with no warp (target vs neutral), pixels."""
        return _rms(self.target - self.neutral)

    @property
    def rms_after_px(self) -> float:
        """RMS landmark distance after the fitted warp (target vs fitted), pixels."""
        return _rms(self.residuals)

    @property
    def rms_before_pct(self) -> float:
        """:attr:`rms_before_px` in percent of the IOD."""
        return 100.0 * self.rms_before_px / self.iod_px

    @property
    def rms_after_pct(self) -> float:
        """:attr:`rms_after_px` in percent of the IOD."""
        return 100.0 * self.rms_after_px / self.iod_px

    @property
    def dense(self) -> bool:
        """True for a dense fit (optical-flow samples and landmarks)."""
        return self.samples is not None

    @property
    def dense_before_pct(self) -> float:
        """Mean end-point error of no warp against the flow (used samples), % IOD; NaN: none."""
        if self.samples is None:
            return float("nan")
        return 100.0 * self.samples.mean_error() / self.iod_px

    @property
    def dense_after_pct(self) -> float:
        """Mean end-point error of the fitted warp against the flow, % IOD; NaN: none."""
        if self.samples is None:
            return float("nan")
        return 100.0 * self.samples.mean_error(self.sample_fit) / self.iod_px

    def group_residuals(self) -> dict[str, float]:
        """RMS of what the fit leaves unexplained (target minus fitted) per landmark group
        (``GROUPS``: jaw, brows, nose, eyes, mouth), in IOD: a head turn the pose did not
        remove, or motion the vectors were kept from fitting (a still jaw line), shows here."""
        res = self.residuals / self.iod_px
        return {
            name: float(np.sqrt(np.mean(np.sum(res[list(idx)] ** 2, axis=1))))
            for name, idx in GROUPS.items()
        }

    def unexplained_line(self) -> str:
        """One line: the :meth:`group_residuals`."""
        parts = "; ".join(f"{name} {value:.3f}" for name, value in self.group_residuals().items())
        return f"left unexplained, landmark RMS per group in IOD: {parts}"

    def mouth_line(self) -> str:
        """One line on the opening of a two-sided fit: the inner lips' gap of the neutral,
        the example (head motion removed) and the fit, and the jaw drop (IOD)."""
        from elasticgl.face.fit_mouth import inner_gap

        jaw = 0.0 if self.preset.mouth is None else self.preset.mouth.jaw
        return (
            f"mouth: inner lips {inner_gap(self.neutral):.3f} IOD apart (neutral), "
            f"{inner_gap(self.target):.3f} (example), {inner_gap(self.fitted):.3f} (fit); "
            f"jaw drop {jaw:.3f} IOD"
        )

    @property
    def vector_count(self) -> int:
        """Placed control vectors (mirrored twins counted)."""
        return len(self.controls)

    def summary(self) -> list[str]:
        """A few human-readable lines: residuals, vectors, choices."""
        mirrored = sum(1 for v in self.preset.vectors if v.mirror)
        lines = [
            f"residual RMS before (no warp): {self.rms_before_px:.2f} px "
            f"({self.rms_before_pct:.2f}% IOD)",
            f"residual RMS after the fit:    {self.rms_after_px:.2f} px "
            f"({self.rms_after_pct:.2f}% IOD)",
            f"{self.vector_count} vectors ({len(self.preset.vectors)} in the preset, "
            f"{mirrored} mirrored); lambda {self.lam:g}; held-out RMS {_pct(self.cv_rms)}; "
            f"min det {self.min_det:.2f}",
        ]
        if self.samples is not None:
            lines.insert(
                2,
                f"dense residual (mean flow EPE over the face, {int(self.samples.used.sum())} "
                f"samples): before {self.dense_before_pct:.2f}% IOD, after "
                f"{self.dense_after_pct:.2f}% IOD",
            )
        head = self.head.describe() if self.head is not None else _describe(self.head_motion)
        lines.append(f"head motion removed: {head}")
        lines.append(self.unexplained_line())
        if self.symmetry is not None:
            lines.append(self.symmetry.line())
        if self.preset.mouth is not None:
            lines.append(self.mouth_line())
        lines += [f"note: {note}" for note in self.notes]
        return lines


def _describe(sim: Similarity) -> str:
    return (
        f"scale {sim.s:.3f}, rotation {math.degrees(sim.angle):.2f} deg, "
        f"shift ({sim.t[0]:.1f}, {sim.t[1]:.1f}) px"
    )


def _pct(fraction: float) -> str:
    return "n/a" if math.isnan(fraction) else f"{100 * fraction:.2f}% IOD"


def _rms(vectors: np.ndarray) -> float:
    v = np.asarray(vectors, dtype=np.float64).reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum(v * v, axis=1)))) if len(v) else 0.0


# --------------------------------------------------------------------------- inputs


def _check_points(value: Any, what: str) -> np.ndarray:
    try:
        pts = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise UserError(f"{what}: must be {N_LANDMARKS} (x, y) points, not {value!r:.60}") from None
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) != N_LANDMARKS:
        raise UserError(
            f"{what}: {N_LANDMARKS} (x, y) points are needed (the iBUG 68-point layout), "
            f"got an array of shape {pts.shape}"
        )
    bad = np.nonzero(~np.all(np.isfinite(pts), axis=1))[0]
    if bad.size:
        i = int(bad[0])
        raise UserError(f"{what}: landmark {i} has a non-finite value {tuple(pts[i])!r}")
    return pts


def _check_sigma(sigma: Any) -> tuple[float, ...]:
    if sigma is None or (isinstance(sigma, str) and sigma == "auto"):
        return SIGMA_SET
    values = [sigma] if isinstance(sigma, (int, float, str)) else list(sigma)
    out = []
    for value in values:
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise UserError(f"sigma must be 'auto' or a number in IOD, got {value!r}") from None
        # below 0.03 IOD a vector is smaller than a landmark's spacing, and the fold-check
        # grid (spacing sigma / 2.5) grows as 1 / sigma^2
        if isinstance(value, bool) or not (math.isfinite(number) and 0.03 <= number <= 4):
            raise UserError(
                f"sigma must be 'auto' or a number in IOD in [0.03, 4] (0.1-0.3 is typical), "
                f"got {value!r}"
            )
        out.append(number)
    if not out:
        raise UserError("sigma must be 'auto', a number or a list of numbers (IOD)")
    return tuple(sorted(set(out)))


def _check_vectors(vectors: Any) -> int | None:
    if vectors is None:
        return None
    if isinstance(vectors, bool) or not isinstance(vectors, (int, np.integer)):
        raise UserError(f"vectors must be a whole number 0-{MAX_VECTORS}, got {vectors!r}")
    if not 0 <= int(vectors) <= MAX_VECTORS:
        raise UserError(f"vectors must be between 0 and {MAX_VECTORS}, got {vectors}")
    return int(vectors)


# --------------------------------------------------------------------------- fit


def align_expressive(neutral: np.ndarray, expressive: np.ndarray) -> Similarity:
    """The head-motion similarity from ``expressive`` onto ``neutral`` (step 1).

    The robust estimate of :func:`elasticgl.face.head_motion.estimate_head_motion` over all
    68 landmarks; both are (68, 2) landmark arrays in pixels.
    """
    return estimate_head_motion(neutral, expressive).similarity


def _row_weights(samples: FlowSamples | None) -> np.ndarray:
    """Weights of the rows (68 landmarks, then the used flow samples), summing to 68."""
    if samples is None:
        return np.ones(N_LANDMARKS)
    conf = samples.confidence[samples.used]
    w = np.concatenate([np.full(N_LANDMARKS, LANDMARK_WEIGHT), conf])
    return w * (N_LANDMARKS / w.sum())


def fit(
    neutral_landmarks: np.ndarray,
    expressive_landmarks: np.ndarray,
    *,
    vectors: int | None = None,
    sigma: float | str | Sequence[float] | None = None,
    name: str = "fitted",
    description: str | None = None,
    aligned: bool = False,
    head_motion: HeadMotion | None = None,
    samples: FlowSamples | None = None,
    joint: bool = True,
    pose: bool = True,
    mouth: bool | None = None,
    symmetric: str = "auto",
) -> FitResult:
    """Fit control vectors that warp a neutral face's landmarks onto an expressive one's.

    Parameters
    ----------
    neutral_landmarks, expressive_landmarks
        (68, 2) landmarks of the same face, neutral and with the expression, in the pixels
        of their photos (the photos may differ in head pose, position and zoom).
    vectors
        How many control vectors to place at most (mirrored twins count as two); None
        (default) chooses the count by cross-validation, up to :data:`MAX_AUTO_VECTORS`.
    sigma
        None or ``"auto"``: each vector's sigma from :data:`SIGMA_SET`; a number: that
        sigma for every vector; a list: the set to choose from. In IOD units.
    name, description
        The preset's name and one-line description.
    aligned
        The photos are registered already (synthetic pairs, frames of a fixed camera): no
        head motion is removed.
    head_motion
        The head motion to remove, when the caller estimated it already (ignored with
        ``aligned``); default: :func:`~elasticgl.face.head_motion.estimate_head_motion`.
    samples
        Optical-flow samples of the aligned photos (:func:`elasticgl.face.flow.flow_samples`):
        the dense fit. Default None: the landmarks only.
    joint
        With ``samples`` (and not ``aligned``): fit the head motion left after the robust
        similarity, an affine field, jointly with the vectors (not penalised).
    pose
        Remove the head motion as a rigid 3-D turn (:mod:`elasticgl.face.fit_pose`, from the
        stable landmarks, started from the robust similarity); False: the similarity only.
    mouth
        None (default): open the mouth where the example's inner lips are apart
        (:mod:`elasticgl.face.fit_mouth`: the vectors get their ``side``, the preset a
        ``[mouth]`` table with the fitted jaw drop); True: always fit two-sided; False:
        one-sided, as for a closed mouth.
    symmetric
        ``"auto"`` (default): mirrored vector pairs where a landmark pair's pose-removed
        motion is near mirror-symmetric, single where one-sided (:mod:`.fit_symmetry`);
        ``"on"``: mirrored pairs everywhere off the midline; ``"off"``: single vectors only.

    Returns
    -------
    FitResult
        The preset, its placement on the neutral face and the residuals before and after.

    Raises
    ------
    UserError
        Landmarks that are not 68 finite points, a bad ``vectors`` or ``sigma``.
    """
    start = time.perf_counter()
    neutral = _check_points(neutral_landmarks, "neutral landmarks")
    expressive = _check_points(expressive_landmarks, "expressive landmarks")
    budget_given = _check_vectors(vectors)
    sigmas = _check_sigma(sigma)
    symmetric = check_mode(symmetric)
    iod_px = _iod(neutral)
    if not iod_px > 0:
        raise UserError("neutral landmarks: the two eyes coincide (interocular distance 0)")

    # Gaussians far from their centre underflow to 0, which is their exact value here.
    with np.errstate(under="ignore"):
        if aligned:
            head_motion = identity_motion()
        elif head_motion is None:
            head_motion = estimate_head_motion(neutral, expressive)
        if pose and not head_motion.aligned and head_motion.pose is None:
            head_motion = _with_pose(
                head_motion,
                pose=estimate_head_pose(
                    neutral, expressive, head_motion.similarity, head_motion.weights
                ),
            )
        head = head_motion.similarity
        target = remove_head_motion(head_motion, expressive)
        joint = joint and samples is not None and not head_motion.aligned
        frame = canonical_to_image(neutral)
        to_canonical = frame.inverse()
        q = to_canonical.apply(neutral)
        motion = to_canonical.apply_vectors(target - neutral)
        points = q
        if samples is not None:
            used = samples.used
            points = np.vstack([q, to_canonical.apply(samples.points[used])])
            motion = np.vstack([motion, to_canonical.apply_vectors(samples.motion[used])])
            sites = _Sites.with_grid(q, GRID_SPACING, GRID_MARGIN)
        else:
            sites = _Sites.landmarks()
        two_sided = opens(neutral, target) if mouth is None else bool(mouth)
        fit_mouth = FitMouth.make(q) if two_sided else None
        lower_m = jaw = None
        jaw_drop = 0.0
        if fit_mouth is not None:
            lower_m = fit_mouth.row_weight(points)
            jaw = fit_mouth.jaw_columns(points)
            jaw_drop = fit_mouth.estimate_jaw(points, motion)
            motion = motion - jaw_drop * jaw
        symmetry = decide(q, motion[:N_LANDMARKS], symmetric, turned=head_motion.pose is not None)
        motion = motion - symmetry.rigid(points)  # a shift and roll the pose left: not fitted
        still = _still_landmarks(motion[:N_LANDMARKS], head_motion)
        root = np.sqrt(_row_weights(samples))
        mx, my = motion[:, 0] * root, motion[:, 1] * root

        allowed = ~(still[sites.anchor] & (np.hypot(*sites.offset.T) < GRID_SPACING))
        site_side = None if fit_mouth is None else fit_mouth.site_sides(sites.position(q))
        reach = None
        if head_motion.pose is not None:  # a turned head: keep the vectors off the jaw line
            jaw_line = np.zeros(N_LANDMARKS, dtype=bool)
            jaw_line[list(GROUPS["jaw"])] = True
            reach = _reach(sites.position(q), q[still & jaw_line])
        kinds = {"allowed": allowed, "site_side": site_side, "reach": reach}
        kinds["mirrored"] = symmetry.kind[sites.anchor]
        atoms = _Atoms.make(sigmas, sites, q, **kinds)
        gx, gy = atoms.columns(points, lower_m)
        gx, gy = gx * root[:, None], gy * root[:, None]
        if joint:
            # the head motion left after the robust similarity, an affine field, is fitted
            # jointly with the vectors and not penalised: project it out (Frisch-Waugh)
            nuisance = np.column_stack([np.ones(len(points)), points]) * root[:, None]
            basis = np.linalg.qr(nuisance)[0]
            raw = (gx, gy, mx, my)
            gx, gy, mx, my = (a - basis @ (basis.T @ a) for a in raw)
        budget = MAX_AUTO_VECTORS if budget_given is None else budget_given
        moving = _rms(motion[:N_LANDMARKS]) > RESIDUAL_FLOOR and budget > 0
        lam, cv_rms = LAMBDA_GRID[len(LAMBDA_GRID) // 2], float("nan")
        if moving:
            curves = _cv_curves(gx, gy, mx, my, atoms, LAMBDA_GRID, budget)
            if budget_given is None:
                j = int(np.argmin(curves.min(axis=1)))
                best = float(curves[j].min())
                budget = int(np.nonzero(curves[j] <= (1.0 + CV_TOLERANCE) * best)[0][0])
            else:
                j = int(np.argmin(curves[:, budget]))
            lam, cv_rms = LAMBDA_GRID[j], float(curves[j, budget])

        chosen: list[int] = []
        if moving and budget > 0:
            tt = float(mx @ mx + my @ my)
            kx, ky = _gram(gx), _gram(gy)
            chosen = _search(kx, ky, gx.T @ mx, gy.T @ my, tt, atoms, lam, budget)
        layer = None if fit_mouth is None else fit_mouth.layer(jaw_drop)
        # a two-sided preset is kept fold-free on the canonical face too, whose mouth and
        # jaw stand for the faces it will be placed on
        others = []
        if fit_mouth is not None:
            mean = _Atoms.make(sigmas, sites, CANONICAL_SHAPE, **kinds)
            others.append((mean, CANONICAL_SHAPE, FitMouth.make(CANONICAL_SHAPE).layer(jaw_drop)))
        w, min_det, notes = _make_fold_free(atoms, chosen, gx, gy, mx, my, q, lam, layer, others)
        if joint:
            head_motion = _with_correction(head_motion, raw, nuisance, chosen, w, frame)
            target = remove_head_motion(head_motion, expressive)
            assert samples is not None  # a joint fit is a dense fit
            samples = _corrected(samples, head_motion)
        if moving and budget_given is None and budget == 0:
            notes.insert(
                0,
                "cross-validation found no vector count that predicts held-out landmarks "
                "better than no warp (the motion is not smooth); give --vectors N to fit anyway",
            )

        pvectors = []
        face_pose = estimate_pose(neutral)
        for c, (wx, wy) in zip(chosen, w, strict=True):
            d0 = math.hypot(wx, wy)
            if d0 <= 1e-12:
                continue
            s = int(atoms.site[c])
            i = int(sites.anchor[s])
            offset = (float(sites.offset[s, 0]), float(sites.offset[s, 1]))
            pair = atoms.twin[c] >= 0
            label = f"{_GROUP_OF[i]} {i}" + (f" + {MIRROR_INDEX[i]}" if pair else "")
            if s >= N_LANDMARKS:
                label = f"near {label}"
            vector = PresetVector(
                anchor=Anchor.of(i),
                sigma=float(atoms.sigma[c]),
                d0=float(d0),
                offset=offset,
                angle=float(math.degrees(math.atan2(-wy, wx))),
                mirror=bool(pair),
                label=label,
                side=None if fit_mouth is None else SIDE_NAMES[int(atoms.side[c])],
            )
            pvectors.append(frontalised(vector, face_pose))
        if description is None:
            description = f"fitted from an example pair by elasticgl fit ({len(pvectors)} vectors)"
        preset = Preset(
            name=name,
            description=description,
            vectors=tuple(pvectors),
            mouth=None if fit_mouth is None else PresetMouth(jaw=round(jaw_drop, 4)),
        )
        placed = preset.place(neutral, use_detail=False, mouth=True)
        fitted, sample_fit = _fitted(neutral, placed, samples)
        after = 100 * _rms(target - fitted) / iod_px
        if moving and budget_given is None and budget > 0 and after > AUTO_NOTE_PCT:
            notes.append(
                f"the landmark residual is {after:.2f}% IOD: more vectors did not predict "
                "held-out points better (a landmark moving without its neighbours looks like "
                "landmark noise); give --vectors N to fit more"
            )
        return FitResult(
            preset=preset,
            controls=tuple(placed.controls),
            neutral=neutral,
            target=target,
            fitted=fitted,
            head_motion=head,
            iod_px=iod_px,
            lam=lam,
            sigmas=sigmas,
            cv_rms=cv_rms,
            min_det=min_det,
            notes=tuple(notes),
            seconds=time.perf_counter() - start,
            head=head_motion,
            samples=samples,
            sample_fit=sample_fit,
            symmetry=symmetry,
        )


def _still_landmarks(motion: np.ndarray, head: HeadMotion) -> np.ndarray:
    """(68,) bool: after a turned head (a rigid pose removed), the jaw outline's and the
    nose's landmarks that do not move relative to the head: their motion (canonical, IOD,
    the head motion and the jaw drop removed) is under :data:`MOVING_IOD` and under
    :data:`MOVING_FACTOR` times the RMS the pose leaves on its stable landmarks (the
    generic depth's error on this face). Vectors do not sit there (nor on grid sites
    anchored close by). Without a pose, none: a similarity leaves no turn to absorb."""
    from elasticgl.face.fit_pose import STABLE

    still = np.zeros(N_LANDMARKS, dtype=bool)
    if head.pose is None:
        return still
    size = np.hypot(*np.asarray(motion, dtype=np.float64).T)
    bar = max(MOVING_IOD, MOVING_FACTOR * float(np.sqrt(np.mean(size[list(STABLE)] ** 2))))
    rigid = list(RIGID_LANDMARKS)
    still[rigid] = size[rigid] < bar
    return still


def _with_pose(head: HeadMotion, *, pose: HeadPose) -> HeadMotion:
    """``head`` with the rigid ``pose`` to remove instead of its similarity, when the pose
    turns the head out of the image plane by at least :data:`POSE_MIN_DEGREES`; below
    that the similarity (and the dense fit's affine correction) is kept: a few degrees of
    turn are within its reach, and an expression that moves the stable landmarks would
    otherwise be taken for a small turn."""
    if pose.out_of_plane < POSE_MIN_DEGREES:
        return head
    return replace(head, pose=pose)


def _reach(positions: np.ndarray, still: np.ndarray) -> np.ndarray | None:
    """(S,) the largest sigma for each site: its distance to the nearest ``still`` landmark
    (those of the jaw line) over :data:`~elasticgl.face.fit_solver.REACH` (None: none)."""
    if not len(still):
        return None
    d = np.sqrt(np.min(np.sum((positions[:, None, :] - still[None, :, :]) ** 2, axis=-1), axis=1))
    out: np.ndarray = d / REACH
    return out


def remove_head_motion(head: HeadMotion, expressive: np.ndarray) -> np.ndarray:
    """The expressive landmarks (68, 2) mapped onto the neutral photo: the rigid pose (or
    the similarity) removed, then the dense fit's affine correction."""
    if head.pose is None:
        return head.apply(expressive)
    points = head.pose.landmarks_to_neutral(expressive)
    if head.correction is None:
        return points
    a = head.correction
    out: np.ndarray = np.linalg.solve(np.eye(2) + a[:, :2], (points - a[:, 2]).T).T
    return out


def frontalised(vector: PresetVector, pose: Pose) -> PresetVector:
    """``vector`` (fitted on a face of ``pose``) made frontal: placed on that face with its
    pose's foreshortening (:func:`elasticgl.face.placement.place_vector`), it gives the
    field that was fitted; on a frontal face, that field with the turn taken out."""

    r = 1.0
    offset = np.array(vector.offset)
    for _ in range(3):  # the side's scale depends on the (new) offset's x
        x = float((vector.anchor.position(CANONICAL_SHAPE) + offset)[0])
        r = pose.scale_at(x)
        offset = np.array(vector.offset) * (1.0 / r, 1.0)
    if r == 1.0 or vector.angle is None or vector.d0 is None:
        return vector
    theta = math.radians(vector.angle)
    u = np.array([math.cos(theta) / r, -math.sin(theta)])
    gain = 1.0 / float(np.hypot(*u))  # placement's gain for the new direction
    return replace(
        vector,
        offset=(float(offset[0]), float(offset[1])),
        angle=float(math.degrees(math.atan2(-u[1], u[0]))),
        sigma=vector.sigma / gain,
        d0=vector.d0 / gain,
    )


def _fitted(
    neutral: np.ndarray, placed: PlacedExpression, samples: FlowSamples | None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Where the placed preset takes the neutral landmarks, and its displacement at the
    flow samples (two-sided when it opens the mouth, as a render reads it)."""
    from elasticgl.core.reference import displacement

    sample_fit = None if samples is None else np.zeros_like(samples.points)
    if not placed.controls and not placed.opens:
        return neutral.copy(), sample_fit
    if not placed.opens:
        fitted = neutral + displacement(neutral, placed.controls)
        if samples is not None:
            sample_fit = displacement(samples.points, placed.controls)
        return fitted, sample_fit
    from elasticgl.core.mouth import sheet
    from elasticgl.face.mouth import mouth_geometry, moved_landmarks

    both, layer = mouth_geometry(neutral, placed.controls, placed.sides, placed.jaw)
    assert layer is not None
    fitted = moved_landmarks(neutral, both, layer)
    if samples is not None:
        pts = samples.points
        t, _o = layer.seam.frame(pts)
        lower = (np.abs(t) < 1.0) & (layer.seam.offset("lower", pts) > 0)
        up = sheet(pts, both, layer, "upper")[0]
        down = sheet(pts, both, layer, "lower")[0]
        sample_fit = np.where(lower[:, None], down, up)
    return fitted, sample_fit


def _with_correction(
    head: HeadMotion,
    raw: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    nuisance: np.ndarray,
    chosen: Sequence[int],
    w: np.ndarray,
    frame: Similarity,
) -> HeadMotion:
    """``head`` with the affine field the joint fit left (canonical) turned into pixels."""
    gx, gy, mx, my = raw
    cx = np.linalg.lstsq(nuisance, mx - gx[:, list(chosen)] @ w[:, 0], rcond=None)[0]
    cy = np.linalg.lstsq(nuisance, my - gy[:, list(chosen)] @ w[:, 1], rcond=None)[0]
    b = np.array([[cx[1], cx[2]], [cy[1], cy[2]]])  # a_can(q) = b q + (cx0, cy0)
    inv = frame.inverse()
    lin_f, lin_i = frame.linear, inv.linear
    a = lin_f @ b @ lin_i
    a0 = lin_f @ (b @ np.array(inv.t) + np.array([cx[0], cy[0]]))
    return replace(head, correction=np.hstack([a, a0[:, None]]))


def _corrected(samples: FlowSamples, head: HeadMotion) -> FlowSamples:
    """The flow samples with the joint fit's head-motion correction removed: an aligned
    point ``p`` maps to ``(I + A)^-1 (p - a0)``."""
    assert head.correction is not None
    a = head.correction
    ends = samples.points + samples.motion
    moved = np.linalg.solve(np.eye(2) + a[:, :2], (ends - a[:, 2]).T).T
    return replace(samples, motion=moved - samples.points)


def fit_photos(
    neutral_image: np.ndarray,
    expressive_image: np.ndarray,
    neutral_landmarks: np.ndarray,
    expressive_landmarks: np.ndarray,
    *,
    dense: bool | None = None,
    aligned: bool = False,
    **options: Any,
) -> FitResult:
    """:func:`fit` from the two photos: the landmarks and, with OpenCV, the dense flow.

    The head motion is estimated from the landmarks (or none with ``aligned``), the
    expressive photo is aligned to the neutral one, the optical flow between them inside
    the face (:func:`elasticgl.face.flow.face_flow`) is sampled and fitted together with
    the landmarks.

    Parameters
    ----------
    neutral_image, expressive_image : uint8 (H, W, 3|4) and (H', W', 3|4)
    neutral_landmarks, expressive_landmarks : (68, 2) pixels of their photos
    dense : True: the dense fit (OpenCV needed, else a UserError); False: the landmarks
        only; None (default): dense when OpenCV is installed, else the landmarks and a note
    aligned : the photos are registered: no head motion
    options : passed on to :func:`fit` (``vectors``, ``sigma``, ``name``, ``description``)
    """
    from elasticgl.face import flow as flow_module

    neutral = _check_points(neutral_landmarks, "neutral landmarks")
    expressive = _check_points(expressive_landmarks, "expressive landmarks")
    head = identity_motion() if aligned else estimate_head_motion(neutral, expressive)
    if options.get("pose", True) and not head.aligned:
        head = _with_pose(
            head, pose=estimate_head_pose(neutral, expressive, head.similarity, head.weights)
        )
    notes: list[str] = []
    if dense is None:
        dense = flow_module.flow_available()
        if not dense:
            notes.append(
                f"landmarks only: the dense fit needs optical flow, {flow_module.INSTALL_HINT}"
            )
    flow = samples = None
    if dense:
        shape = neutral_image.shape[:2]
        aligned_image = align_photo(head, expressive_image, shape)
        flow = flow_module.face_flow(neutral_image, aligned_image, neutral)
        samples = flow_module.flow_samples(flow, neutral)
    result = fit(neutral, expressive, head_motion=head, samples=samples, **options)
    if result.head is not None and result.head.correction is not None:
        size = float(np.linalg.norm(result.head.correction[:, :2], 2))
        if size > MAX_CORRECTION:
            notes.append(
                f"the dense fit's head-motion correction ({100 * size:.1f}% non-rigid) is "
                f"over {100 * MAX_CORRECTION:g}%: a turned head or an expression of the whole "
                "face, not head motion; kept the landmarks' estimate"
            )
            result = fit(
                neutral, expressive, head_motion=head, samples=samples, joint=False, **options
            )
    return replace(result, notes=(*notes, *result.notes), flow=flow)


def align_photo(head: HeadMotion, image: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """The expressive photo on the neutral photo's grid (``shape`` (H, W, ...)) with the
    head motion removed: the rigid pose's per-pixel map, or the similarity (and the dense
    fit's correction), uint8 (H, W, 3)."""
    h, w = int(shape[0]), int(shape[1])
    if head.pose is None:
        return _warp_affine(image, head.matrix, (w, h))
    aligned = head.pose.align_image(image, (h, w))
    if head.correction is None:
        return aligned
    # the correction maps neutral y to y + a(y) in the pose-aligned photo
    a = head.correction
    inverse = np.linalg.inv(np.eye(2) + a[:, :2])
    return _warp_affine(aligned, np.hstack([inverse, -(inverse @ a[:, 2:])]), (w, h))


def _warp_affine(
    image: np.ndarray, sim: Similarity | np.ndarray, size: tuple[int, int]
) -> np.ndarray:
    """``image`` resampled so that its point ``p`` lands at ``sim(p)``; ``size = (W, H)``.

    ``sim`` is a :class:`Similarity` or a (2, 3) affine matrix.
    """
    from PIL import Image

    if isinstance(sim, Similarity):
        inv = sim.inverse().matrix  # output -> input, the form Pillow's AFFINE takes
    else:
        lin = np.linalg.inv(np.asarray(sim, dtype=np.float64)[:, :2])
        inv = np.hstack([lin, -(lin @ np.asarray(sim)[:, 2])[:, None]])
    img = Image.fromarray(np.ascontiguousarray(image[..., :3]))
    out = img.transform(
        size,
        Image.Transform.AFFINE,
        tuple(float(v) for v in inv.reshape(-1)),
        resample=Image.Resampling.BILINEAR,
    )
    return np.asarray(out, dtype=np.uint8).copy()

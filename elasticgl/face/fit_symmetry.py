"""The fit's symmetry decision: which landmark pairs move as mirror images of each other.

A fitted smile made of single vectors copies every small left-right difference of the one
example, and of its leftover head pose, onto every face it is placed on. Where the example's
motion is close to mirror-symmetric about the face's midline, the fit places mirrored vector
pairs instead (one ``mirror = true`` vector for both sides, shared parameters); single
vectors stay only where the motion is really one-sided.

The measure, per mirrored landmark pair ``(i, j = MIRROR_INDEX[i])`` of the pose-removed
motion in the neutral face's canonical frame (IOD; the midline is ``x = 0``): with the
mirror ``M = diag(-1, 1)``,

    a_ij = |m_i - M m_j| / max(|m_i|, |m_j|, MOTION_FLOOR)

0 when the twin moves as the mirror image, 1 when one side moves and the other does not
(or they move in unrelated directions), 2 when they move as copies across the midline. A
pair is *symmetric* when ``a_ij <=`` :data:`ASYMMETRY_THRESHOLD`; a pair that both move
less than :data:`MOTION_FLOOR` (landmark noise) is *still*, and may take either kind. A
landmark on the midline is its own twin (``a = 2 |m_x| / |m|``): where it moves vertically
it gets no single vector (one there could push the midline sideways; the mirrored pairs
beside it carry its motion), elsewhere it may take one.

When a rigid 3-D head turn was removed (:mod:`elasticgl.face.fit_pose`), before measuring,
the two rigid motions that are mirror-antisymmetric, a sideways shift and
an in-plane roll about the landmarks' centroid, are fitted by least squares over the 68
landmarks and removed (:func:`antisymmetric_rigid`): what the head pose left of a turned
head (on the real pair, a 0.02 IOD shift and a 1.9 degree roll that put the brows and the
jaw out of mirror) would otherwise hide a symmetric smile. Under ``auto`` and ``on`` the fit
does not fit that rigid part either (it is head motion, not expression; it stays in the
reported residual); under ``off`` the motion is fitted as it is. NumPy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from elasticgl.errors import UserError
from elasticgl.face.landmark_schema import MIRROR_INDEX, N_LANDMARKS

#: The ``symmetric`` modes of :func:`elasticgl.face.fit.fit` (``--symmetric`` in the CLI).
SYMMETRIC_MODES: tuple[str, ...] = ("auto", "on", "off")
#: A pair whose twin's mirrored motion differs from its own by at most this fraction of the
#: larger of the two is symmetric (0.5: the two sides agree better than they disagree; a
#: one-sided motion reads 1, the detector's jitter on a symmetric smile 0.1-0.3).
ASYMMETRY_THRESHOLD = 0.5
#: Motions below this (IOD, about dlib's landmark jitter on a 100 px IOD) are not told apart:
#: the denominator's floor, so two still landmarks do not read as one-sided.
MOTION_FLOOR = 0.02

#: ``Symmetry.kind`` codes (also ``mirrored`` of ``fit_solver._Atoms.make``).
SINGLE, MIRRORED, EITHER = 0, 1, -1

_MIRROR = np.array([-1.0, 1.0])


@dataclass(frozen=True)
class Symmetry:
    """The symmetry of an example's motion and the fit's choice.

    ``asymmetry`` (68,): ``a_ij`` of each landmark's pair; ``kind``
    (68,) int: :data:`MIRRORED` (mirrored vectors only), :data:`SINGLE` (single only) or
    :data:`EITHER` (still pairs, a midline landmark moving sideways); ``mode``: the mode
    asked for; ``overall``: the motion-weighted mean asymmetry over the pairs; ``shift``,
    ``roll_deg``, ``centre``: the rigid motion left unfitted (0 unless a head turn was
    removed, or under ``off``).
    """

    mode: str
    asymmetry: np.ndarray
    kind: np.ndarray
    overall: float
    shift: float = 0.0
    roll_deg: float = 0.0
    centre: tuple[float, float] = (0.0, 0.0)  # the roll's centre, canonical IOD

    def rigid(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) the shift and roll's motion at canonical ``points`` (IOD) that the fit
        leaves unfitted (zeros under ``off``)."""
        if self.shift == 0.0 and self.roll_deg == 0.0:
            return np.zeros((len(points), 2))
        p = np.asarray(points, dtype=np.float64) - self.centre
        w = math.radians(self.roll_deg)
        return np.column_stack([self.shift - w * p[:, 1], w * p[:, 0]])

    @property
    def mirrored(self) -> np.ndarray:
        """(68,) bool: landmarks whose vectors are mirrored pairs only."""
        return np.asarray(self.kind == MIRRORED)

    @property
    def paired(self) -> np.ndarray:
        """(68,) bool: landmarks that have a twin (off the midline)."""
        return np.array(MIRROR_INDEX) != np.arange(N_LANDMARKS)

    @property
    def one_sided(self) -> int:
        """The number of landmark pairs fitted with single vectors."""
        return int(np.sum(self.paired & (self.kind == SINGLE))) // 2

    def line(self) -> str:
        """One line for the fit's summary and the preset's description."""
        pairs = int(np.sum(self.paired)) // 2
        rigid = (
            ""
            if not (self.shift or self.roll_deg)
            else (
                f"; head motion left by the pose, not fitted: shift {self.shift:+.3f} IOD, "
                f"roll {self.roll_deg:+.1f} deg"
            )
        )
        if self.mode == "off":
            return f"symmetric off: single vectors only (motion asymmetry {self.overall:.2f})"
        if self.mode == "on":
            return f"symmetric on: mirrored vectors only, on all {pairs} pairs{rigid}"
        return (
            f"symmetric auto: mirrored vectors on {int((self.mirrored & self.paired).sum()) // 2} "
            f"of {pairs} landmark pairs, single on {self.one_sided}, either on still ones; "
            f"no single vector on {int((self.mirrored & ~self.paired).sum())} of "
            f"{int((~self.paired).sum())} midline landmarks (asymmetry > "
            f"{ASYMMETRY_THRESHOLD:g}; motion asymmetry {self.overall:.2f}){rigid}"
        )


def check_mode(value: object) -> str:
    """``value`` as a symmetric mode, or a UserError naming what is allowed."""
    mode = str(value).lower() if isinstance(value, str) else value
    if mode not in SYMMETRIC_MODES:
        raise UserError(f"symmetric: {value!r} is not one of {', '.join(SYMMETRIC_MODES)}")
    return str(mode)


def pair_asymmetry(motion: np.ndarray) -> np.ndarray:
    """(68,) ``a_ij`` of each landmark's mirrored pair from (68, 2) canonical motions (IOD).

    A landmark on the midline is its own twin: ``2 |m_x| / |m|``, 0 for a vertical motion."""
    m = np.asarray(motion, dtype=np.float64)[:N_LANDMARKS]
    twin = m[list(MIRROR_INDEX)] * _MIRROR
    size = np.maximum(np.maximum(np.hypot(*m.T), np.hypot(*twin.T)), MOTION_FLOOR)
    return np.asarray(np.hypot(*(m - twin).T) / size)


def antisymmetric_rigid(q: np.ndarray, motion: np.ndarray) -> tuple[float, float, np.ndarray]:
    """The least-squares sideways shift (IOD), roll (radians, about the centroid of ``q``)
    and centroid (2,) of (68, 2) canonical motions at canonical positions ``q``."""
    centre = np.asarray(q, dtype=np.float64)[:N_LANDMARKS].mean(axis=0)
    r = np.asarray(q, dtype=np.float64)[:N_LANDMARKS] - centre
    a = np.zeros((2 * N_LANDMARKS, 2))
    a[0::2, 0] = 1.0
    a[0::2, 1] = -r[:, 1]
    a[1::2, 1] = r[:, 0]
    m = np.asarray(motion, dtype=np.float64)[:N_LANDMARKS].reshape(-1)
    coef = np.linalg.lstsq(a, m, rcond=None)[0]
    return float(coef[0]), float(coef[1]), centre


def decide(
    q: np.ndarray, motion: np.ndarray, mode: str = "auto", *, turned: bool = False
) -> Symmetry:
    """The fit's choice for (68, 2) canonical motions (IOD) at canonical positions ``q``;
    ``turned``: a rigid head turn was removed (then its leftover shift and roll are too)."""
    mode = check_mode(mode)
    shift, roll, centre = antisymmetric_rigid(q, motion)
    if mode == "off" or not turned:
        shift, roll = 0.0, 0.0
    removed = Symmetry(
        mode, np.zeros(0), np.zeros(0), 0.0, shift, math.degrees(roll), (centre[0], centre[1])
    )
    m = np.asarray(motion, dtype=np.float64)[:N_LANDMARKS]
    a = pair_asymmetry(m - removed.rigid(np.asarray(q)[:N_LANDMARKS]))
    paired = np.array(MIRROR_INDEX) != np.arange(N_LANDMARKS)
    size = np.hypot(*m.T) + np.hypot(*m[list(MIRROR_INDEX)].T)
    weight = np.where(paired, size, 0.0)
    overall = float(weight @ a / weight.sum()) if weight.sum() > 0 else 0.0
    kind = np.full(N_LANDMARKS, EITHER)
    if mode == "on":  # the midline too: a single vector there could move it sideways
        kind[:] = MIRRORED
    elif mode == "off":
        kind[paired] = SINGLE
    else:
        still = np.maximum(np.hypot(*m.T), np.hypot(*m[list(MIRROR_INDEX)].T)) < MOTION_FLOOR
        kind = np.where(a <= ASYMMETRY_THRESHOLD, MIRRORED, SINGLE)
        kind[still | (~paired & (kind == SINGLE))] = EITHER
    return replace(removed, asymmetry=a, kind=kind, overall=overall)

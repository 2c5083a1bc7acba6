"""The two-sided fit: where the example's lips are apart, the fit opens the mouth too.

The mouth's two-sided field (:mod:`elasticgl.core.mouth`, docs/mouth.md) moves a point
on the upper side by ``D_U = d_b + (1 - m_U) d_u + m_U (d_l + d_j)`` and one on the lower
side by the same with ``m_L``: ``d_b`` from the vectors that move both sides, ``d_u`` and
``d_l`` from the upper and lower side's vectors, ``d_j`` the jaw drop. Every term stays
linear in the vectors' ``w = d0 u`` and in the drop, so the fit's least squares keep
their form: an atom that moves one side has its columns multiplied, row by row, by
``1 - m`` (upper) or ``m`` (lower), ``m`` being the ``m_side`` of the sheet that row lies
on (:meth:`FitMouth.row_weight`).

* **Rows.** A landmark or flow sample lies on the lower side when it is inside the mouth's
  slab and below the lower inner lip (the inner lips 61-63 on the upper, 65-67 on the
  lower, as :func:`elasticgl.face.mouth.moved_landmarks` reads a render).
* **Atoms.** A site within :data:`SIDE_REACH` of the mouth (inside its slab) may carry a
  vector that moves its own side only, besides one that moves both; elsewhere both.
* **Jaw.** The drop is estimated first, from the chin's landmarks (:data:`CHIN`) alone, by
  least squares against the jaw field of a unit drop, clipped to ``[0, MAX_JAW]``; its
  motion is taken out of the targets before the vectors are fitted.

Everything is in the neutral face's canonical frame (IOD), so the seam is the canonical
landmarks' own and a preset placed on any face reproduces it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from elasticgl.core.mouth import (
    CLOSED_GAP,
    JawDrop,
    MouthLayer,
    MouthSeam,
    jaw_field,
    jaw_from_landmarks,
    seam_from_landmarks,
    side_weight,
)
from elasticgl.face.fit_solver import BOTH, LOWER, UPPER
from elasticgl.face.landmark_schema import N_LANDMARKS
from elasticgl.face.mouth_spec import MAX_JAW

#: Sites closer than this (IOD, across the mouth, inside its slab) to the middle of the
#: mouth may carry one-sided vectors.
SIDE_REACH = 0.45
#: The chin's landmarks, which only the jaw moves: the drop is estimated from them.
CHIN: tuple[int, ...] = (6, 7, 8, 9, 10)
#: A small drop, to make the unit jaw field with the narrowest neck fade (IOD).
_UNIT = 0.1


def inner_gap(points: np.ndarray) -> float:
    """The inner lips' opening, IOD: the mean distance of 61/67, 62/66, 63/65 along the
    mouth's normal (0 or less: closed)."""
    from elasticgl.face.frame import interocular_distance

    pts = np.asarray(points, dtype=np.float64)
    seam = seam_from_landmarks(pts, interocular_distance(pts))
    n = np.array(seam.normal)
    gap = (pts[[67, 66, 65]] - pts[[61, 62, 63]]) @ n
    return float(gap.mean()) / seam.iod


def opens(neutral: np.ndarray, target: np.ndarray) -> bool:
    """Whether the example's inner lips are at least ``CLOSED_GAP`` IOD further apart than
    the neutral's (both (68, 2) in one frame)."""
    return inner_gap(target) - inner_gap(neutral) >= CLOSED_GAP


@dataclass(frozen=True)
class FitMouth:
    """The neutral face's mouth seam and unit jaw drop in the canonical frame (IOD)."""

    seam: MouthSeam
    unit_jaw: JawDrop

    @classmethod
    def make(cls, q: np.ndarray) -> FitMouth:
        """From the canonical neutral landmarks ``q`` (68, 2): their IOD in canonical
        units, as a render measures it on the face's pixels."""
        from elasticgl.face.frame import interocular_distance

        seam = seam_from_landmarks(q, interocular_distance(q))
        return cls(seam, jaw_from_landmarks(q, seam, _UNIT))

    def lower_rows(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: the rows on the lower side (the first 68 rows are the landmarks)."""
        t, _o = self.seam.frame(points)
        lower = (np.abs(t) < 1.0) & (self.seam.offset("lower", points) > 0)
        if len(points) >= N_LANDMARKS:
            lower[[61, 62, 63]] = False
            lower[[65, 66, 67]] = True
        out: np.ndarray = lower
        return out

    def row_weight(self, points: np.ndarray) -> np.ndarray:
        """(N,) ``m_side`` of the sheet each row lies on (see the module docstring)."""
        lower = self.lower_rows(points)
        m_u = side_weight(points, self.seam, "upper")[0]
        m_l = side_weight(points, self.seam, "lower")[0]
        out: np.ndarray = np.where(lower, m_l, m_u)
        return out

    def jaw_columns(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) what a drop of 1 IOD moves each row by (``m d_j``; the neutral face)."""
        with np.errstate(under="ignore"):
            d = jaw_field(points, self.seam, self.unit_jaw)[0] / _UNIT
        out: np.ndarray = d * self.row_weight(points)[:, None]
        return out

    def estimate_jaw(self, points: np.ndarray, motion: np.ndarray) -> float:
        """The drop (IOD, in ``[0, MAX_JAW]``) that best explains the chin's motion."""
        chin = list(CHIN)
        col = self.jaw_columns(points[chin])
        norm = float(np.sum(col * col))
        if not norm > 0:
            return 0.0
        drop = float(np.sum(col * motion[chin])) / norm
        return min(max(drop, 0.0), MAX_JAW)

    def site_sides(self, positions: np.ndarray) -> np.ndarray:
        """(S,) UPPER or LOWER for sites near the mouth (their side), else BOTH."""
        t, o = self.seam.frame(positions)
        near = (np.abs(t) < 1.0) & (np.abs(o - self.seam.split_offset) < SIDE_REACH)
        lower = self.seam.offset("lower", positions) > 0
        upper_lip = self.seam.offset("upper", positions) <= 0
        side = np.where(lower, LOWER, np.where(upper_lip, UPPER, BOTH))
        out: np.ndarray = np.where(near, side, BOTH)
        return out

    def layer(self, jaw: float) -> MouthLayer:
        """The layer of the jaw drop alone (its vectors added by the fold check)."""
        drop = jaw_from_landmarks_like(self.unit_jaw, jaw)
        return MouthLayer(self.seam, (), (), drop)


def jaw_from_landmarks_like(unit: JawDrop, drop: float) -> JawDrop | None:
    """``unit``'s jaw with a drop of ``drop`` IOD (None for no drop)."""
    if not drop > 0:
        return None
    return unit.scaled(drop / unit.drop)

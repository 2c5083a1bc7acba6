"""Robust head motion between two photos of a face (docs/method.md E4, step 1 of the fit).

Between a neutral and an expressive photo the head may have moved, turned or come closer to
the camera; that similarity is not expression and the fit removes it first. It is estimated
from all 68 landmarks with a robust M-estimator, so that the points the expression moves (a
smile's mouth and cheeks, a frown's brows, lids that close on the eye corners) do not drag
it:

1. **Start (least median of squares).** Every pair of landmarks at least
   :data:`MIN_PAIR_IOD` apart defines the similarity that maps its two expressive points
   onto its two neutral ones; the one whose *median* residual over the 68 points is
   smallest is kept. It is right while fewer than half the landmarks move with the
   expression.
2. **Scale.** The residual scale ``sigma`` (per axis) is the median residual length of that
   start divided by 1.1774 (the median of a 2-D Gaussian's length is ``1.1774 sigma``), at
   least :data:`MIN_SCALE_IOD` (landmark detectors are not more precise than that).
3. **Tukey's biweight (IRLS).** Each landmark gets the weight
   ``(1 - (r / (c sigma))^2)^2`` for a residual ``r < c sigma`` (0 beyond), with
   ``c =`` :data:`TUKEY_C`; the weighted least-squares similarity
   (:func:`~elasticgl.face.frame.fit_similarity`) is refitted and the weights recomputed
   until they settle. Points that the expression moved by more than ``c sigma`` take no part.

Every step is equivariant: applying a similarity to the expressive landmarks gives the
same weights and the same mapped points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from elasticgl.face.frame import Similarity, fit_similarity, interocular_distance
from elasticgl.face.landmarks import N_LANDMARKS

if TYPE_CHECKING:
    from elasticgl.face.fit_pose import HeadPose

#: Tukey's biweight constant (95 % efficiency for Gaussian residuals), in units of sigma.
TUKEY_C = 4.685
#: The residual scale is at least this (IOD): 0.03 % of the IOD, a guard for exact synthetic
#: landmarks (real ones, integer pixels from a detector, have a median residual 10-100 times
#: larger, which sets the scale). Exact landmarks thus reject points the expression moved by
#: more than ``TUKEY_C`` times it (0.14 % IOD).
MIN_SCALE_IOD = 3e-4
#: Landmark pairs closer than this (IOD) are not used to start: their similarity is unstable.
MIN_PAIR_IOD = 0.3
#: Most reweighting rounds; they stop earlier when no weight changes by more than 1e-12.
MAX_ROUNDS = 50
#: The median of the length of a 2-D standard Gaussian: sqrt(2 ln 2).
_RAYLEIGH_MEDIAN = math.sqrt(2.0 * math.log(2.0))


@dataclass(frozen=True)
class HeadMotion:
    """The head motion between two photos, from the expressive landmarks onto the neutral ones.

    Attributes
    ----------
    similarity : maps the expressive photo's pixels onto the neutral photo's (the robust
        landmark estimate)
    weights : (68,) Tukey weights in [0, 1] of the final fit (0: moved by the expression)
    sigma_px : the residual scale used (per axis), neutral pixels
    aligned : True when nothing was estimated (``--aligned``: the identity)
    correction : None, or the (2, 3) matrix ``[A | a0]`` of the affine displacement
        ``a(y) = A y + a0`` (neutral pixels) that the dense fit found left after
        ``similarity``, jointly with its vectors: content of the neutral photo at ``y``
        lies at ``y + d(y) + a(y)`` in the aligned expressive photo
    pose : None, or the rigid 3-D head pose the fit removes instead of ``similarity``
        (:mod:`elasticgl.face.fit_pose`; ``correction`` then applies after it)
    """

    similarity: Similarity
    weights: np.ndarray
    sigma_px: float
    aligned: bool = False
    correction: np.ndarray | None = None
    pose: HeadPose | None = None

    @property
    def matrix(self) -> np.ndarray:
        """(2, 3) the whole head motion removed, expressive pixels -> neutral pixels.

        ``similarity`` followed by the inverse of ``y -> y + a(y)``.
        """
        m = self.similarity.matrix
        if self.correction is None:
            return m
        inv = np.linalg.inv(np.eye(2) + self.correction[:, :2])
        return np.hstack([inv @ m[:, :2], (inv @ (m[:, 2] - self.correction[:, 2]))[:, None]])

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map expressive points (..., 2) onto the neutral photo (:attr:`matrix`)."""
        m = self.matrix
        return np.asarray(points, dtype=np.float64) @ m[:, :2].T + m[:, 2]

    def _parts(self) -> tuple[float, float, float]:
        lin = self.matrix[:, :2]
        a = 0.5 * (lin[0, 0] + lin[1, 1])
        b = 0.5 * (lin[1, 0] - lin[0, 1])
        rest = lin - np.array([[a, -b], [b, a]])
        return math.hypot(a, b), math.atan2(b, a), float(np.linalg.norm(rest, 2))

    @property
    def scale(self) -> float:
        """The zoom removed (1: none): of the similarity part of :attr:`matrix`."""
        return self._parts()[0]

    @property
    def angle_degrees(self) -> float:
        """The rotation removed, degrees (positive: clockwise on screen)."""
        return math.degrees(self._parts()[1])

    @property
    def shift(self) -> tuple[float, float]:
        """The shift removed, neutral pixels (the image origin's)."""
        tx, ty = self.matrix[:, 2]
        return float(tx), float(ty)

    @property
    def anisotropy(self) -> float:
        """The non-similar part of :attr:`matrix` (spectral norm; 0: a similarity)."""
        return self._parts()[2]

    def describe(self) -> str:
        """One line: ``scale 0.961, rotation -3.01 deg, shift (12.1, -8.0) px``."""
        if self.aligned:
            return "none (--aligned: the photos are taken as registered)"
        if self.pose is not None:
            text = self.pose.describe()
            if self.correction is not None:
                size = float(np.linalg.norm(self.correction[:, :2], 2))
                text += f"; joint with the dense fit, non-rigid part {100 * size:.1f}%"
            return text
        tx, ty = self.shift
        used = int(np.count_nonzero(self.weights > 0.5))
        text = (
            f"scale {self.scale:.3f}, rotation {self.angle_degrees:.2f} deg, "
            f"shift ({tx:.1f}, {ty:.1f}) px (robust: {used} of {N_LANDMARKS} landmarks "
            "weighted over 0.5"
        )
        if self.correction is not None:
            text += f"; joint with the dense fit, non-similar part {100 * self.anisotropy:.1f}%"
        return text + ")"


def identity_motion() -> HeadMotion:
    """The head motion of two photos declared registered: the identity, all weights 1."""
    return HeadMotion(Similarity.identity(), np.ones(N_LANDMARKS), 0.0, aligned=True)


def _pair_starts(a: np.ndarray, b: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, ...]:
    """Similarities (complex k, t) mapping each landmark pair of ``a`` onto ``b``."""
    za = a[:, 0] + 1j * a[:, 1]
    zb = b[:, 0] + 1j * b[:, 1]
    i, j = np.nonzero(keep)
    k = (zb[j] - zb[i]) / (za[j] - za[i])
    t = zb[i] - k * za[i]
    return k, t


def estimate_head_motion(neutral: np.ndarray, expressive: np.ndarray) -> HeadMotion:
    """The head motion from ``expressive`` onto ``neutral``, robust to the expression.

    Parameters
    ----------
    neutral, expressive : (68, 2) landmarks in the pixels of their photos

    Returns
    -------
    HeadMotion
        The similarity (expressive pixels -> neutral pixels) and the landmark weights.
    """
    n = np.asarray(neutral, dtype=np.float64)
    e = np.asarray(expressive, dtype=np.float64)
    iod = interocular_distance(n)
    floor = MIN_SCALE_IOD * iod
    # 1. least median of squares over landmark pairs (in neutral pixels: equivariant)
    dn = np.hypot(*(n[:, None, :] - n[None, :, :]).transpose(2, 0, 1))
    de = np.hypot(*(e[:, None, :] - e[None, :, :]).transpose(2, 0, 1))
    keep = np.triu((dn >= MIN_PAIR_IOD * iod) & (de > 0), 1)
    zn = n[:, 0] + 1j * n[:, 1]
    ze = e[:, 0] + 1j * e[:, 1]
    k, t = _pair_starts(e, n, keep)
    residual = np.abs(k[:, None] * ze[None, :] + t[:, None] - zn[None, :])
    medians = np.median(residual, axis=1)
    best = int(np.argmin(medians))
    # 2. the scale, fixed from the start (an MM-estimator's choice: it cannot collapse)
    sigma = max(float(medians[best]) / _RAYLEIGH_MEDIAN, floor)
    cut = TUKEY_C * sigma
    r = residual[best]
    weights = np.where(r < cut, (1.0 - (r / cut) ** 2) ** 2, 0.0)
    # 3. Tukey IRLS
    sim = Similarity(
        abs(k[best]), math.atan2(k[best].imag, k[best].real), (t[best].real, t[best].imag)
    )
    for _ in range(MAX_ROUNDS):
        if np.count_nonzero(weights) < 2:
            break
        sim = fit_similarity(e, n, weights=weights)
        r = np.hypot(*(sim.apply(e) - n).T)
        new = np.where(r < cut, (1.0 - (r / cut) ** 2) ** 2, 0.0)
        done = float(np.max(np.abs(new - weights))) <= 1e-12
        weights = new
        if done:
            break
    return HeadMotion(sim, weights, sigma)

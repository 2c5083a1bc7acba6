"""Fitting control vectors from an example pair (docs/method.md E4, 4.9: 1.4 made a solve).

Given the 68 landmarks of a neutral face and of the same face with an expression,
:func:`fit` finds control vectors whose warp moves the neutral landmarks onto the
expressive ones, and writes them as a landmark-anchored preset (:mod:`elasticgl.face.presets`),
so the expression transfers to any other face.

The method, step by step (``docs/fit.md`` has the same in prose):

1. **Head motion.** A similarity ``S`` from the expressive landmarks onto the neutral ones
   is fitted robustly over all 68 landmarks (least median of squares, then Tukey's
   biweight: :func:`elasticgl.face.head_motion.estimate_head_motion`), so the points the
   expression moves do not drag it. The targets are ``S(expressive) - neutral``: a turned,
   moved or zoomed head is not "expression". Any similarity applied to the expressive
   landmarks therefore gives the same fit. ``aligned=True`` removes nothing.
2. **Canonical frame.** Everything is expressed in the neutral face's canonical frame,
   ``F = canonical_to_image(neutral)``: positions ``q_i = F^-1(neutral_i)``, motions
   ``m_i = F^-1(target_i - neutral_i)`` (vectors), lengths in IOD.
3. **Atoms.** A candidate vector ("atom") sits on a landmark with an isotropic sigma from
   :data:`SIGMA_SET` (or the one sigma given). Its displacement at landmark ``i`` is
   ``g_k(q_i) w_k`` with ``g_k = exp(-|q_i - q_k|^2 / (2 sigma_k^2))`` and
   ``w_k = d0_k u_k``: linear in the 2-vector ``w_k``. A *mirrored atom* ties a landmark's
   vector to its left-right twin's (``MIRROR_INDEX``) the way a preset's ``mirror = true``
   does (twin direction ``(-w_x, w_y)``), so its x columns are ``g_k - g_k'`` and its y
   columns ``g_k + g_k'``. The x and y components decouple into two linear problems that
   share the atom choice.
4. **Ridge least squares.** For a chosen set of atoms, ``w`` minimises
   ``sum_i |m_i - sum_k g_k(q_i) w_k|^2 + lambda sum_k c_k |w_k|^2`` in closed form (the
   normal equations plus ``lambda c_k`` on the diagonal; ``c_k`` is 2 for a mirrored atom,
   which places two vectors). Both terms are in IOD^2 and the columns are O(1), so
   ``lambda`` reads as "landmarks' worth": with ``lambda = 0.01`` a vector of strength
   ``w`` costs as much as missing one landmark by ``0.1 |w|``. It is also ``lambda / pi``
   times the Dirichlet energy of each vector's own field (``integral |grad(g w)|^2 =
   pi |w|^2`` for any sigma), so it favours neither narrow nor wide vectors.
5. **Selection.** ``lambda`` (from :data:`LAMBDA_GRID`) and, when not given, the number of
   vectors are chosen by leave-landmarks-out cross-validation: the landmarks are split into
   :data:`CV_FOLDS` interleaved folds, and each fold's motions are predicted by a greedy
   fit to the others (order-recursive matching pursuit: each step adds the atom whose
   ridge refit lowers the residual most per placed vector; a mirrored atom wins over a
   single one while its gain per vector is at least :data:`MIRROR_PREFERENCE` of the
   single's). The held-out RMS picks ``lambda``; the count is the smallest whose held-out
   RMS is within :data:`CV_TOLERANCE` of the best, up to :data:`MAX_AUTO_VECTORS`. The
   final fit on all landmarks then searches harder for that count: :data:`STARTS` greedy
   runs, each forced to begin with another of the best first atoms, stopping at the count
   or at :data:`RESIDUAL_FLOOR`; the :data:`REFINED` best get :data:`SWAP_PASSES` passes of
   single-atom exchanges and drop atoms while the residual stays under the floor. Single
   vectors at twin landmarks whose solutions mirror each other (within
   :data:`MIRROR_TOLERANCE`, at most :data:`MIRROR_COST` times the residual) are tied
   into one mirrored vector.
6. **Fold-free.** The Jacobian determinant of ``T(y) = y + d(y)`` is checked analytically
   on a canonical grid around the face (the landmarks' box plus two of the widest sigmas,
   spaced 0.4 of the narrowest); while it falls below :data:`MIN_JACOBIAN_DET` the
   ridge weight of the atoms that dominate the worst point is multiplied by 4 and the
   coefficients re-solved; if that does not reach the bound in :data:`MAX_SHRINK_ROUNDS`
   rounds, all strengths are scaled down by bisection.
7. **Preset.** Each atom becomes a ``[[vector]]`` anchored at its landmark (no offset),
   with ``angle`` in the canonical frame, ``sigma`` and ``d0 = |w|`` in IOD and
   ``mirror = true`` for mirrored atoms.

**The dense fit** (``samples`` given, :func:`fit_photos` with OpenCV): the rows of the least
squares are the 68 landmarks (weight :data:`LANDMARK_WEIGHT` each) and the optical-flow
samples of :mod:`elasticgl.face.flow` (weight: their forward-backward confidence), all
rescaled to weigh 68 in total, so the floors and ``lambda`` keep their meaning; the sites
are the landmarks plus a canonical grid (:data:`GRID_SPACING`), a grid site being its
nearest landmark plus an offset. The head motion the robust similarity left is an affine
field fitted jointly with the vectors: its columns are projected out of the ridge problem
(Frisch-Waugh-Lovell; it is not penalised), and its coefficients are read back from the
residual. :func:`fit_photos` drops a correction over :data:`MAX_CORRECTION`.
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
from elasticgl.face.frame import CANONICAL_SHAPE, Similarity, canonical_to_image
from elasticgl.face.frame import interocular_distance as _iod
from elasticgl.face.head_motion import HeadMotion, estimate_head_motion, identity_motion
from elasticgl.face.landmarks import GROUPS, MIRROR_INDEX, N_LANDMARKS
from elasticgl.face.presets import Anchor, Preset, PresetVector

if TYPE_CHECKING:
    from elasticgl.face.flow import FaceFlow, FlowSamples

#: Radii of the candidate vectors, in IOD (geometric, x1.5): from the lids' and lips' own
#: scale (0.08 IOD, about 6 px on an 80 px IOD) to whole-cheek and jaw motion (0.4 IOD).
SIGMA_SET: tuple[float, ...] = (0.08, 0.12, 0.18, 0.27, 0.405)
#: Ridge weights tried by cross-validation (dimensionless, see the module docstring).
LAMBDA_GRID: tuple[float, ...] = (1e-3, 1e-2, 1e-1)
#: Number of interleaved landmark folds (landmark i is in fold i mod CV_FOLDS).
CV_FOLDS = 6
#: The automatic vector count is the smallest whose held-out RMS is at most
#: ``(1 + CV_TOLERANCE) * best`` (a parsimony rule).
CV_TOLERANCE = 0.05
#: Most placed vectors the automatic count chooses (the paper used 12 to 27 per face).
MAX_AUTO_VECTORS = 30
#: An automatic fit that leaves more than this landmark RMS (% IOD) says so in its notes.
AUTO_NOTE_PCT = 1.0
#: Most vectors ``--vectors N`` (``vectors=N``) may ask for.
MAX_VECTORS = 128
#: Selection stops when the RMS landmark residual is below this (IOD): 0.05% of the IOD.
RESIDUAL_FLOOR = 5e-4
#: A mirrored atom is preferred while its gain per placed vector is >= this fraction of
#: the best single atom's.
MIRROR_PREFERENCE = 0.85
#: The fitted warp keeps ``det(I + grad d) >= MIN_JACOBIAN_DET`` everywhere near the face
#: (0 is a fold; the paper's own lip vectors, d0 = sigma, reach 0.39).
MIN_JACOBIAN_DET = 0.2
#: Passes of single-atom exchanges after the greedy selection of the final fit.
SWAP_PASSES = 2
#: Two single vectors at twin landmarks become one mirrored vector when their strengths
#: mirror within this fraction (relative) ...
MIRROR_TOLERANCE = 0.25
#: ... and the landmark RMS after tying them is at most MIRROR_COST times the RMS before
#: (plus :data:`RESIDUAL_FLOOR`).
MIRROR_COST = 1.1
#: Greedy runs of the final fit, each forced to start from one of the best first atoms ...
STARTS = 8
#: ... of which this many of the best are refined by swaps and pruning.
REFINED = 2
#: Rounds of raising the ridge weight of the vectors that fold before uniform shrinking.
MAX_SHRINK_ROUNDS = 16
#: The dense fit: one landmark weighs as much as this many flow samples of confidence 1.
LANDMARK_WEIGHT = 8.0
#: The dense fit's joint head-motion correction (an affine field) is dropped when its linear
#: part is larger than this (spectral norm): 3 %, more than the robust estimate's error on
#: the bench's pairs (<= 1.3 %), less than a turned head's foreshortening.
MAX_CORRECTION = 0.03
#: The dense fit's candidate sites: the landmarks plus a canonical grid this far apart (IOD) ...
GRID_SPACING = 0.15
#: ... within this distance (IOD) of the landmarks' convex hull.
GRID_MARGIN = 0.1


_GROUP_OF = {i: name for name, idx in GROUPS.items() for i in idx}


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


# --------------------------------------------------------------------------- atoms


@dataclass(frozen=True)
class _Sites:
    """Where candidate vectors may sit: a landmark plus an offset (canonical frame, IOD).

    The 68 landmarks (offset 0) and, for the dense fit, the points of a grid over the face
    anchored at their nearest landmark. ``twin`` is the site's left-right mirror (-1: on
    the midline); ``left`` marks the member of a pair that names it (canonical x < 0).
    """

    anchor: np.ndarray  # (S,) landmark index
    offset: np.ndarray  # (S, 2) from that landmark, canonical frame (IOD)
    twin: np.ndarray  # (S,) the mirror site or -1
    left: np.ndarray  # (S,) bool

    @classmethod
    def landmarks(cls) -> _Sites:
        """The 68 landmarks, paired by ``MIRROR_INDEX``."""
        index = np.arange(N_LANDMARKS)
        twin = np.array([MIRROR_INDEX[i] if MIRROR_INDEX[i] != i else -1 for i in index])
        left = (twin >= 0) & (CANONICAL_SHAPE[:, 0] < 0)
        return cls(index, np.zeros((N_LANDMARKS, 2)), twin, left)

    @classmethod
    def with_grid(cls, q: np.ndarray, spacing: float, margin: float) -> _Sites:
        """The landmarks plus a grid ``spacing`` apart (symmetric about x = 0) over the face.

        Grid points within ``margin`` of the canonical landmarks' ``q`` convex hull, whose
        mirror point is too, each anchored at its nearest landmark.
        """
        from elasticgl.face.flow import inside_region

        base = cls.landmarks()
        m = int(np.ceil(np.max(np.abs(q[:, 0])) / spacing)) + 1
        xs = spacing * np.arange(-m, m + 1)
        ys = spacing * np.arange(np.floor(q[:, 1].min() / spacing) - 1, q[:, 1].max() / spacing + 2)
        grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
        keep = inside_region(grid, q, margin) & inside_region(grid * (-1.0, 1.0), q, margin)
        grid = grid[keep]
        nearest = np.argmin(np.sum((grid[:, None, :] - q[None, :, :]) ** 2, axis=-1), axis=1)
        key = {(round(x / spacing), round(y / spacing)): k for k, (x, y) in enumerate(grid)}
        twin = np.array(
            [
                key.get((-round(x / spacing), round(y / spacing)), -1) if round(x / spacing) else -1
                for x, y in grid
            ]
        )
        twin = np.where(twin >= 0, twin + N_LANDMARKS, -1)
        return cls(
            np.concatenate([base.anchor, nearest]),
            np.vstack([base.offset, grid - q[nearest]]),
            np.concatenate([base.twin, twin]),
            np.concatenate([base.left, (twin >= 0) & (grid[:, 0] < 0)]),
        )

    def __len__(self) -> int:
        return len(self.anchor)

    def position(self, q: np.ndarray) -> np.ndarray:
        """(S, 2) the sites on the canonical landmarks ``q``."""
        return q[self.anchor] + self.offset

    def twin_position(self, q: np.ndarray) -> np.ndarray:
        """(S, 2) where a mirrored vector's twin goes: the mirrored anchor and offset."""
        mirror = np.array(MIRROR_INDEX)[self.anchor]
        return q[mirror] + self.offset * (-1.0, 1.0)


@dataclass(frozen=True)
class _Atoms:
    """The candidate vectors: a site, its twin site (-1: none) and a sigma (IOD)."""

    site: np.ndarray
    twin: np.ndarray
    sigma: np.ndarray
    cost: np.ndarray  # placed vectors: 1, or 2 for a mirrored atom (also the ridge weight)
    bias: np.ndarray  # selection bonus: 1, or 1 / MIRROR_PREFERENCE for a mirrored atom
    conflicts: np.ndarray  # (C, C) bool: atoms that share a site and a sigma
    sites: _Sites
    p1: np.ndarray  # (C, 2) the vector's point, canonical frame
    p2: np.ndarray  # (C, 2) its mirrored twin's point (the site's for single atoms)

    @classmethod
    def make(cls, sigmas: Sequence[float], sites: _Sites, q: np.ndarray) -> _Atoms:
        site, twin, sig = [], [], []
        pairs = [(int(i), int(sites.twin[i])) for i in np.nonzero(sites.left)[0]]
        n_sites = len(sites)
        for s in sigmas:
            for i in range(n_sites):
                site.append(i)
                twin.append(-1)
                sig.append(s)
            for i, j in pairs:
                site.append(i)
                twin.append(j)
                sig.append(s)
        site_a, twin_a, sig_a = np.array(site), np.array(twin), np.array(sig, dtype=np.float64)
        paired = twin_a >= 0
        cost = np.where(paired, 2.0, 1.0)
        bias = np.where(paired, 1.0 / MIRROR_PREFERENCE, 1.0)
        uses = np.zeros((len(site_a), n_sites), dtype=bool)
        uses[np.arange(len(site_a)), site_a] = True
        uses[np.nonzero(paired)[0], twin_a[paired]] = True
        same_sigma = sig_a[:, None] == sig_a[None, :]
        conflicts = same_sigma & ((uses.astype(np.float32) @ uses.T.astype(np.float32)) > 0)
        p1 = sites.position(q)[site_a]
        p2 = np.where(paired[:, None], sites.twin_position(q)[site_a], p1)
        return cls(site_a, twin_a, sig_a, cost, bias, conflicts, sites, p1, p2)

    def __len__(self) -> int:
        return len(self.site)

    def pair_atom(self, site: int, sigma: float) -> int:
        """The index of the mirrored atom at ``site`` (canonical x < 0) with ``sigma``."""
        hits = np.nonzero((self.site == site) & (self.twin >= 0) & (self.sigma == sigma))[0]
        return int(hits[0])

    def columns(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The design matrices ``(gx, gy)`` of shape (N, C) at canonical ``points`` (N, 2)."""
        with np.errstate(under="ignore"):
            d1 = np.sum((points[:, None, :] - self.p1[None, :, :]) ** 2, axis=-1)
            g_site = np.exp(-d1 / (2.0 * self.sigma**2))
            d2 = np.sum((points[:, None, :] - self.p2[None, :, :]) ** 2, axis=-1)
            g_twin = np.exp(-d2 / (2.0 * self.sigma**2)) * (self.twin >= 0)
        return g_site - g_twin, g_site + g_twin


# --------------------------------------------------------------------------- the solver


@dataclass
class _Path:
    """One greedy run: atoms in order, placed-vector count and residuals after each step."""

    chosen: list[int]
    spent: list[float]  # placed vectors after step k (index 0: before any step)
    held_sse: list[float]  # held-out squared error after step k (index 0: no warp)


class _Pursuit:
    """Least squares on a growing set of atoms, from Gram matrices (ridge included).

    ``kx = gx^T gx`` and ``ax = gx^T mx`` (likewise y) over the training landmarks,
    ``tt = |m|^2``. The ridge problem is least squares on the design augmented with
    ``sqrt(lambda c_k)`` rows, whose Gram matrix is ``K + lambda diag(c)``. Per component
    the pursuit keeps the inner products ``B`` of an orthonormal basis of the chosen columns
    with every column (Gram-Schmidt on inner products only), so the gain of each candidate
    (its projected squared correlation with the residual over its projected squared norm:
    the order-recursive matching pursuit criterion) costs O(C) per basis vector. Arrays
    carry the x and y components on their first axis.
    """

    def __init__(
        self,
        kx: np.ndarray,
        ky: np.ndarray,
        ax: np.ndarray,
        ay: np.ndarray,
        tt: float,
        atoms: _Atoms,
        lam: float,
        capacity: int,
    ) -> None:
        self.atoms = atoms
        self.pen = lam * atoms.cost
        self.kmat = np.stack([kx, ky])
        self.a0 = np.stack([ax, ay]).astype(np.float64)
        self.diag = np.stack([np.diag(kx), np.diag(ky)]) + self.pen
        self.tt = float(tt)
        n = len(atoms)
        self.basis = np.zeros((2, capacity, n))
        self.z = np.zeros((2, capacity))
        self.held: tuple[np.ndarray, np.ndarray] | None = None
        self.chosen: list[int] = []
        self.truncate(0)

    def hold_out(
        self, gx_h: np.ndarray, gy_h: np.ndarray, mx_h: np.ndarray, my_h: np.ndarray
    ) -> None:
        """Track the prediction at held-out landmarks with design rows ``gx_h``, ``gy_h``.

        The basis vectors ``q_k = A_S R^-1 e_k`` extend to the held-out rows by the same
        recursion as on the training rows, so the prediction ``sum_k z_k q_k`` costs
        O(held x k) per step and no coefficients are solved.
        """
        self.held = (np.stack([gx_h, gy_h]), np.stack([mx_h, my_h]))
        self.qh = np.zeros((2, gx_h.shape[0], self.basis.shape[1]))
        chosen = self.chosen
        self.truncate(0)
        self.reset(chosen)

    def truncate(self, k: int) -> None:
        """Keep only the first ``k`` chosen atoms (their basis is unchanged)."""
        basis, z = self.basis[:, :k], self.z[:, :k]
        self.chosen = self.chosen[:k]
        self.proj2 = np.einsum("dkn,dkn->dn", basis, basis)
        self.corr = self.a0 - np.einsum("dkn,dk->dn", basis, z)
        self.objective = self.tt - float(np.sum(z * z))  # data SSE + lambda sum c |w|^2
        self.alive = ~np.any(self.atoms.conflicts[self.chosen], axis=0)
        self.spent = float(np.sum(self.atoms.cost[self.chosen]))
        if self.held is not None:
            self.pred = np.einsum("dhk,dk->dh", self.qh[:, :, :k], z)

    def reset(self, chosen: Sequence[int] = ()) -> None:
        """Make ``chosen`` (in order) the chosen atoms, reusing the common prefix."""
        chosen = list(chosen)
        k = 0
        while k < min(len(chosen), len(self.chosen)) and chosen[k] == self.chosen[k]:
            k += 1
        if k < len(self.chosen):
            self.truncate(k)
        for c in chosen[k:]:
            self.add(c)

    def gains(self) -> np.ndarray:
        """How much adding each atom would lower the ridge objective (0: chosen/useless)."""
        rest = self.diag - self.proj2
        good = rest > 1e-12 * self.diag
        return np.sum(np.where(good, self.corr**2 / np.where(good, rest, 1.0), 0.0), axis=0)

    def add(self, c: int) -> None:
        """Add atom ``c`` to the chosen set."""
        k = len(self.chosen)
        norm = np.sqrt(np.maximum(self.diag[:, c] - self.proj2[:, c], 1e-300))
        row = self.kmat[:, c].copy()
        row[:, c] += self.pen[c]
        if k:
            row -= np.einsum("dk,dkn->dn", self.basis[:, :k, c], self.basis[:, :k])
        row /= norm[:, None]
        self.basis[:, k] = row
        zk = self.corr[:, c] / norm
        self.z[:, k] = zk
        self.corr -= row * zk[:, None]
        self.proj2 += row * row
        self.objective -= float(zk @ zk)
        if self.held is not None:
            g_h = self.held[0][:, :, c]
            if k:
                g_h = g_h - np.einsum("dhk,dk->dh", self.qh[:, :, :k], self.basis[:, :k, c])
            self.qh[:, :, k] = g_h / norm[:, None]
            self.pred += zk[:, None] * self.qh[:, :, k]
        self.chosen.append(c)
        self.alive &= ~self.atoms.conflicts[c]
        self.spent += float(self.atoms.cost[c])

    def coefficients(self) -> np.ndarray:
        """(k, 2) ridge coefficients ``w`` of the chosen atoms."""
        k = len(self.chosen)
        out = np.zeros((k, 2))
        for d in range(2):
            out[:, d] = _coefficients(self.basis[d, :k][:, self.chosen], self.z[d, :k])
        return out

    def data_sse(self) -> float:
        """The squared landmark residual of the current fit (the ridge term left out)."""
        if not self.chosen:
            return self.tt
        w = self.coefficients()
        return float(self.objective - np.sum(self.pen[self.chosen] * np.sum(w * w, axis=1)))

    def held_sse(self) -> float:
        """The squared error at the held-out landmarks (see :meth:`hold_out`)."""
        assert self.held is not None
        e = self.held[1] - self.pred
        return float(np.sum(e * e))

    def best(self, budget: float) -> tuple[int, float]:
        """The atom the greedy step takes (gain per placed vector, mirror bias) and its gain."""
        ok = self.alive & (self.atoms.cost <= budget - self.spent + 1e-9)
        if not ok.any():
            return -1, 0.0
        gain = self.gains()
        score = np.where(ok, gain / self.atoms.cost * self.atoms.bias, -1.0)
        c = int(np.argmax(score))
        if not gain[c] > 1e-14 * max(self.tt, 1e-300):
            return -1, 0.0
        return c, float(gain[c])


def _ormp(
    kx: np.ndarray,
    ky: np.ndarray,
    ax: np.ndarray,
    ay: np.ndarray,
    tt: float,
    atoms: _Atoms,
    lam: float,
    budget: float,
    *,
    held: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> _Path:
    """Greedy forward selection up to ``budget`` placed vectors or :data:`RESIDUAL_FLOOR`.

    ``held = (gx_h, gy_h, mx_h, my_h)`` records the held-out squared error after each step.
    """
    steps = int(min(budget, len(atoms)))
    pursuit = _Pursuit(kx, ky, ax, ay, tt, atoms, lam, max(steps, 1))
    path = _Path([], [0.0], [])
    if held is not None:
        pursuit.hold_out(*held)
        path.held_sse.append(pursuit.held_sse())
    # the ridge objective bounds the landmark residual from above: stopping on it is safe
    floor_sse = RESIDUAL_FLOOR**2 * N_LANDMARKS
    for _ in range(steps):
        if pursuit.objective <= floor_sse:
            break
        c, _gain = pursuit.best(budget)
        if c < 0:
            break
        pursuit.add(c)
        path.chosen.append(c)
        path.spent.append(pursuit.spent)
        if held is not None:
            path.held_sse.append(pursuit.held_sse())
    return path


def _forward(pursuit: _Pursuit, budget: float, floor: float) -> list[int]:
    """Add greedy choices to the pursuit's atoms until the budget or the floor is reached."""
    while pursuit.data_sse() > floor:
        c, _gain = pursuit.best(budget)
        if c < 0:
            break
        pursuit.add(c)
    return list(pursuit.chosen)


def _search(
    kx: np.ndarray,
    ky: np.ndarray,
    ax: np.ndarray,
    ay: np.ndarray,
    tt: float,
    atoms: _Atoms,
    lam: float,
    budget: int,
) -> list[int]:
    """The final selection: greedy from :data:`STARTS` first atoms, swaps, then pruning.

    Each start forces one of the best-scoring first atoms and continues greedily; the
    :data:`REFINED` best runs then get :data:`SWAP_PASSES` passes of :func:`_swap` and drop
    atoms while the residual stays under :data:`RESIDUAL_FLOOR`. The run that reaches the
    floor with the fewest vectors wins, else the one with the lowest ridge objective.
    """
    floor = RESIDUAL_FLOOR**2 * N_LANDMARKS
    pursuit = _Pursuit(kx, ky, ax, ay, tt, atoms, lam, max(int(min(budget, len(atoms))), 1))
    if tt <= floor or budget <= 0:
        return []
    ok = atoms.cost <= budget
    score = np.where(ok, pursuit.gains() / atoms.cost * atoms.bias, -1.0)
    firsts = [int(c) for c in np.argsort(-score)[:STARTS] if score[c] > 0]
    runs = []
    for first in firsts:
        pursuit.reset([first])
        chosen = _forward(pursuit, budget, floor)
        runs.append((_rank(pursuit, floor), chosen))
    runs.sort(key=lambda run: run[0])
    best: tuple[tuple[bool, float, float], list[int]] | None = None
    for _key, chosen in runs[:REFINED]:
        chosen = _swap(pursuit, chosen, budget, SWAP_PASSES)
        chosen = _prune(pursuit, chosen, floor)
        pursuit.reset(chosen)
        key = _rank(pursuit, floor)
        if best is None or key < best[0]:
            best = (key, chosen)
    if best is None:
        return []
    chosen = _merge_mirrors(pursuit, best[1])
    # a canonical order (by landmark, then sigma) so that equal sets give equal presets
    return sorted(chosen, key=lambda c: (atoms.site[c], atoms.sigma[c], atoms.twin[c]))


def _merge_mirrors(pursuit: _Pursuit, chosen: list[int]) -> list[int]:
    """Tie single vectors at twin landmarks into mirrored ones where they mirror already.

    Two chosen single atoms with the same sigma at landmarks ``i`` and ``MIRROR_INDEX[i]``
    whose coefficients mirror each other within :data:`MIRROR_TOLERANCE`
    (``|w_i - (-w_j.x, w_j.y)| <= tol * max(|w_i|, |w_j|)``) are replaced by the mirrored
    atom when the refit's landmark RMS stays within :data:`MIRROR_COST`.
    """
    atoms = pursuit.atoms
    if not chosen:
        return chosen
    pursuit.reset(chosen)
    base = math.sqrt(max(pursuit.data_sse(), 0.0) / N_LANDMARKS)
    w = {c: wk for c, wk in zip(chosen, pursuit.coefficients(), strict=True)}
    candidates = []
    for a in chosen:
        for b in chosen:
            i, j = int(atoms.site[a]), int(atoms.site[b])
            if not (
                atoms.twin[a] < 0
                and atoms.twin[b] < 0
                and atoms.sites.twin[i] == j
                and atoms.sites.left[i]
                and atoms.sigma[a] == atoms.sigma[b]
            ):
                continue
            wa, wb = w[a], w[b] * np.array([-1.0, 1.0])
            size = max(float(np.hypot(*wa)), float(np.hypot(*wb)), 1e-300)
            mismatch = float(np.hypot(*(wa - wb))) / size
            if mismatch <= MIRROR_TOLERANCE:
                pair = atoms.pair_atom(i, float(atoms.sigma[a]))
                candidates.append((mismatch, a, b, pair))
    for _mismatch, a, b, pair in sorted(candidates):
        if a not in chosen or b not in chosen:
            continue
        trial = [c for c in chosen if c not in (a, b)] + [pair]
        pursuit.reset(trial)
        rms = math.sqrt(max(pursuit.data_sse(), 0.0) / N_LANDMARKS)
        if rms <= MIRROR_COST * base + RESIDUAL_FLOOR:
            chosen = trial
    pursuit.reset(chosen)
    return chosen


def _rank(pursuit: _Pursuit, floor: float) -> tuple[bool, float, float]:
    """Sort key of a selection: under the floor first, then fewer vectors, then lower objective."""
    reached = pursuit.data_sse() <= floor
    return (not reached, pursuit.spent if reached else 0.0, pursuit.objective)


def _prune(pursuit: _Pursuit, chosen: list[int], floor: float) -> list[int]:
    """Drop atoms, least useful first, while the landmark residual stays <= ``floor``."""
    while chosen:
        trials = []
        for pos in reversed(range(len(chosen))):
            rest = chosen[:pos] + chosen[pos + 1 :]
            pursuit.reset(rest)
            trials.append((pursuit.data_sse(), rest))
        sse, rest = min(trials, key=lambda t: t[0])
        if sse > floor:
            break
        chosen = rest
    return chosen


def _swap(pursuit: _Pursuit, chosen: list[int], budget: float, passes: int) -> list[int]:
    """Exchange single atoms while that lowers the ridge objective (a local search).

    Greedy selection from a coherent dictionary (neighbouring landmarks, nested sigmas)
    often takes a wide atom first and patches it later; trying, for each chosen atom, the
    best replacement given all the others recovers sparse solutions the forward pass
    misses. Each pass drops one atom at a time (from the last) and takes the greedy choice.
    """
    pursuit.reset(chosen)
    current = pursuit.objective
    for _ in range(passes):
        improved = False
        for pos in reversed(range(len(chosen))):  # from the end: the prefix is reused
            rest = chosen[:pos] + chosen[pos + 1 :]
            pursuit.reset(rest)
            c, _gain = pursuit.best(budget)
            if c < 0 or c == chosen[pos]:
                continue
            pursuit.add(c)
            if pursuit.objective < current * (1.0 - 1e-9):
                chosen = [*rest[:pos], c, *rest[pos:]]
                current = pursuit.objective
                improved = True
        if not improved:
            break
    pursuit.reset(chosen)
    return chosen


def _coefficients(r: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Solve the upper-triangular ``r w = z`` (the chosen columns are ``Q r``)."""
    return np.linalg.solve(r, z) if len(z) else np.zeros(0)


def _ridge(
    gx: np.ndarray,
    gy: np.ndarray,
    mx: np.ndarray,
    my: np.ndarray,
    chosen: Sequence[int],
    penalty: np.ndarray,
) -> np.ndarray:
    """The ridge coefficients ``(K, 2)`` of the chosen atoms, with per-atom ``penalty``."""
    out = np.zeros((len(chosen), 2))
    if not chosen:
        return out
    for d, (g, m) in enumerate(((gx, mx), (gy, my))):
        a = g[:, chosen]
        out[:, d] = np.linalg.solve(a.T @ a + np.diag(penalty), a.T @ m)
    return out


def _gram(g: np.ndarray) -> np.ndarray:
    """``g^T g`` without BLAS threads.

    The fit does a few dozen small products, then thousands of small NumPy steps; a
    multi-threaded BLAS leaves its threads spinning after each product, and on a busy
    machine they take the cores the steps need (3-4 times slower on 2 cores). A plain
    einsum is slower per product but keeps the whole fit on one core. The dense fit's
    products (a thousand flow samples, thousands of candidates) are large enough for BLAS.
    """
    if g.shape[0] > N_LANDMARKS:
        return g.T @ g
    return np.einsum("ij,ik->jk", g, g)


def _cv_curves(
    gx: np.ndarray,
    gy: np.ndarray,
    mx: np.ndarray,
    my: np.ndarray,
    atoms: _Atoms,
    lams: Sequence[float],
    budget: int,
) -> np.ndarray:
    """Held-out RMS (IOD) for each lambda and each placed-vector count 0..budget."""
    out = np.zeros((len(lams), budget + 1))
    index = np.arange(len(mx))
    kx_all, ky_all = _gram(gx), _gram(gy)
    for f in range(CV_FOLDS):
        train, test = index % CV_FOLDS != f, index % CV_FOLDS == f
        gxt, gyt = gx[train], gy[train]
        # the training Gram is the full one less the held-out rows' (they are few)
        kx = kx_all - _gram(gx[test])
        ky = ky_all - _gram(gy[test])
        ax, ay = gxt.T @ mx[train], gyt.T @ my[train]
        tt = float(mx[train] @ mx[train] + my[train] @ my[train])
        held = (gx[test], gy[test], mx[test], my[test])
        for j, lam in enumerate(lams):
            path = _ormp(kx, ky, ax, ay, tt, atoms, lam, budget, held=held)
            spent = np.array(path.spent)
            sse = np.array(path.held_sse)
            # the error with at most n placed vectors: the last step that fits in n
            last = np.searchsorted(spent, np.arange(budget + 1), side="right") - 1
            out[j] += sse[last]
    return np.sqrt(out / N_LANDMARKS)


# --------------------------------------------------------------------------- folds


def _canonical_controls(
    atoms: _Atoms, chosen: Sequence[int], w: np.ndarray, q: np.ndarray
) -> tuple[list[ControlVector], list[int]]:
    """Control vectors in the canonical frame (IOD) and the atom each came from."""
    controls, owner = [], []
    for k, (c, (wx, wy)) in enumerate(zip(chosen, w, strict=True)):
        d0 = math.hypot(wx, wy)
        if d0 <= 0:
            continue
        s = float(atoms.sigma[c])
        x, y = atoms.p1[c]
        controls.append(ControlVector(x, y, s, d0, toward=(x + wx, y + wy)))
        owner.append(k)
        if atoms.twin[c] >= 0:
            x, y = atoms.p2[c]
            controls.append(ControlVector(x, y, s, d0, toward=(x - wx, y + wy)))
            owner.append(k)
    return controls, owner


def _check_grid(q: np.ndarray, sigmas: Sequence[float]) -> np.ndarray:
    """Points around the face, in the canonical frame, spaced 0.4 of the smallest sigma."""
    lo = q.min(axis=0) - 2.0 * max(sigmas)
    hi = q.max(axis=0) + 2.0 * max(sigmas)
    step = min(sigmas) / 2.5
    xs = np.arange(lo[0], hi[0] + step, step)
    ys = np.arange(lo[1], hi[1] + step, step)
    return np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)


def _min_det(controls: Sequence[ControlVector], grid: np.ndarray) -> tuple[float, np.ndarray]:
    from elasticgl.core.reference import jacobian

    if not controls:
        return 1.0, grid[0]
    jac = jacobian(grid, controls)
    det = (1 + jac[:, 0, 0]) * (1 + jac[:, 1, 1]) - jac[:, 0, 1] * jac[:, 1, 0]
    k = int(np.argmin(det))
    return float(det[k]), grid[k]


def _make_fold_free(
    atoms: _Atoms,
    chosen: list[int],
    gx: np.ndarray,
    gy: np.ndarray,
    mx: np.ndarray,
    my: np.ndarray,
    q: np.ndarray,
    lam: float,
) -> tuple[np.ndarray, float, list[str]]:
    """Ridge coefficients for ``chosen`` that keep the warp's determinant >= the bound."""
    from elasticgl.core.reference import jacobian

    penalty = lam * atoms.cost[chosen]
    w = _ridge(gx, gy, mx, my, chosen, penalty)
    if not chosen:
        return w, 1.0, []
    grid = _check_grid(q, atoms.sigma[chosen].tolist())
    notes: list[str] = []
    controls, owner = _canonical_controls(atoms, chosen, w, q)
    det, where = _min_det(controls, grid)
    raised: set[int] = set()
    rounds = 0
    while det < MIN_JACOBIAN_DET and rounds < MAX_SHRINK_ROUNDS:
        rounds += 1
        strength = np.zeros(len(chosen))
        for c, k in zip(controls, owner, strict=True):
            strength[k] += np.linalg.norm(jacobian(where[None], [c])[0], ord=2)
        culprits = np.nonzero(strength >= 0.25 * strength.max())[0]
        raised.update(int(k) for k in culprits)
        penalty[culprits] = np.maximum(penalty[culprits], 1e-3) * 4.0
        w = _ridge(gx, gy, mx, my, chosen, penalty)
        controls, owner = _canonical_controls(atoms, chosen, w, q)
        det, where = _min_det(controls, grid)
    if raised:
        notes.append(
            f"fold check: raised the ridge weight of {len(raised)} vector(s) in {rounds} "
            f"round(s) to keep det(I + grad d) >= {MIN_JACOBIAN_DET}"
        )
    if det < MIN_JACOBIAN_DET:
        lo, hi = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            trial, _own = _canonical_controls(atoms, chosen, w * mid, q)
            if _min_det(trial, grid)[0] >= MIN_JACOBIAN_DET:
                lo = mid
            else:
                hi = mid
        w = w * lo
        controls, _own = _canonical_controls(atoms, chosen, w, q)
        det, _where = _min_det(controls, grid)
        notes.append(
            f"fold check: scaled every strength by {lo:.3f} to keep det >= {MIN_JACOBIAN_DET}"
        )
    return w, det, notes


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
    iod_px = _iod(neutral)
    if not iod_px > 0:
        raise UserError("neutral landmarks: the two eyes coincide (interocular distance 0)")

    # Gaussians far from their centre underflow to 0, which is their exact value here.
    with np.errstate(under="ignore"):
        if aligned:
            head_motion = identity_motion()
        elif head_motion is None:
            head_motion = estimate_head_motion(neutral, expressive)
        head = head_motion.similarity
        target = head.apply(expressive)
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
        root = np.sqrt(_row_weights(samples))
        mx, my = motion[:, 0] * root, motion[:, 1] * root

        atoms = _Atoms.make(sigmas, sites, q)
        gx, gy = atoms.columns(points)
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
        w, min_det, notes = _make_fold_free(atoms, chosen, gx, gy, mx, my, q, lam)
        if joint:
            head_motion = _with_correction(head_motion, raw, nuisance, chosen, w, frame)
            target = head_motion.apply(expressive)
            assert samples is not None  # a joint fit is a dense fit
            samples = _corrected(samples, head_motion)
        if moving and budget_given is None and budget == 0:
            notes.insert(
                0,
                "cross-validation found no vector count that predicts held-out landmarks "
                "better than no warp (the motion is not smooth); give --vectors N to fit anyway",
            )

        pvectors = []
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
            pvectors.append(
                PresetVector(
                    anchor=Anchor.of(i),
                    sigma=float(atoms.sigma[c]),
                    d0=float(d0),
                    offset=offset,
                    angle=float(math.degrees(math.atan2(-wy, wx))),
                    mirror=bool(pair),
                    label=label,
                )
            )
        if description is None:
            description = f"fitted from an example pair by elasticgl fit ({len(pvectors)} vectors)"
        preset = Preset(name=name, description=description, vectors=tuple(pvectors))
        placed = preset.place(neutral, use_detail=False)
        fitted = neutral.copy()
        sample_fit = None
        if samples is not None:
            sample_fit = np.zeros_like(samples.points)
        if placed.controls:
            from elasticgl.core.reference import displacement

            fitted = neutral + displacement(neutral, placed.controls)
            if samples is not None:
                sample_fit = displacement(samples.points, placed.controls)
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
        )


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
    """The flow samples with the joint fit's head-motion correction removed."""
    moved = head.apply(head.similarity.inverse().apply(samples.points + samples.motion))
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
        aligned_image = _warp_affine(expressive_image, head.similarity, (shape[1], shape[0]))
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


# --------------------------------------------------------------------------- report

#: Colours of the report's marks.
_NEUTRAL_COLOUR = (255, 255, 255)
_TARGET_COLOUR = (255, 60, 90)
_FIT_COLOUR = (40, 220, 255)


def _font(size: int) -> Any:
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: the bitmap font only
        return ImageFont.load_default()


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


def _crop_box(result: FitResult, shape: tuple[int, int]) -> tuple[int, int, int, int]:
    pts = np.vstack([result.neutral, result.target, result.fitted])
    margin = 0.35 * result.iod_px
    height, width = shape
    x0 = max(0, math.floor(pts[:, 0].min() - margin))
    y0 = max(0, math.floor(pts[:, 1].min() - margin))
    x1 = min(width, math.ceil(pts[:, 0].max() + margin))
    y1 = min(height, math.ceil(pts[:, 1].max() + margin))
    return x0, y0, max(x1, x0 + 1), max(y1, y0 + 1)


def draw_report(
    result: FitResult,
    neutral_image: np.ndarray,
    expressive_image: np.ndarray,
    warped: np.ndarray,
    *,
    title: str = "elasticgl fit",
    panel_height: int = 520,
    exaggerate: float | None = None,
) -> np.ndarray:
    """The fit report: residuals and choices as text over four (six) panels of the face.

    1. The neutral photo with the neutral landmarks (white), the expressive landmarks
       mapped onto it by the head motion (red) and the fitted motion (cyan arrows from
       each neutral landmark); motions are drawn ``exaggerate`` times their length
       (default: so the largest is about 0.3 IOD, at least x1).
    2. The fitted control vectors on the neutral photo (:func:`elasticgl.io.overlay.draw_controls`).
    3. The neutral photo warped by the fitted preset (``warped``, rendered by the caller
       with :class:`elasticgl.Renderer`).
    4. The expressive photo, aligned to the neutral one by the head motion.
    5. (A dense fit.) The optical flow used: arrows on the samples (a subset), drawn
       ``exaggerate`` times their length, green to red by falling confidence; samples
       that failed the forward-backward check as grey dots.
    6. (A dense fit.) What the fit leaves: the flow minus the fitted warp at the samples,
       at the same scale.

    Parameters
    ----------
    result : the fit
    neutral_image, warped : uint8 (H, W, 3|4), the neutral photo and its warp
    expressive_image : uint8 (H', W', 3|4), the expressive photo (any size)
    title : the first line of text
    panel_height : height of each panel in pixels

    Returns
    -------
    uint8 (H_report, W_report, 3) RGB array.
    """
    from PIL import Image, ImageDraw

    shape = neutral_image.shape[:2]
    size = (shape[1], shape[0])
    head_matrix = result.head.matrix if result.head is not None else result.head_motion
    aligned = _warp_affine(expressive_image, head_matrix, size)
    x0, y0, x1, y1 = _crop_box(result, shape)
    scale = panel_height / (y1 - y0)
    panel_w = max(1, round((x1 - x0) * scale))

    def panel(image: np.ndarray) -> Image.Image:
        crop = Image.fromarray(np.ascontiguousarray(image[y0:y1, x0:x1, :3]))
        return crop.resize((panel_w, panel_height), Image.Resampling.LANCZOS)

    def at(p: np.ndarray) -> tuple[float, float]:
        # elasticgl puts pixel centres at +0.5, Pillow at integers
        return ((p[0] - x0) * scale - 0.5, (p[1] - y0) * scale - 0.5)

    target_motion = result.target - result.neutral
    fitted_motion = result.fitted - result.neutral
    longest = float(np.max(np.hypot(*target_motion.T))) if len(target_motion) else 0.0
    if exaggerate is None:
        exaggerate = max(1.0, round(0.3 * result.iod_px / longest)) if longest > 0 else 1.0

    marks = panel(neutral_image)
    marks = Image.blend(marks, Image.new("RGB", marks.size, (0, 0, 0)), 0.35)
    draw = ImageDraw.Draw(marks, "RGBA")
    dot = max(2.0, panel_height / 220.0)
    line = max(1, round(panel_height / 260.0))
    for n, t, f in zip(result.neutral, target_motion, fitted_motion, strict=True):
        start = at(n)
        tip = at(n + exaggerate * f)
        goal = at(n + exaggerate * t)
        draw.line([start, tip], fill=(*_FIT_COLOUR, 255), width=line + 1)
        _arrow_head(draw, start, tip, size=3.5 * dot, fill=(*_FIT_COLOUR, 255))
        draw.ellipse(
            [goal[0] - dot, goal[1] - dot, goal[0] + dot, goal[1] + dot],
            fill=(*_TARGET_COLOUR, 255),
        )
        draw.ellipse(
            [start[0] - dot, start[1] - dot, start[0] + dot, start[1] + dot],
            fill=(*_NEUTRAL_COLOUR, 255),
            outline=(0, 0, 0, 255),
        )

    from elasticgl.io.overlay import draw_controls

    zoom = max(1, math.ceil(scale))
    drawn = draw_controls(neutral_image, result.controls, scale=zoom)
    vectors = Image.fromarray(drawn[y0 * zoom : y1 * zoom, x0 * zoom : x1 * zoom])
    vectors = vectors.resize((panel_w, panel_height), Image.Resampling.LANCZOS)

    font_size = max(12, round(panel_height / 30))
    small = _font(font_size)
    big = _font(round(font_size * 1.3))
    gap = max(6, font_size // 2)
    line_h = round(font_size * 1.45)
    mirrored = sum(1 for v in result.preset.vectors if v.mirror)
    white, grey, yellow = (255, 255, 255), (215, 215, 215), (255, 235, 150)
    lines = [
        (
            f"landmark residual RMS:  before (no warp) {result.rms_before_px:.2f} px "
            f"= {result.rms_before_pct:.2f}% IOD;  after the fit {result.rms_after_px:.2f} px "
            f"= {result.rms_after_pct:.2f}% IOD",
            yellow,
        ),
        (
            f"{result.vector_count} control vectors ({len(result.preset.vectors)} in the preset, "
            f"{mirrored} mirrored); lambda {result.lam:g}; "
            f"held-out RMS {_pct(result.cv_rms)}",
            grey,
        ),
        (
            f"fold check: min Jacobian det {result.min_det:.2f} (folds at <= 0);  "
            f"IOD {result.iod_px:.1f} px",
            grey,
        ),
        (
            "head motion removed: "
            + (result.head.describe() if result.head else _describe(result.head_motion)),
            grey,
        ),
    ]
    if result.samples is not None:
        lines.insert(
            1,
            (
                f"dense residual (mean flow end-point error over the face, "
                f"{int(result.samples.used.sum())} samples):  before (no warp) "
                f"{result.dense_before_pct:.2f}% IOD;  after the fit "
                f"{result.dense_after_pct:.2f}% IOD",
                yellow,
            ),
        )
    else:
        lines.insert(1, ("dense residual: n/a (landmarks only)", grey))
    grid = [
        (
            marks,
            [
                (f"motion x{exaggerate:g}:  ", white),
                ("neutral  ", _NEUTRAL_COLOUR),
                ("expressive (aligned)  ", _TARGET_COLOUR),
                ("fitted", _FIT_COLOUR),
            ],
        ),
        (vectors, [("fitted vectors: point, direction (d0), sigma circle", white)]),
        (panel(warped), [("neutral warped by the fit", white)]),
        (panel(aligned), [("expressive photo (head motion removed)", white)]),
    ]
    if result.samples is not None and result.sample_fit is not None:
        samples = result.samples
        for name, motion in (
            ("optical flow used", samples.motion),
            ("flow minus the fitted warp", samples.motion - result.sample_fit),
        ):
            image = panel(neutral_image)
            image = Image.blend(image, Image.new("RGB", image.size, (0, 0, 0)), 0.45)
            _draw_samples(image, samples, motion, at, exaggerate, line, dot)
            grid.append((image, [(f"{name} x{exaggerate:g}", white)]))
    width = 2 * panel_w + 3 * gap
    measure = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    lines = [
        (part, colour)
        for text, colour in lines
        for part in _wrap(text, lambda t: measure.textlength(t, font=small), width - 2 * gap)
    ]
    text_h = gap + round(line_h * 1.3) + len(lines) * line_h + gap
    cell_h = panel_height + line_h + gap
    height = text_h + math.ceil(len(grid) / 2) * cell_h
    canvas = Image.new("RGB", (width, height), (24, 24, 28))
    draw = ImageDraw.Draw(canvas)
    draw.text((gap, gap), title, fill=white, font=big)
    y = gap + round(line_h * 1.3)
    for text, colour in lines:
        draw.text((gap, y), text, fill=colour, font=small)
        y += line_h
    for k, (image, caption) in enumerate(grid):
        px = gap + (k % 2) * (panel_w + gap)
        py = text_h + (k // 2) * cell_h
        canvas.paste(image, (px, py))
        x = px
        for text, colour in caption:
            draw.text((x, py + panel_height + gap // 3), text, fill=colour, font=small)
            x += round(draw.textlength(text, font=small))
    return np.asarray(canvas, dtype=np.uint8).copy()


def _wrap(text: str, length: Any, width: float) -> list[str]:
    """``text`` split at ``"; "`` or ``" ("`` into lines no longer than ``width`` (if it can)."""
    out = []
    while length(text) > width:
        cuts = [i for i in range(len(text)) if text.startswith(("; ", " ("), i)]
        fits = [i for i in cuts if length(text[:i]) <= width and i > 0]
        if not fits:
            break
        cut = fits[-1]
        out.append(text[: cut + (1 if text[cut] == ";" else 0)])
        text = "    " + text[cut + 1 :].lstrip()
    return [*out, text]


def _draw_samples(
    image: Any,
    samples: FlowSamples,
    motion: np.ndarray,
    at: Any,
    exaggerate: float,
    line: int,
    dot: float,
) -> None:
    """Arrows of ``motion`` at every other flow sample, coloured by confidence."""
    from PIL import ImageDraw

    draw = ImageDraw.Draw(image, "RGBA")
    step = max(1.0, 2.0 * samples.spacing_px)
    keep = np.ones(len(samples), dtype=bool)
    cells = np.floor(samples.points / step).astype(int)
    _unique, first = np.unique(cells, axis=0, return_index=True)
    keep[:] = False
    keep[first] = True
    for p, m, c in zip(samples.points[keep], motion[keep], samples.confidence[keep], strict=True):
        start = at(p)
        if c <= 0:
            draw.ellipse(
                [
                    start[0] - 0.6 * dot,
                    start[1] - 0.6 * dot,
                    start[0] + 0.6 * dot,
                    start[1] + 0.6 * dot,
                ],
                fill=(150, 150, 150, 200),
            )
            continue
        colour = (round(255 * (1 - c)), round(80 + 175 * c), 60, 255)
        tip = at(p + exaggerate * m)
        draw.line([start, tip], fill=colour, width=line)
        _arrow_head(draw, start, tip, size=2.5 * dot, fill=colour)


def _arrow_head(
    draw: Any, start: tuple[float, float], tip: tuple[float, float], *, size: float, fill: Any
) -> None:
    dx, dy = tip[0] - start[0], tip[1] - start[1]
    length = math.hypot(dx, dy)
    if length < 1.5:
        return
    ux, uy = dx / length, dy / length
    size = min(size, 0.6 * length)
    back = (tip[0] - size * ux, tip[1] - size * uy)
    left = (back[0] - 0.5 * size * uy, back[1] + 0.5 * size * ux)
    right = (back[0] + 0.5 * size * uy, back[1] - 0.5 * size * ux)
    draw.polygon([tip, left, right], fill=fill)

"""The fit's solver: candidate atoms, greedy selection, ridge refits, cross-validation and
the fold-free bound (steps 3-6 of `elasticgl.face.fit`'s method; docs/method.md E4).

NumPy only; the tuning constants below are the fit's, re-exported by `elasticgl.face.fit`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from elasticgl.face.frame import CANONICAL_SHAPE
from elasticgl.face.landmark_schema import GROUPS, MIRROR_INDEX, N_LANDMARKS


#: Radii of the candidate vectors, in IOD (geometric, x1.5): from the lids' and lips' own
#: scale (0.08 IOD, about 6 px on an 80 px IOD) to whole-cheek and jaw motion (0.4 IOD).
#: A vector's sigma is also kept short of a still jaw line (:data:`REACH`).
SIGMA_SET: tuple[float, ...] = (0.08, 0.12, 0.18, 0.27, 0.405)
#: A candidate vector's sigma is at most its distance to the nearest still landmark of the
#: jaw line over this (it moves that landmark by at most exp(-REACH^2 / 2), 4%, of d0).
REACH = 2.5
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

#: An atom's side of the mouth seam (the two-sided fit): both, the upper face, the lower.
BOTH, UPPER, LOWER = 0, 1, 2
SIDE_NAMES = ("both", "upper", "lower")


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
    side: np.ndarray  # (C,) which side of the mouth seam it moves: BOTH, UPPER or LOWER

    @classmethod
    def make(
        cls,
        sigmas: Sequence[float],
        sites: _Sites,
        q: np.ndarray,
        *,
        allowed: np.ndarray | None = None,
        site_side: np.ndarray | None = None,
        reach: np.ndarray | None = None,
        mirrored: np.ndarray | None = None,
    ) -> _Atoms:
        """Every allowed site (``allowed`` (S,) bool, default all) at every sigma, single
        and mirrored; a site whose ``site_side`` (S,) is UPPER or LOWER also gets atoms that
        move that side of the mouth only (a two-sided fit), besides those moving both.
        ``reach`` (S,): the largest sigma each site may take (default: any). ``mirrored``
        (S,) int (:mod:`elasticgl.face.fit_symmetry`'s kinds): 1, a site gets mirrored atoms
        only (none without a twin); 0, single atoms only; -1 or default None: both kinds."""
        site, twin, sig, side = [], [], [], []
        n_sites = len(sites)
        ok = np.ones(n_sites, dtype=bool) if allowed is None else np.asarray(allowed, bool)
        own = np.zeros(n_sites, dtype=int) if site_side is None else np.asarray(site_side, int)
        singles = [int(i) for i in range(n_sites) if ok[i]]
        pairs = [
            (int(i), int(sites.twin[i]))
            for i in np.nonzero(sites.left)[0]
            if ok[i] and ok[sites.twin[i]]
        ]
        if mirrored is not None:  # 1: mirrored only, 0: single only, -1: either
            kind = np.asarray(mirrored, dtype=int)
            pairs = [(i, j) for i, j in pairs if kind[i] != 0 and kind[j] != 0]
            singles = [i for i in singles if kind[i] != 1]
        big = np.full(n_sites, np.inf) if reach is None else np.asarray(reach, float)
        for s in sigmas:
            for i in singles:
                if s > big[i]:
                    continue
                for code in {BOTH, int(own[i])}:
                    site.append(i)
                    twin.append(-1)
                    sig.append(s)
                    side.append(code)
            for i, j in pairs:
                if s > min(big[i], big[j]):
                    continue
                for code in {BOTH, int(own[i])} if own[i] == own[j] else {BOTH}:
                    site.append(i)
                    twin.append(j)
                    sig.append(s)
                    side.append(code)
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
        side_a = np.array(side, dtype=int)
        return cls(site_a, twin_a, sig_a, cost, bias, conflicts, sites, p1, p2, side_a)

    def __len__(self) -> int:
        return len(self.site)

    def pair_atom(self, site: int, sigma: float, side: int = 0) -> int:
        """The index of the mirrored atom at ``site`` (canonical x < 0) with ``sigma``."""
        hits = np.nonzero(
            (self.site == site) & (self.twin >= 0) & (self.sigma == sigma) & (self.side == side)
        )[0]
        return int(hits[0]) if len(hits) else -1

    def columns(
        self, points: np.ndarray, lower: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The design matrices ``(gx, gy)`` of shape (N, C) at canonical ``points`` (N, 2).

        ``lower`` (N,): each row's ``m_side`` of the two-sided field (elasticgl.core.mouth:
        the weight of the lower side's vectors on the sheet the row lies on); an UPPER atom's
        column is then multiplied by ``1 - m``, a LOWER one's by ``m``.
        """
        with np.errstate(under="ignore"):
            d1 = np.sum((points[:, None, :] - self.p1[None, :, :]) ** 2, axis=-1)
            g_site = np.exp(-d1 / (2.0 * self.sigma**2))
            d2 = np.sum((points[:, None, :] - self.p2[None, :, :]) ** 2, axis=-1)
            g_twin = np.exp(-d2 / (2.0 * self.sigma**2)) * (self.twin >= 0)
        gx, gy = g_site - g_twin, g_site + g_twin
        if lower is not None and np.any(self.side != BOTH):
            m = np.asarray(lower, dtype=np.float64)[:, None]
            factor = np.where(self.side == UPPER, 1.0 - m, np.where(self.side == LOWER, m, 1.0))
            gx, gy = gx * factor, gy * factor
        return gx, gy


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
                and atoms.side[a] == atoms.side[b]
            ):
                continue
            wa, wb = w[a], w[b] * np.array([-1.0, 1.0])
            size = max(float(np.hypot(*wa)), float(np.hypot(*wb)), 1e-300)
            mismatch = float(np.hypot(*(wa - wb))) / size
            if mismatch <= MIRROR_TOLERANCE:
                pair = atoms.pair_atom(i, float(atoms.sigma[a]), int(atoms.side[a]))
                if pair >= 0:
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

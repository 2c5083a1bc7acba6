"""The fit's fold-free bound (step 6 of `elasticgl.face.fit`'s method): the Jacobian
determinant of the fitted warp, one-sided or two-sided (the mouth's sheets), checked on a
canonical grid around the face, and the ridge raised until it stays above the bound.

NumPy only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from elasticgl.core.controls import ControlVector
from elasticgl.face.fit_solver import (
    BOTH,
    LOWER,
    MAX_SHRINK_ROUNDS,
    MIN_JACOBIAN_DET,
    UPPER,
    _Atoms,
    _ridge,
)

if TYPE_CHECKING:
    from elasticgl.core.mouth import MouthLayer


def _canonical_controls(
    atoms: _Atoms, chosen: Sequence[int], w: np.ndarray, q: np.ndarray
) -> tuple[list[ControlVector], list[int]]:
    """Control vectors in the canonical frame (IOD) and the chosen atom (position in
    ``chosen``) each came from."""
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


def _min_det(
    controls: Sequence[ControlVector],
    grid: np.ndarray,
    sides: Sequence[int] | None = None,
    mouth: MouthLayer | None = None,
) -> tuple[float, np.ndarray]:
    """The smallest ``det(I + grad d)`` on ``grid`` and where; with ``mouth`` (a layer
    whose seam and jaw are the canonical face's) and ``sides`` one per control, the
    smaller of the two sheets', each on its own side of the mouth."""
    from elasticgl.core.reference import jacobian

    if not controls and (mouth is None or not mouth.opens):
        return 1.0, grid[0]
    if mouth is None or sides is None:
        jac = jacobian(grid, controls)
        det = (1 + jac[:, 0, 0]) * (1 + jac[:, 1, 1]) - jac[:, 0, 1] * jac[:, 1, 0]
        k = int(np.argmin(det))
        return float(det[k]), grid[k]
    from elasticgl.core.mouth import MouthLayer, sheet

    both = [c for c, code in zip(controls, sides, strict=True) if code == BOTH]
    upper = tuple(c for c, code in zip(controls, sides, strict=True) if code == UPPER)
    lower = tuple(c for c, code in zip(controls, sides, strict=True) if code == LOWER)
    layer = MouthLayer(mouth.seam, upper, lower, mouth.jaw)
    t, _o = mouth.seam.frame(grid)
    slab = np.abs(t) < 1.0
    best, where = math.inf, grid[0]
    for name, mask in (
        ("upper", ~slab | (mouth.seam.offset("lower", grid) <= 0)),
        ("lower", slab & (mouth.seam.offset("upper", grid) >= 0)),
    ):
        if not mask.any():
            continue
        pts = grid[mask]
        jac = sheet(pts, both, layer, name)[1]  # type: ignore[arg-type]
        det = (1 + jac[:, 0, 0]) * (1 + jac[:, 1, 1]) - jac[:, 0, 1] * jac[:, 1, 0]
        k = int(np.argmin(det))
        if det[k] < best:
            best, where = float(det[k]), pts[k]
    return best, where


def _make_fold_free(
    atoms: _Atoms,
    chosen: list[int],
    gx: np.ndarray,
    gy: np.ndarray,
    mx: np.ndarray,
    my: np.ndarray,
    q: np.ndarray,
    lam: float,
    mouth: MouthLayer | None = None,
) -> tuple[np.ndarray, float, list[str]]:
    """Ridge coefficients for ``chosen`` that keep the warp's determinant >= the bound
    (with ``mouth``, on each sheet of the two-sided field: :func:`_min_det`)."""
    from elasticgl.core.reference import jacobian

    def sides(owner: list[int]) -> list[int] | None:
        return None if mouth is None else [int(atoms.side[chosen[k]]) for k in owner]

    penalty = lam * atoms.cost[chosen]
    w = _ridge(gx, gy, mx, my, chosen, penalty)
    if not chosen:
        return w, 1.0, []
    grid = _check_grid(q, atoms.sigma[chosen].tolist())
    notes: list[str] = []
    controls, owner = _canonical_controls(atoms, chosen, w, q)
    det, where = _min_det(controls, grid, sides(owner), mouth)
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
        det, where = _min_det(controls, grid, sides(owner), mouth)
    if raised:
        notes.append(
            f"fold check: raised the ridge weight of {len(raised)} vector(s) in {rounds} "
            f"round(s) to keep det(I + grad d) >= {MIN_JACOBIAN_DET}"
        )
    if det < MIN_JACOBIAN_DET:
        lo, hi = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            trial, own = _canonical_controls(atoms, chosen, w * mid, q)
            if _min_det(trial, grid, sides(own), mouth)[0] >= MIN_JACOBIAN_DET:
                lo = mid
            else:
                hi = mid
        w = w * lo
        controls, own = _canonical_controls(atoms, chosen, w, q)
        det, _where = _min_det(controls, grid, sides(own), mouth)
        notes.append(
            f"fold check: scaled every strength by {lo:.3f} to keep det >= {MIN_JACOBIAN_DET}"
        )
    return w, det, notes

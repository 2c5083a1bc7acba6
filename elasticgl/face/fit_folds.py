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
    smaller of the two sheets'."""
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
    best, where = math.inf, grid[0]
    # each sheet over the whole grid, as the render's check samples them
    # (elasticgl.core.mouth.find_side_folds)
    for name in ("upper", "lower"):
        jac = sheet(grid, both, layer, name)[1]
        det = (1 + jac[:, 0, 0]) * (1 + jac[:, 1, 1]) - jac[:, 0, 1] * jac[:, 1, 0]
        k = int(np.argmin(det))
        if det[k] < best:
            best, where = float(det[k]), grid[k]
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
    others: Sequence[tuple[_Atoms, np.ndarray, MouthLayer | None]] = (),
) -> tuple[np.ndarray, float, list[str]]:
    """Ridge coefficients for ``chosen`` that keep the warp's determinant >= the bound
    (with ``mouth``, on each sheet of the two-sided field: :func:`_min_det`).

    ``others`` are more faces to keep it on: the same atoms placed on other canonical
    landmarks (``_Atoms.make`` with the same arguments but those landmarks), with their
    own mouth layer; the bound holds on the worst of them. The returned det is the
    neutral face's.
    """
    from elasticgl.core.reference import jacobian

    penalty = lam * atoms.cost[chosen]
    w = _ridge(gx, gy, mx, my, chosen, penalty)
    if not chosen:
        return w, 1.0, []
    faces = [(atoms, q, mouth), *others]
    grids = [_check_grid(qf, atoms.sigma[chosen].tolist()) for _a, qf, _m in faces]

    def check(w: np.ndarray) -> tuple[float, np.ndarray, list[ControlVector], list[int], float]:
        worst: tuple[float, np.ndarray, list[ControlVector], list[int]] | None = None
        first = 1.0
        for k, ((af, qf, mf), grid) in enumerate(zip(faces, grids, strict=True)):
            controls, owner = _canonical_controls(af, chosen, w, qf)
            sides = None if mf is None else [int(af.side[chosen[j]]) for j in owner]
            det, where = _min_det(controls, grid, sides, mf)
            if k == 0:
                first = det
            if worst is None or det < worst[0]:
                worst = (det, where, controls, owner)
        assert worst is not None
        return (*worst, first)

    notes: list[str] = []
    det, where, controls, owner, _first = check(w)
    raised: set[int] = set()
    rounds = 0
    while det < MIN_JACOBIAN_DET and rounds < MAX_SHRINK_ROUNDS:
        rounds += 1
        strength = np.zeros(len(chosen))
        for c, k in zip(controls, owner, strict=True):
            strength[k] += np.linalg.norm(jacobian(where[None], [c])[0], ord=2)
        culprits = np.nonzero(strength >= 0.25 * strength.max())[0]
        if not len(culprits):  # the jaw drop alone: no vector to blame
            break
        raised.update(int(k) for k in culprits)
        penalty[culprits] = np.maximum(penalty[culprits], 1e-3) * 4.0
        w = _ridge(gx, gy, mx, my, chosen, penalty)
        det, where, controls, owner, _first = check(w)
    if raised:
        notes.append(
            f"fold check: raised the ridge weight of {len(raised)} vector(s) in {rounds} "
            f"round(s) to keep det(I + grad d) >= {MIN_JACOBIAN_DET}"
        )
    if det < MIN_JACOBIAN_DET:
        lo, hi = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if check(w * mid)[0] >= MIN_JACOBIAN_DET:
                lo = mid
            else:
                hi = mid
        w = w * lo
        notes.append(
            f"fold check: scaled every strength by {lo:.3f} to keep det >= {MIN_JACOBIAN_DET}"
        )
    return w, check(w)[4], notes

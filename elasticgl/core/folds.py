"""The fold check (docs/method.md E2, 4.4): where ``T(y) = y + d(y)`` stops being invertible.

The analytic Jacobian comes from :mod:`elasticgl.core.reference`, the float64 statement of
the same maths (this module only samples it on a grid and names the vectors to blame).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from elasticgl.core import reference
from elasticgl.core.controls import ControlVector


@dataclass(frozen=True)
class FoldReport:
    """Result of :func:`find_folds`.

    ``min_det`` is the smallest Jacobian determinant of ``T(y) = y + d(y)`` on the grid;
    the warp folds where it is <= 0. ``where`` holds up to a few grid points (x, y) with the
    smallest determinants, ``culprits`` the indices of vectors that dominate there.
    """

    folds: bool
    min_det: float
    where: tuple[tuple[float, float], ...]
    culprits: tuple[int, ...]

    def describe(self, controls: Sequence[ControlVector]) -> str:
        """A one-line human description of the fold, naming the offending vectors."""
        if not self.folds:
            return f"no fold (min Jacobian determinant {self.min_det:.3f})"
        parts = []
        for k in self.culprits:
            c = controls[k]
            parts.append(
                f"#{k} at ({c.x:.1f}, {c.y:.1f}) d0={c.d0:g} sigma={c.sigma:g}"
                + (f" sigma_q={c.sigma_q:g}" if c.sigma_q != c.sigma else "")
                + f" (d0/sigma={c.d0 / min(c.sigma, c.sigma_q or c.sigma):.2f}, fold-free < 1.65)"
            )
        x, y = self.where[0]
        return (
            f"the warp folds (Jacobian determinant {self.min_det:.3f} <= 0 "
            f"near ({x:.0f}, {y:.0f})); "
            "offending vectors: " + "; ".join(parts)
        )


def find_folds(
    controls: Sequence[ControlVector],
    shape: tuple[int, int],
    *,
    step: float = 1.0,
    margin: float = 0.0,
) -> FoldReport:
    """Check whether the forward map ``T(y) = y + d(y)`` folds anywhere on a grid.

    Parameters
    ----------
    controls
        The vectors in pixel coordinates.
    shape
        ``(height, width)`` of the image in pixels.
    step
        Grid spacing in pixels (default 1: every pixel centre).
    margin
        Extra pixels checked outside the image on each side.

    Returns
    -------
    FoldReport
        ``folds`` is True when ``det(I + grad d) <= 0`` at some grid point.
    """
    height, width = shape
    if not controls:
        return FoldReport(False, 1.0, (), ())
    xs = np.arange(0.5 - margin, width + margin, step)
    ys = np.arange(0.5 - margin, height + margin, step)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    min_det = np.inf
    worst: list[tuple[float, np.ndarray]] = []
    for start in range(0, len(grid), 1 << 16):
        chunk = grid[start : start + (1 << 16)]
        jac = reference.jacobian(chunk, controls)
        with np.errstate(under="ignore"):  # products of vanishing terms are exact zeros
            det = (1 + jac[:, 0, 0]) * (1 + jac[:, 1, 1]) - jac[:, 0, 1] * jac[:, 1, 0]
        k = int(np.argmin(det))
        min_det = min(min_det, float(det[k]))
        bad = np.nonzero(det <= 0)[0]
        if bad.size:
            order = bad[np.argsort(det[bad])][:5]
            worst.extend((float(det[i]), chunk[i]) for i in order)
    if min_det > 0:
        return FoldReport(False, float(min_det), (), ())
    worst.sort(key=lambda item: item[0])
    where = tuple((float(pt[0]), float(pt[1])) for _, pt in worst[:5])
    culprits: set[int] = set()
    for _, pt in worst[:5]:
        strengths = np.array(
            [np.linalg.norm(reference.jacobian(pt[None], [c])[0], ord=2) for c in controls]
        )
        culprits.update(int(i) for i in np.nonzero(strengths >= 0.25 * strengths.max())[0])
    return FoldReport(True, float(min_det), where, tuple(sorted(culprits)))

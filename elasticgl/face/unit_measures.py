"""What a warp itself does to a face: its own moved landmarks and the eye opening it leaves.

dlib's re-detection (:func:`elasticgl.face.measures.check_expression`) is how ``check``
judges a render, but on a closed eye it can read the wrong thing: on some faces it places
the upper-lid points 37, 38 (43, 44) *higher* on a closed eye than on the open one (it takes
the lid's pulled-down crease for the lash line of an open eye). For the units that close
the eyes (43, 45, 46) the library therefore also states what the warp's own motion must do
(``[unit.own_check]``, docs/aus.md), measured here without a detector:

- :func:`moved_landmarks`: the input's landmarks carried by the warp's forward field
  ``T(y) = y + m(y) d(y)`` (docs/method.md 2, 4.12): where the content under each landmark
  goes. The ``[unit.own_check]`` requirements (the measures of
  :mod:`elasticgl.face.measures`, e.g. the lids' gap ``eye_aperture``) compare them with
  the input's.
- :func:`opening_shown`: the share of an eye opening's area (the polygon 36-41 or 42-47 of
  the input) whose content still shows after the warp: the mean over the polygon of the
  forward map's area change ``det(I + grad(m d))``. A fold-free warp maps the opening's
  content one to one onto ``T(polygon)``, so this is that region's area over the
  polygon's: 1 for an eye the warp leaves open (or only moves), near 0 for one it closes.

Both read the same controls and mobility field the renderer draws (NumPy only).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import numpy as np

from elasticgl.core.controls import ControlVector
from elasticgl.core.grid import inside_polygon
from elasticgl.core.reference import displacement, jacobian
from elasticgl.errors import UserError
from elasticgl.face.measures import (
    DIRECTION_MIN,
    CheckReport,
    Requirement,
    check_expression,
    parse_check,
)


#: The eye openings: landmark indices of the subject's right and left eye polygons.
EYES: dict[str, slice] = {"right": slice(36, 42), "left": slice(42, 48)}
#: Sub-samples per pixel along each axis for :func:`opening_shown` (small eyes are a few
#: pixels high: 4 x 4 samples a pixel keep the area's quantisation under 1 %).
SUBSAMPLES = 4


def moved_landmarks(
    points: np.ndarray,
    controls: Sequence[ControlVector],
    *,
    mobility: np.ndarray | None = None,
) -> np.ndarray:
    """The landmarks moved by the warp's forward field: ``points + m d(points)``.

    Parameters
    ----------
    points : ndarray (68, 2), the input's landmarks in pixels
    controls : the placed control vectors (pixels); mobility : the (H, W) fade or None

    Returns
    -------
    ndarray (68, 2), float64: where the content under each landmark is drawn.
    """
    pts = np.asarray(points, dtype=np.float64)
    return pts + displacement(pts, controls, mobility=mobility)


def opening_shown(
    points: np.ndarray,
    controls: Sequence[ControlVector],
    *,
    eye: str,
    mobility: np.ndarray | None = None,
) -> float:
    """The share of one eye's opening that still shows after the warp (module docstring).

    Parameters
    ----------
    points : ndarray (68, 2), the input's landmarks in pixels
    controls : the placed control vectors; eye : ``"right"`` (36-41) or ``"left"`` (42-47)
    mobility : the (H, W) fade or None

    Returns
    -------
    float: mean of ``det(I + J)`` over the opening, sampled :data:`SUBSAMPLES` times a
    pixel along each axis; 1.0 where nothing moves.
    """
    if eye not in EYES:
        raise ValueError(f"eye must be one of {', '.join(EYES)}, got {eye!r}")
    polygon = np.asarray(points, dtype=np.float64)[EYES[eye]]
    lo, hi = np.floor(polygon.min(axis=0)), np.ceil(polygon.max(axis=0))
    step = 1.0 / SUBSAMPLES
    xs = np.arange(lo[0] + step / 2, hi[0], step)
    ys = np.arange(lo[1] + step / 2, hi[1], step)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    samples = grid[inside_polygon(grid, polygon)]
    if len(samples) == 0:
        raise ValueError(f"the {eye} eye's polygon covers no sample: not an eye")
    jac = jacobian(samples, controls, mobility=mobility)
    det = (1.0 + jac[:, 0, 0]) * (1.0 + jac[:, 1, 1]) - jac[:, 0, 1] * jac[:, 1, 0]
    return float(det.mean())


def own_check(
    points: np.ndarray,
    controls: Sequence[ControlVector],
    requirements: tuple[Requirement, ...],
    *,
    mobility: np.ndarray | None = None,
    preset: str | None = None,
) -> CheckReport:
    """``requirements`` judged on the warp's own landmarks (:func:`moved_landmarks`)
    against the input's: what the warp does, with no detector between."""
    moved = moved_landmarks(points, controls, mobility=mobility)
    return check_expression(points, moved, requirements, preset=preset)


# --------------------------------------------------------------------------- [unit.own_check]

#: The ``[unit.own_check]`` keys for the opening left showing (a largest share, (0, 1]);
#: ``opening_shown`` stands for both eyes.
OPENING_KEYS: dict[str, tuple[str, ...]] = {
    "opening_shown": ("right", "left"),
    "opening_shown_right": ("right",),
    "opening_shown_left": ("left",),
}


@dataclass(frozen=True)
class OwnCheck:
    """A unit's ``[unit.own_check]``: requirements on the warp's own landmarks (the keys
    of a ``[check]`` table, :func:`elasticgl.face.measures.parse_check`) and, per eye, the
    largest share of its opening that may still show (:func:`opening_shown`)."""

    requirements: tuple[Requirement, ...] = ()
    opening: tuple[tuple[str, float], ...] = ()

    def __bool__(self) -> bool:
        return bool(self.requirements or self.opening)

    def mirrored(self) -> OwnCheck:
        """The same check for the other side of the face (``L46`` of ``46``)."""
        swap = {"right": "left", "left": "right"}

        def other(name: str) -> str:
            for a, b in (("_right", "_left"), ("_left", "_right")):
                if name.endswith(a):
                    return name[: -len(a)] + b
            return name

        return OwnCheck(
            tuple(replace(r, measure=other(r.measure)) for r in self.requirements),
            tuple((swap[eye], share) for eye, share in self.opening),
        )

    def only(self, eye: str) -> OwnCheck:
        """The part of the check on one eye's side (``R43``: ``"right"``)."""
        suffix = f"_{eye}"
        return OwnCheck(
            tuple(r for r in self.requirements if r.measure.endswith(suffix)),
            tuple((e, share) for e, share in self.opening if e == eye),
        )

    def scaled(self, intensity: float) -> OwnCheck:
        """The check at ``intensity`` (written for E = 1): each amount scaled as
        :func:`~elasticgl.face.action_units.composed_check` scales a ``[check]`` (never
        under ``"+"``'s 0.008 IOD), and the closure asked of each opening, ``1 - share``."""
        reqs = tuple(
            replace(
                r,
                amount=math.copysign(max(DIRECTION_MIN, abs(r.amount) * intensity), r.amount),
            )
            for r in self.requirements
        )
        return OwnCheck(
            reqs, tuple((eye, 1.0 - (1.0 - share) * intensity) for eye, share in self.opening)
        )

    def judge(
        self,
        points: np.ndarray,
        controls: Sequence[ControlVector],
        *,
        mobility: np.ndarray | None = None,
    ) -> tuple[bool, str]:
        """(passed, one line of what was measured) for a warp of ``points``."""
        report = own_check(points, controls, self.requirements, mobility=mobility)
        wanted = {r.measure for r in self.requirements}
        parts = [
            f"{r.measure} {r.change:+.3f}"
            + ("" if r.passed else f" (needs {r.requirement.wanted})")
            for r in report.rows
            if r.measure in wanted and r.requirement is not None
        ]
        passed = report.passed
        for eye, share in self.opening:
            shown = opening_shown(points, controls, eye=eye, mobility=mobility)
            ok = shown <= share
            passed = passed and ok
            parts.append(
                f"{eye} opening shown {shown:.2f}" + ("" if ok else f" (needs <= {share:g})")
            )
        return passed, " ".join(parts)


#: The check of a unit without a ``[unit.own_check]``.
NO_OWN_CHECK = OwnCheck()


def parse_own_check(table: Any, *, where: str) -> OwnCheck:
    """A ``[unit.own_check]`` table: ``opening_shown[_right|_left] = SHARE`` and the keys of
    a ``[check]`` table; errors name ``where``."""
    if not isinstance(table, dict) or not table:
        raise UserError(f"{where}: must be a table with at least one measure")
    opening: list[tuple[str, float]] = []
    rest: dict[str, Any] = {}
    for key, value in table.items():
        if key not in OPENING_KEYS:
            rest[key] = value
            continue
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not (math.isfinite(value) and 0.0 < value <= 1.0)
        ):
            raise UserError(f"{where}: '{key}' must be a share in (0, 1], got {value!r}")
        opening.extend((eye, float(value)) for eye in OPENING_KEYS[key])
    requirements = parse_check(rest, where=where) if rest else ()
    return OwnCheck(requirements, tuple(opening))


# --------------------------------------------------------------------------- in a check


class Warp(NamedTuple):
    """What a render's warp was: the face's input landmarks (68, 2), the placed controls
    and the (H, W) mobility field (None: no fade)."""

    points: np.ndarray
    controls: Sequence[ControlVector]
    mobility: np.ndarray | None = None

"""How far a face's lips part or close, fitted to the face (docs/mouth.md).

A preset gives its opening in IOD, but the same vectors part the lips of a turned or a
small-mouthed face less, and a face that starts with its lips apart (a smile showing teeth)
needs its lower lip carried up before a closed-lip expression reads. Two per-face solves:

* :func:`jaw_for_gap`: the jaw drop that makes the inner lips' model gap (the mean over the
  pairs 61/67, 62/66, 63/65, along the mouth's normal, the figure ``bench/mouth.py`` prints)
  reach a preset's ``[mouth] gap`` at intensity 1;
* :func:`closure_vectors`: lower-side control vectors that carry the lower lip up to the
  upper one where the start's own lips are apart (a negative opening), so that the sheets
  overlap there and the upper lip covers the interior; ``close`` is the fraction of the
  own opening closed (intensity scales it: the lips meet continuously).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from elasticgl.core.controls import ControlVector
from elasticgl.core.mouth import MouthLayer, MouthSeam, sheet

#: the pairs of inner-lip landmarks (upper, lower) the gap is measured on
GAP_PAIRS = ((61, 67), (62, 66), (63, 65))
#: where the closing vectors sit along the chord (t, -1 and 1 at the corners)
CLOSE_AT = (-0.72, -0.36, 0.0, 0.36, 0.72)
#: how far past the upper lip (IOD) a full closure presses the lower lip, so that the
#: two sides overlap by more than the lip edge's one-pixel ramp and no crack shows
PRESS = 0.02
#: the closing vectors' radius down the face: at least this (IOD), and at least
#: CLOSE_REACH times the widest own opening (so the lower lip rises nearly rigidly and
#: the sheet's determinant stays above 1 - 0.61 / CLOSE_REACH)
CLOSE_SIGMA = 0.3
CLOSE_REACH = 2.5


def split_sides(
    controls: tuple[ControlVector, ...], sides: tuple[str, ...]
) -> tuple[tuple[ControlVector, ...], tuple[ControlVector, ...], tuple[ControlVector, ...]]:
    """``controls`` sorted by side: (both, upper, lower); no sides: all move both."""
    if not sides:
        return controls, (), ()
    if len(sides) != len(controls):
        raise ValueError(f"{len(controls)} controls but {len(sides)} sides")
    pick = {
        side: tuple(c for c, s in zip(controls, sides, strict=True) if s == side)
        for side in ("both", "upper", "lower")
    }
    return pick["both"], pick["upper"], pick["lower"]


def opened_layer(
    points: np.ndarray,
    controls: Sequence[ControlVector],
    sides: Sequence[str],
    jaw: float,
    *,
    close: float = 0.0,
) -> tuple[tuple[ControlVector, ...], MouthLayer | None]:
    """The controls that move both sides and the mouth layer (no interior source) of an
    expression placed on the face ``points``: ``sides`` one per control, ``jaw`` the
    drop in pixels, ``close`` the fraction of the face's own opening the lower lip
    closes (:func:`closure_vectors`). None when nothing opens nor closes: every control
    then moves both sides, the one-sided render exactly."""
    from elasticgl.core.mouth import jaw_from_landmarks, seam_from_landmarks
    from elasticgl.face.frame import interocular_distance

    controls = tuple(controls)
    if not (jaw > 0 or close > 0 or any(s != "both" for s in sides)):
        return controls, None
    both, upper, lower = split_sides(controls, tuple(sides))
    pts = np.asarray(points, dtype=np.float64)
    seam = seam_from_landmarks(pts, interocular_distance(pts))
    lower = lower + closure_vectors(pts, seam, both, close)
    if not (jaw > 0 or upper or lower):
        return controls, None
    jaw_drop = jaw_from_landmarks(pts, seam, jaw) if jaw > 0 else None
    return both, MouthLayer(seam, upper, lower, jaw_drop)


def model_gap(points: np.ndarray, both: Sequence[ControlVector], layer: MouthLayer | None) -> float:
    """The inner lips' opening after the sheets move them, IOD (the neutral's own gap
    included); with no layer, the neutral's own gap moved by ``both``."""
    from elasticgl.core.mouth import seam_from_landmarks
    from elasticgl.face.frame import interocular_distance

    pts = np.asarray(points, dtype=np.float64)
    upper = pts[[a for a, _ in GAP_PAIRS]]
    lower = pts[[b for _, b in GAP_PAIRS]]
    if layer is None:
        seam = seam_from_landmarks(pts, interocular_distance(pts))
        from elasticgl.core.reference import displacement

        moved_u = upper + displacement(upper, list(both)) if both else upper
        moved_l = lower + displacement(lower, list(both)) if both else lower
    else:
        seam = layer.seam
        with np.errstate(under="ignore"):
            moved_u = upper + sheet(upper, both, layer, "upper")[0]
            moved_l = lower + sheet(lower, both, layer, "lower")[0]
    n = np.array(seam.normal)
    return float(((moved_l - moved_u) @ n).mean()) / seam.iod


def jaw_for_gap(
    points: np.ndarray,
    controls: Sequence[ControlVector],
    sides: Sequence[str],
    jaw: float,
    gap: float,
    *,
    close: float = 0.0,
) -> float:
    """The jaw drop (pixels, at least ``jaw``) that parts the lips of the face ``points``
    by ``gap`` IOD (:func:`model_gap`), moved by ``controls`` on ``sides``, after the
    lower lip closes ``close`` of the face's own opening (:func:`closure_vectors`)."""

    def gap_with(drop: float) -> tuple[float, float]:
        both, layer = opened_layer(points, controls, sides, drop, close=close)
        iod = 1.0 if layer is None else layer.seam.iod
        return model_gap(points, both, layer), iod

    reached, iod = gap_with(jaw)
    if reached >= gap:
        return jaw
    # the gap grows with the drop about linearly (the neck's fade widens a little with it)
    step = max(0.05 * iod, 1.0)
    for _ in range(3):
        more, _ = gap_with(jaw + step)
        slope = (more - reached) / step
        if not slope > 1e-9:
            break
        jaw = jaw + (gap - reached) / slope
        reached, _ = gap_with(jaw)
        if abs(reached - gap) < 1e-3:
            break
    return float(jaw)


def _nonnegative_lstsq(a: np.ndarray, b: np.ndarray, ridge: float) -> np.ndarray:
    """``argmin |a x - b|^2 + ridge |x|^2`` over ``x >= 0`` (active set; few unknowns)."""
    free = np.ones(a.shape[1], dtype=bool)
    x = np.zeros(a.shape[1])
    for _ in range(a.shape[1]):
        x[:] = 0.0
        cols = a[:, free]
        lhs = cols.T @ cols + ridge * np.eye(cols.shape[1])
        x[free] = np.linalg.solve(lhs, cols.T @ b)
        if (x >= 0).all():
            break
        free &= x > 0
        if not free.any():
            return np.zeros(a.shape[1])
    return np.maximum(x, 0.0)


def closure_vectors(
    points: np.ndarray,
    seam: MouthSeam,
    both: Sequence[ControlVector],
    close: float,
) -> tuple[ControlVector, ...]:
    """Lower-side vectors that close ``close`` of the face's own opening (docs/mouth.md).

    Five vectors along the lower lip (at ``CLOSE_AT``, each centred on the outer lower
    lip below its seam) point up the face. Their ``d0`` solve, by non-negative least
    squares, for the lower seam to move up, relative to the upper seam, by ``close``
    times the own gap and ``PRESS`` (faded in over the first 0.03 IOD of gap, so the
    corners stay as they are), less what the vectors moving both sides close there
    already (a preset's goal vectors), plus what they open. The layer's own side
    vectors and jaw drop come on top: a preset that opens the mouth then opens it from
    closed lips. Empty when the lips start closed or ``close`` is 0.
    """
    if not close > 0:
        return ()
    pts = np.asarray(points, dtype=np.float64)
    iod = seam.iod
    t_s = np.linspace(-0.95, 0.95, 39)
    own = np.maximum(seam.gap(t_s), 0.0)
    if not own.max() > 0:
        return ()
    su = seam.seam("upper", t_s)[0]
    sl = seam.seam("lower", t_s)[0]
    pu = seam.to_image(t_s, su)
    pl = seam.to_image(t_s, sl)
    n = np.array(seam.normal)
    from elasticgl.core.reference import displacement

    opened = ((displacement(pl, list(both)) - displacement(pu, list(both))) @ n) if both else 0.0
    press = PRESS * iod * np.clip(own / (0.03 * iod), 0.0, 1.0)
    target = np.minimum(-close * (own + press) - opened, 0.0)
    # the outer lower lip (55-59) lies this far below the lower seam at the middle
    thickness = float(max((pts[57] - seam.to_image(np.array([0.0]), sl[19:20])[0]) @ n, 0.0))
    sigma_n = max(CLOSE_SIGMA * iod, CLOSE_REACH * float(own.max()))
    spacing = (CLOSE_AT[1] - CLOSE_AT[0]) * seam.half
    angle = float(np.degrees(np.arctan2(n[1], -n[0])))  # up the face: -n, y down
    units = []
    for t_k in CLOSE_AT:
        o_k = float(seam.seam("lower", np.array([t_k]))[0][0]) + 0.5 * thickness
        x, y = seam.to_image(np.array([t_k]), np.array(o_k))[0]
        units.append(
            ControlVector(float(x), float(y), sigma_n, 1.0, angle=angle, sigma_q=0.6 * spacing)
        )
    columns = []
    for unit in units:
        probe = MouthLayer(seam, (), (unit,))
        with np.errstate(under="ignore"):
            moved_l = sheet(pl, (), probe, "lower")[0]
            moved_u = sheet(pu, (), probe, "upper")[0]
        columns.append((moved_l - moved_u) @ n)
    a = np.stack(columns, axis=1)
    d0 = _nonnegative_lstsq(a, target, ridge=1e-4 * float(np.sum(a * a)) / len(units))
    return tuple(
        ControlVector(u.x, u.y, u.sigma, float(d), angle=angle, sigma_q=u.sigma_q)
        for u, d in zip(units, d0, strict=True)
        if d > 1e-3
    )

"""Expression measures from 68 landmarks, and the manipulation check of presets.

Every measure is a length in interocular distances (IOD: the distance between the eye
centres, the means of landmarks 36-41 and 42-47) measured in the face's *eye frame*: the
origin midway between the eye centres, x along the line from the subject's right eye
centre (image left) to the left one, y perpendicular to it, pointing down the face. So a
head that is tilted in the picture gives the same measures as an upright one, and a
larger photo of the same face gives the same numbers. "Above" means toward -y.

The measures (``_right`` / ``_left`` are the subject's sides; the right side is on the
image's left):

``mouth_corner_rise_right`` / ``_left``
    How far the mouth corner (48 / 54) lies *above* the lips' centre, the mean of the
    outer upper and lower lip middles (51, 57). A smile raises it, a frown lowers it.
``mouth_width``
    The distance between the two mouth corners, 48 to 54.
``mouth_opening``
    The gap between the inner lips: the mean over the three inner pairs (61, 67),
    (62, 66), (63, 65) of the lower point's y minus the upper point's y. About 0 for
    closed lips.
``brow_inner_height_right`` / ``_left``
    The inner end of the brow (21 / 22) above the line of the eye corners: the midpoint
    of 36 and 39 (of 42 and 45). Eye corners hardly move when the lids do, so opening the
    eyes does not change it.
``brow_outer_height_right`` / ``_left``
    The same for the outer brow, the mean of 17 and 18 (of 25 and 26).
``eye_aperture_right`` / ``_left``
    The lids' gap: the mean of the y distances 37 to 41 and 38 to 40 (43 to 47, 44 to 46).
``nose_lip_distance``
    From the nose base (subnasale, 33) down to the top of the upper lip (51), along y.
    Raising the upper lip (AU10) shortens it.
``jaw_drop``
    The chin (8) below the eye centres' midpoint, along y: its change is how far the jaw
    drops (AU26, AU27; docs/mouth.md).

A preset's ``[check]`` table (see :func:`parse_check`) names the measures its expression
must move and by how much; :func:`check_expression` compares a neutral face's measures
with those of its render and says which requirements pass.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from elasticgl.errors import UserError
from elasticgl.face.landmarks import N_LANDMARKS

#: The measures, in table order, each with a one-line description.
MEASURES: dict[str, str] = {
    "mouth_corner_rise_right": "right mouth corner (48) above the lips' centre (51, 57)",
    "mouth_corner_rise_left": "left mouth corner (54) above the lips' centre (51, 57)",
    "mouth_width": "mouth corner to corner (48-54)",
    "mouth_opening": "gap between the inner lips (61-67, 62-66, 63-65)",
    "brow_inner_height_right": "right inner brow (21) above the eye corners' line",
    "brow_inner_height_left": "left inner brow (22) above the eye corners' line",
    "brow_outer_height_right": "right outer brow (17, 18) above the eye corners' line",
    "brow_outer_height_left": "left outer brow (25, 26) above the eye corners' line",
    "eye_aperture_right": "right lids' gap (37-41, 38-40)",
    "eye_aperture_left": "left lids' gap (43-47, 44-46)",
    "nose_lip_distance": "nose base (33) down to the upper lip's top (51)",
    "jaw_drop": "chin (8) below the eyes' midpoint",
}
#: Names a ``[check]`` table may use for a pair of sided measures (both sides must pass).
PAIRED: dict[str, tuple[str, str]] = {
    base: (f"{base}_right", f"{base}_left")
    for base in ("mouth_corner_rise", "brow_inner_height", "brow_outer_height", "eye_aperture")
}
#: Every key a ``[check]`` table accepts.
CHECK_KEYS: tuple[str, ...] = (*PAIRED, *MEASURES)
#: What ``"+"`` and ``"-"`` ask for: a change of at least this much (IOD) in that direction,
#: above the jitter of re-detected landmarks on an unchanged face region (about 0.003 IOD
#: on the development faces).
DIRECTION_MIN = 0.008


def _eye_frame(points: np.ndarray) -> tuple[np.ndarray, float]:
    """(points in the eye frame, IOD in the points' units); see the module docstring."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape != (N_LANDMARKS, 2) or not np.all(np.isfinite(pts)):
        raise ValueError(f"landmarks must be a finite ({N_LANDMARKS}, 2) array")
    right, left = pts[36:42].mean(axis=0), pts[42:48].mean(axis=0)
    axis = left - right
    iod = float(math.hypot(*axis))
    if not iod > 0:
        raise ValueError("the two eye centres coincide: not a face")
    ux, uy = axis / iod
    # rows: x along the eyes, y perpendicular (pointing down the face, as image y)
    rotation = np.array([[ux, uy], [-uy, ux]])
    return (pts - (right + left) / 2) @ rotation.T / iod, iod


def measure(points: np.ndarray) -> dict[str, float]:
    """The expression measures of one face, in IOD (see the module docstring).

    Parameters
    ----------
    points : (68, 2) landmarks in pixels (any units: the measures are ratios)

    Returns
    -------
    dict from each name of :data:`MEASURES` (in that order) to a float.
    """
    p, _iod = _eye_frame(points)
    y = p[:, 1]
    centre = (y[51] + y[57]) / 2
    eye_line_r = (y[36] + y[39]) / 2
    eye_line_l = (y[42] + y[45]) / 2
    values = {
        "mouth_corner_rise_right": centre - y[48],
        "mouth_corner_rise_left": centre - y[54],
        "mouth_width": float(np.hypot(*(p[54] - p[48]))),
        "mouth_opening": float(np.mean([y[67] - y[61], y[66] - y[62], y[65] - y[63]])),
        "brow_inner_height_right": eye_line_r - y[21],
        "brow_inner_height_left": eye_line_l - y[22],
        "brow_outer_height_right": eye_line_r - (y[17] + y[18]) / 2,
        "brow_outer_height_left": eye_line_l - (y[25] + y[26]) / 2,
        "eye_aperture_right": float(np.mean([y[41] - y[37], y[40] - y[38]])),
        "eye_aperture_left": float(np.mean([y[47] - y[43], y[46] - y[44]])),
        "nose_lip_distance": y[51] - y[33],
        "jaw_drop": y[8],
    }
    return {name: float(values[name]) for name in MEASURES}


# --------------------------------------------------------------------------- the check


@dataclass(frozen=True)
class Requirement:
    """One line of a ``[check]`` table: a measure's change and the least amount.

    ``amount`` is in IOD and signed: > 0 asks for an increase of at least ``amount``,
    < 0 for a decrease of at least ``-amount``. ``key`` is the key as written (a pair name
    such as ``mouth_corner_rise`` stands for both sides); ``text`` is the value as written
    (a number or ``"+"`` / ``"-"``).
    """

    measure: str
    amount: float
    key: str
    text: str

    def passes(self, change: float) -> bool:
        """Whether a change (rendered minus neutral, IOD) meets the requirement."""
        return change >= self.amount if self.amount > 0 else change <= self.amount

    @property
    def wanted(self) -> str:
        """The requirement in words for a table cell, e.g. ``>= +0.030``."""
        return f">= {self.amount:+.3f}" if self.amount > 0 else f"<= {self.amount:+.3f}"


def parse_check(table: Any, *, where: str) -> tuple[Requirement, ...]:
    """The requirements of a preset's ``[check]`` table.

    Each key is a measure of :data:`MEASURES`, or a pair name of :data:`PAIRED` (both
    sides). Each value is a non-zero number in IOD (the least change: positive for an
    increase, negative for a decrease) or the string ``"+"`` or ``"-"`` (a change of at
    least :data:`DIRECTION_MIN` that way). A measure may be given once (by its own name
    or through its pair).

    Raises
    ------
    UserError
        One line naming ``where`` and the key: not a table, an unknown key, a value that
        is not a non-zero finite number, "+" or "-", or a measure given twice.
    """
    if not isinstance(table, Mapping):
        raise UserError(f"{where}: must be a table of measure = least change ([check])")
    out: list[Requirement] = []
    seen: dict[str, str] = {}
    for key, value in table.items():
        if key not in CHECK_KEYS:
            raise UserError(f"{where}: unknown measure '{key}' (allowed: {', '.join(CHECK_KEYS)})")
        if value in ("+", "-"):
            amount = DIRECTION_MIN if value == "+" else -DIRECTION_MIN
            text = str(value)
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            amount = float(value)
            if not math.isfinite(amount) or amount == 0:
                raise UserError(
                    f"{where}: '{key}' must be a non-zero finite change in IOD, got {value!r}"
                )
            text = f"{amount:g}"
        else:
            raise UserError(
                f"{where}: '{key}' must be a least change in IOD (e.g. 0.03 or -0.02) "
                f'or "+" / "-", got {value!r}'
            )
        for name in PAIRED.get(key, (key,)):
            if name in seen:
                raise UserError(
                    f"{where}: '{key}' repeats measure {name} (given by '{seen[name]}')"
                )
            seen[name] = key
            out.append(Requirement(name, amount, key, text))
    return tuple(out)


def check_to_table(requirements: tuple[Requirement, ...]) -> dict[str, Any]:
    """The ``[check]`` table of ``requirements`` (round-trips through :func:`parse_check`)."""
    table: dict[str, Any] = {}
    for r in requirements:
        if r.key not in table:
            table[r.key] = r.text if r.text in ("+", "-") else r.amount
    return table


@dataclass(frozen=True)
class CheckRow:
    """One measure of a check: its neutral and rendered values (IOD) and the verdict.

    ``requirement`` is None for a measure the preset does not constrain (``passed`` is
    then None too).
    """

    measure: str
    neutral: float
    rendered: float
    requirement: Requirement | None

    @property
    def change(self) -> float:
        """Rendered minus neutral, IOD."""
        return self.rendered - self.neutral

    @property
    def passed(self) -> bool | None:
        return None if self.requirement is None else self.requirement.passes(self.change)


@dataclass(frozen=True)
class OwnVerdict:
    """A unit's ``[unit.own_check]`` verdict: the warp's own motion, judged without a
    detector (:func:`elasticgl.face.action_units.with_own_checks`), in place of dlib's
    reading of ``measures``."""

    unit: str
    measures: tuple[str, ...]
    passed: bool
    text: str


@dataclass(frozen=True)
class CheckReport:
    """The manipulation check of one render: a row per measure, and the overall verdict."""

    rows: tuple[CheckRow, ...]
    preset: str | None = None
    #: what the render was built from (:meth:`elasticgl.expression.Provenance.to_dict`),
    #: when the check follows a render (``render --check``); None for two image files
    provenance: Mapping[str, Any] | None = None
    #: its one-line form (:meth:`elasticgl.expression.Provenance.describe`)
    expression: str | None = None
    #: the units' own checks, each judging its measures in place of the rows' (dlib's)
    own: tuple[OwnVerdict, ...] = ()

    @property
    def own_measures(self) -> frozenset[str]:
        """The measures an own check judges (their rows are dlib's reading, shown beside)."""
        return frozenset(m for o in self.own for m in o.measures)

    @property
    def passed(self) -> bool:
        """True when every constrained measure passes (vacuously with no requirements),
        a measure an own check judges by that check."""
        return not self.failures and all(o.passed for o in self.own)

    @property
    def dlib_passed(self) -> bool:
        """The verdict of the re-detected landmarks alone (the rows), own checks aside."""
        return all(row.passed is not False for row in self.rows)

    @property
    def failures(self) -> tuple[CheckRow, ...]:
        """The failing rows that no own check judges."""
        judged = self.own_measures
        return tuple(r for r in self.rows if r.passed is False and r.measure not in judged)

    def row(self, measure_name: str) -> CheckRow:
        """The row of one measure."""
        return next(r for r in self.rows if r.measure == measure_name)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict: preset, passed, one entry per measure and, after a render,
        ``provenance``: what it was built from."""
        out: dict[str, Any] = {
            "preset": self.preset,
            "passed": self.passed,
            "units": "IOD",
            "measures": {
                r.measure: {
                    "neutral": round(r.neutral, 5),
                    "rendered": round(r.rendered, 5),
                    "change": round(r.change, 5),
                    "required": None if r.requirement is None else r.requirement.amount,
                    "passed": r.passed,
                }
                for r in self.rows
            },
        }
        if self.own:
            out["dlib_passed"] = self.dlib_passed
            out["own_check"] = [
                {"unit": o.unit, "measures": list(o.measures), "passed": o.passed, "text": o.text}
                for o in self.own
            ]
        if self.provenance is not None:
            out["provenance"] = dict(self.provenance)
        return out

    def format_table(self) -> str:
        """The report as an aligned text table with a last line giving the verdict."""
        head = f"{'measure (IOD)':<24} {'neutral':>8} {'rendered':>8} {'change':>8}  required   "
        lines = [f"rendered from {self.expression}"] if self.expression else []
        lines.append(head.rstrip())
        judged = self.own_measures
        for r in self.rows:
            want = "" if r.requirement is None else r.requirement.wanted
            verdict = {None: "", True: "pass", False: "FAIL"}[r.passed]
            if r.measure in judged and verdict:
                verdict = f"dlib {verdict.lower()} (judged by the warp's own motion, below)"
            lines.append(
                f"{r.measure:<24} {r.neutral:8.3f} {r.rendered:8.3f} {r.change:+8.3f}  "
                f"{want:<9}  {verdict}".rstrip()
            )
        for o in self.own:
            lines.append(f"{o.unit} own check: {o.text}  {'pass' if o.passed else 'FAIL'}")
        n = sum(r.requirement is not None for r in self.rows)
        name = f"preset {self.preset}: " if self.preset else ""
        beside = ""
        if self.own:
            beside = f"; dlib alone: {'pass' if self.dlib_passed else 'FAIL'}"
        if n == 0:
            lines.append(f"{name}no requirements: nothing to pass or fail")
        elif self.passed:
            lines.append(f"{name}PASS ({n} of {n} requirements{beside})")
        else:
            failed = {o_m for o in self.own if not o.passed for o_m in o.measures}
            failed |= {r.measure for r in self.failures}
            bad = sum(r.requirement is not None and r.measure in failed for r in self.rows)
            lines.append(f"{name}FAIL ({bad} of {n} requirements not met{beside})")
        return "\n".join(lines)


def check_expression(
    neutral: np.ndarray,
    rendered: np.ndarray,
    requirements: tuple[Requirement, ...] = (),
    *,
    preset: str | None = None,
) -> CheckReport:
    """Compare the measures of a neutral face and its render against requirements.

    Parameters
    ----------
    neutral, rendered : (68, 2) landmarks of the input face and of the rendered one
    requirements : from a preset's ``[check]`` table (:func:`parse_check`)
    preset : its name, for the report

    Returns
    -------
    CheckReport with one row per measure of :data:`MEASURES`.
    """
    before, after = measure(neutral), measure(rendered)
    wanted = {r.measure: r for r in requirements}
    rows = tuple(CheckRow(m, before[m], after[m], wanted.get(m)) for m in MEASURES)
    return CheckReport(rows, preset)


# --------------------------------------------------------------------------- input state


#: The measures of a neutral face at rest (IOD): the means over the neutral development
#: portraits and the bundled Hopper portrait, detected with dlib. :func:`expression_state`
#: compares a face with them.
NEUTRAL_REFERENCE: dict[str, float] = {
    "mouth_corner_rise": 0.0,
    "mouth_opening": 0.0,
    "brow_inner_height": 0.31,
}
#: How far from :data:`NEUTRAL_REFERENCE` a face may be and still count as neutral (IOD).
#: About twice the spread (standard deviation) between those neutral portraits; a smiling
#: face with teeth showing lies 0.16-0.20 above the reference in corner rise and opening.
NEUTRAL_TOLERANCE: dict[str, float] = {
    "mouth_corner_rise": 0.09,
    "mouth_opening": 0.08,
    "brow_inner_height": 0.12,
}


def expression_state(points: np.ndarray) -> list[str]:
    """How a face departs from a neutral one, as short phrases (empty: neutral).

    Looks at the mean corner rise (a smile), the inner lips' gap (an open mouth) and the
    mean inner brow height (raised brows), against :data:`NEUTRAL_REFERENCE` with the
    margins :data:`NEUTRAL_TOLERANCE`. Each phrase names the measure, e.g.
    ``"mouth corners raised (+0.11 IOD)"``.
    """
    m = measure(points)
    rise = (m["mouth_corner_rise_right"] + m["mouth_corner_rise_left"]) / 2
    brows = (m["brow_inner_height_right"] + m["brow_inner_height_left"]) / 2
    found: list[str] = []
    d = rise - NEUTRAL_REFERENCE["mouth_corner_rise"]
    if d > NEUTRAL_TOLERANCE["mouth_corner_rise"]:
        found.append(f"mouth corners raised ({d:+.2f} IOD, smiling?)")
    d = m["mouth_opening"] - NEUTRAL_REFERENCE["mouth_opening"]
    if d > NEUTRAL_TOLERANCE["mouth_opening"]:
        found.append(f"mouth open ({d:+.2f} IOD)")
    d = brows - NEUTRAL_REFERENCE["brow_inner_height"]
    if d > NEUTRAL_TOLERANCE["brow_inner_height"]:
        found.append(f"brows raised ({d:+.2f} IOD)")
    return found


# --------------------------------------------------------------------------- pose

#: Jaw contour landmarks of each side whose distance from the nose line is the half-width:
#: cheek to jaw (1-5 on the subject's right, 11-15 on the left).
JAW_RIGHT: tuple[int, ...] = (1, 2, 3, 4, 5)
JAW_LEFT: tuple[int, ...] = (11, 12, 13, 14, 15)
#: Above this estimated yaw (degrees) placing a preset warns.
YAW_WARN_DEGREES = 30.0
#: Below this estimated yaw (degrees) a face counts as frontal: no pose scaling at all, so
#: the small left-right asymmetry of a frontal face is not mistaken for a turn. Scaling
#: fades in linearly up to :data:`YAW_FULL_DEGREES`.
YAW_FRONTAL_DEGREES = 5.0
YAW_FULL_DEGREES = 10.0
#: Bounds of the per-side scale.
SIDE_SCALE_RANGE = (0.4, 1.6)


@dataclass(frozen=True)
class Pose:
    """A face's left-right turn estimated from its landmarks (see :func:`estimate_pose`).

    Attributes
    ----------
    yaw : degrees; > 0 when the subject's right half (image left) is the wider, nearer one
    half_right, half_left : each side's half-width of the face, IOD
    scale_right, scale_left : the factor for horizontal lengths on each side (1 on a
        frontal face)
    """

    yaw: float
    half_right: float
    half_left: float
    scale_right: float
    scale_left: float

    def scale_at(self, x: float) -> float:
        """The horizontal scale at canonical x (IOD): a side's scale beyond 0.25 IOD from
        the midline, blended linearly to 1 on it."""
        side = self.scale_right if x < 0 else self.scale_left
        w = min(1.0, abs(x) / 0.25)
        return 1.0 + w * (side - 1.0)


def estimate_pose(points: np.ndarray) -> Pose:
    """Estimate how far a face is turned, and the per-side scale of pushes.

    The half-width of each side is the mean distance, in the eye frame, from the nose line
    (through the nose bridge top 27 and the nose base 33) to that side's jaw contour
    (:data:`JAW_RIGHT`, :data:`JAW_LEFT`). Modelling the face as a cylinder whose jaw contour is
    its silhouette, a turn by ``yaw`` makes them ``R (1 + sin yaw)`` and ``R (1 - sin yaw)``
    about a nose at ``R sin yaw``; the ratio gives ``tan(yaw) = (hr - hl) / (hr + hl)``
    (a rough estimate: about 35 degrees for a head turned by 30-35).

    The scale of a side is ``sqrt(h_side / mean(hr, hl))`` (clamped to
    :data:`SIDE_SCALE_RANGE`): the square root because a feature between the nose line
    and the contour (mouth, eye) foreshortens about half as much, in the log, as the
    contour (the mouth's two halves measure a ratio about the square root of the jaw's on
    the development faces). Below :data:`YAW_FRONTAL_DEGREES` both scales are exactly 1.
    """
    p, _iod = _eye_frame(points)
    a, b = p[27], p[33]
    along = b - a
    norm = float(math.hypot(*along))
    if not norm > 0:
        raise ValueError("the nose line is degenerate (landmarks 27 and 33 coincide)")
    normal = np.array([along[1], -along[0]]) / norm
    half_right = float(np.mean(np.abs((p[list(JAW_RIGHT)] - a) @ normal)))
    half_left = float(np.mean(np.abs((p[list(JAW_LEFT)] - a) @ normal)))
    total = half_right + half_left
    if not total > 0:
        return Pose(0.0, half_right, half_left, 1.0, 1.0)
    yaw = math.degrees(math.atan((half_right - half_left) / total))
    span = YAW_FULL_DEGREES - YAW_FRONTAL_DEGREES
    fade = min(1.0, max(0.0, (abs(yaw) - YAW_FRONTAL_DEGREES) / span))
    lo, hi = SIDE_SCALE_RANGE
    scales = []
    for half in (half_right, half_left):
        raw = min(hi, max(lo, math.sqrt(half / (total / 2))))
        scales.append(1.0 + fade * (raw - 1.0))
    return Pose(yaw, half_right, half_left, scales[0], scales[1])

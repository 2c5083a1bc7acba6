"""The ``[[vector]]`` tables of the preset format: anchors and preset vectors from TOML.

:func:`parse_anchor` and :func:`parse_vector` read the forms docs/presets.md describes
(:mod:`elasticgl.face.preset_format` has the whole file format). They are shared by the
presets and the action units (:mod:`elasticgl.face.action_units`), which sit between
this module and the preset files that may be written as units.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from elasticgl.errors import UserError
from elasticgl.face.landmarks import N_LANDMARKS
from elasticgl.face.preset_model import Anchor, PresetVector
from elasticgl.io.tomlfile import check_keys, get_number

VECTOR_KEYS = (
    "anchor",
    "offset",
    "angle",
    "toward",
    "toward_offset",
    "sigma",
    "sigma_q",
    "d0",
    "goal",
    "goal_offset",
    "reach",
    "max_d0",
    "mirror",
    "label",
    "side",
    "open_only",
    "creases",
)

#: The most a vector's ``creases`` strength may be (as a preset's).
MAX_VECTOR_CREASES = 4.0


def _index(value: Any, *, where: str, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise UserError(f"{where}: '{key}' landmark index must be an integer 0-67, got {value!r}")
    if not 0 <= value < N_LANDMARKS:
        raise UserError(
            f"{where}: '{key}' landmark index {value} is out of range (0-{N_LANDMARKS - 1})"
        )
    return value


def parse_anchor(value: Any, *, where: str, key: str = "anchor") -> Anchor:
    """An anchor from its TOML form: an index, a list of indices, or ``{index = weight}``."""
    if isinstance(value, list):
        if not value:
            raise UserError(f"{where}: '{key}' must list at least one landmark index")
        indices = [_index(v, where=where, key=key) for v in value]
        return Anchor(tuple((i, 1.0 / len(indices)) for i in indices))
    if isinstance(value, dict):
        if not value:
            raise UserError(f"{where}: '{key}' must give at least one landmark = weight")
        pairs: list[tuple[int, float]] = []
        for text, weight in value.items():
            try:
                index = int(text)
            except ValueError:
                raise UserError(
                    f"{where}: '{key}' keys must be landmark indices 0-67, got {text!r}"
                ) from None
            _index(index, where=where, key=key)
            if isinstance(weight, bool) or not isinstance(weight, (int, float)):
                raise UserError(
                    f"{where}: '{key}' weight of landmark {index} must be a number, got {weight!r}"
                )
            if not math.isfinite(weight):
                raise UserError(f"{where}: '{key}' weight of landmark {index} must be finite")
            pairs.append((index, float(weight)))
        total = sum(w for _, w in pairs)
        if not total > 0:
            raise UserError(f"{where}: '{key}' weights must sum to more than 0, got {total:g}")
        if abs(total - 1.0) <= 1e-12:  # already normalised: keep the weights as written
            return Anchor(tuple(pairs))
        return Anchor(tuple((i, w / total) for i, w in pairs))
    return Anchor.of(_index(value, where=where, key=key))


#: The largest length a preset may give, in IOD (sigma, d0, offsets): ten interocular
#: distances is several faces wide, so anything larger is a typo, not an expression.
MAX_FACE_UNITS = 10.0


def _offset(table: Mapping[str, Any], key: str, *, where: str) -> tuple[float, float]:
    if key not in table:
        return (0.0, 0.0)
    value = table[key]
    if (
        not isinstance(value, list)
        or len(value) != 2
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise UserError(f"{where}: '{key}' must be [dx, dy] in IOD units, got {value!r}")
    dx, dy = float(value[0]), float(value[1])
    if not (math.isfinite(dx) and math.isfinite(dy)):
        raise UserError(f"{where}: '{key}' must be finite, got {value!r}")
    if max(abs(dx), abs(dy)) > MAX_FACE_UNITS:
        raise UserError(
            f"{where}: '{key}' must be within {MAX_FACE_UNITS:g} IOD of its anchor, got {value!r}"
        )
    return (dx, dy)


def _bool(table: Mapping[str, Any], key: str, *, where: str) -> bool:
    value = table.get(key, False)
    if not isinstance(value, bool):
        raise UserError(f"{where}: '{key}' must be true or false, got {value!r}")
    return value


def _label(table: Mapping[str, Any], *, where: str) -> str | None:
    value = table.get("label")
    if value is not None and (not isinstance(value, str) or "\n" in value):
        raise UserError(f"{where}: 'label' must be a one-line string, got {value!r}")
    return value


def _side(table: Mapping[str, Any], *, where: str) -> str | None:
    value = table.get("side")
    if value is not None and value not in ("upper", "lower", "both"):
        raise UserError(f'{where}: \'side\' must be "upper", "lower" or "both", got {value!r}')
    return value


def parse_vector(table: Any, *, where: str) -> PresetVector:
    """One ``[[vector]]`` table to a :class:`PresetVector`; errors name ``where``."""
    if not isinstance(table, dict):
        raise UserError(f"{where}: must be a table, got {table!r}")
    check_keys(table, VECTOR_KEYS, where=where)
    if "anchor" not in table:
        raise UserError(f"{where}: missing key 'anchor' (a landmark index 0-67 or a mix)")
    anchor = parse_anchor(table["anchor"], where=where)
    offset = _offset(table, "offset", where=where)
    sigma = get_number(table, "sigma", where=where, exclusive_minimum=0.0, maximum=MAX_FACE_UNITS)
    has_goal = "goal" in table
    if has_goal == ("d0" in table):
        raise UserError(f"{where}: give exactly one of 'd0' (IOD) and 'goal' (an anchor to reach)")
    for key in ("goal_offset", "reach", "max_d0"):
        if key in table and not has_goal:
            raise UserError(f"{where}: '{key}' needs 'goal'")
    d0 = (
        None
        if has_goal
        else get_number(table, "d0", where=where, minimum=0.0, maximum=MAX_FACE_UNITS)
    )
    goal = parse_anchor(table["goal"], where=where, key="goal") if has_goal else None
    reach = get_number(
        table, "reach", where=where, default=1.0, exclusive_minimum=0.0, maximum=MAX_FACE_UNITS
    )
    max_d0 = (
        get_number(table, "max_d0", where=where, exclusive_minimum=0.0, maximum=MAX_FACE_UNITS)
        if "max_d0" in table
        else None
    )
    sigma_q = (
        get_number(table, "sigma_q", where=where, exclusive_minimum=0.0, maximum=MAX_FACE_UNITS)
        if "sigma_q" in table
        else None
    )
    has_toward, has_angle = "toward" in table, "angle" in table
    if has_toward and has_angle:
        raise UserError(f"{where}: give only one of 'angle' (degrees) and 'toward' (an anchor)")
    if not (has_toward or has_angle or has_goal):
        raise UserError(f"{where}: give a direction: 'angle' (degrees) or 'toward' (an anchor)")
    if "toward_offset" in table and not has_toward:
        raise UserError(f"{where}: 'toward_offset' needs 'toward'")
    angle = get_number(table, "angle", where=where) if has_angle else None
    toward = parse_anchor(table["toward"], where=where, key="toward") if has_toward else None
    vector = PresetVector(
        anchor=anchor,
        sigma=sigma,
        d0=d0,
        offset=offset,
        angle=angle,
        toward=toward,
        toward_offset=_offset(table, "toward_offset", where=where),
        sigma_q=sigma_q,
        goal=goal,
        goal_offset=_offset(table, "goal_offset", where=where),
        reach=reach,
        max_d0=max_d0,
        mirror=_bool(table, "mirror", where=where),
        label=_label(table, where=where),
        side=_side(table, where=where),
        open_only=_bool(table, "open_only", where=where),
        creases=get_number(
            table, "creases", where=where, default=1.0, minimum=0.0, maximum=MAX_VECTOR_CREASES
        ),
    )
    if toward is not None:
        from elasticgl.face.frame import CANONICAL_SHAPE

        for v in vector.expanded():
            assert v.toward is not None
            gap = (v.toward.position(CANONICAL_SHAPE) + np.array(v.toward_offset)) - (
                v.anchor.position(CANONICAL_SHAPE) + np.array(v.offset)
            )
            if math.hypot(*gap) < 1e-6:
                raise UserError(
                    f"{where}: 'toward' (+ 'toward_offset') is the vector's own point; "
                    "it must give a direction"
                )
    return vector

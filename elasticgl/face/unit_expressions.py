"""Action units as expressions: compose unit codes into a preset, and find the units nearest
a preset (:mod:`elasticgl.face.action_units` holds the units; this module joins them to
:class:`~elasticgl.face.presets.Preset`)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from elasticgl.face.action_units import (
    Side,
    UnitLibrary,
    UnitSpec,
    composed_check,
    composed_mouth,
    composed_vectors,
    format_units,
    load_library,
    parse_units,
)
from elasticgl.face.measures import Requirement
from elasticgl.face.mouth_spec import PresetMouth
from elasticgl.face.preset_format import preset_of_units
from elasticgl.face.presets import Preset


def compose(
    specs: Sequence[UnitSpec],
    *,
    library: UnitLibrary | None = None,
    name: str | None = None,
    description: str | None = None,
) -> Preset:
    """The expression of ``specs`` as a :class:`~elasticgl.face.presets.Preset`.

    Its vectors are :func:`~elasticgl.face.action_units.composed_vectors`, its ``[check]``
    :func:`~elasticgl.face.action_units.composed_check`; it has no detail. Place it with
    ``.place(landmarks)`` as any preset. ``units`` holds the codes; with the bundled
    library this is :func:`elasticgl.face.presets.units_preset`.
    """
    lib = load_library() if library is None else library
    return preset_of_units(specs, lib, name=name, description=description)


# --------------------------------------------------------------------------- nearest units


def _probe_points() -> np.ndarray:
    """Points of the canonical face (IOD 1) where fields are compared: a grid over the face."""
    ys, xs = np.mgrid[-0.8:2.01:0.04, -1.2:1.21:0.04]
    return np.stack([xs.ravel(), ys.ravel()], axis=1)


#: Each library's unit fields on the probe grid: id -> (library, columns, basis).
_BASES: dict[int, tuple[UnitLibrary, tuple[UnitSpec, ...], np.ndarray]] = {}


def nearest_units(
    preset: Preset,
    *,
    library: UnitLibrary | None = None,
    least: float = 0.1,
) -> tuple[tuple[UnitSpec, ...], float]:
    """The action units whose sum comes nearest ``preset``: (units, relative residual).

    Both are placed on the canonical face (:data:`elasticgl.face.frame.CANONICAL_SHAPE`,
    100 px between the eyes); their displacement fields are compared on a grid over the
    face. The intensities, each side of a two-sided unit on its own, are the bounded least
    squares fit in [0, 1] (accelerated projected gradient); a unit under ``least`` is left
    out and two sides within 0.1 of each other are given as one code. The residual is the
    RMS of what the units leave unexplained over the RMS of the preset's field (0: exact;
    composition rules are not applied in the fit). Goal vectors are placed on the canonical
    (neutral) face.
    """
    from elasticgl.core.reference import displacement
    from elasticgl.face.frame import CANONICAL_SHAPE

    lib = load_library() if library is None else library
    face = CANONICAL_SHAPE * 100.0 + 400.0
    probe = _probe_points() * 100.0 + 400.0

    def field(p: Preset) -> np.ndarray:
        controls = p.place(face, pose=False, use_detail=False).controls
        return displacement(probe, controls).ravel() if controls else np.zeros(probe.size)

    with np.errstate(under="ignore"):
        target = field(preset)
    norm = float(np.sqrt(np.mean(target**2)))
    if norm == 0.0:
        return (), 0.0
    key = id(lib)
    if key not in _BASES or _BASES[key][0] is not lib:
        columns: list[UnitSpec] = []
        for unit in lib:
            sides: tuple[Side | None, ...] = (None,) if unit.unsided else ("R", "L")
            columns.extend(UnitSpec(unit.number, s) for s in sides)
        with np.errstate(under="ignore"):
            stacked = np.stack([field(compose([c], library=lib)) for c in columns], axis=1)
        _BASES[key] = (lib, tuple(columns), stacked)
    _, columns_t, basis = _BASES[key]
    columns = list(columns_t)
    with np.errstate(under="ignore"):  # far Gaussian tails underflow to 0: harmless
        gram, rhs = basis.T @ basis, basis.T @ target
        step = 1.0 / float(np.linalg.eigvalsh(gram)[-1])
        x = y = np.zeros(len(columns))
        t = 1.0
        for _ in range(5000):  # accelerated projected gradient (FISTA), x in [0, 1]
            x_next = np.clip(y - step * (gram @ y - rhs), 0.0, 1.0)
            t_next = (1.0 + math.sqrt(1.0 + 4.0 * t * t)) / 2.0
            y = x_next + ((t - 1.0) / t_next) * (x_next - x)
            x, t = x_next, t_next
        residual = float(np.sqrt(np.mean((basis @ x - target) ** 2))) / norm
    found: dict[int, dict[Side | None, float]] = {}
    for spec, value in zip(columns, x, strict=True):
        if value >= least:
            found.setdefault(spec.number, {})[spec.side] = float(value)
    out: list[UnitSpec] = []
    for number, sides_found in found.items():
        r, l = sides_found.get("R"), sides_found.get("L")
        if None in sides_found:
            out.append(UnitSpec(number, None, round(sides_found[None], 2)))
        elif r is not None and l is not None and abs(r - l) <= 0.1:
            out.append(UnitSpec(number, None, round((r + l) / 2, 2)))
        else:
            out.extend(UnitSpec(number, s, round(v, 2)) for s, v in sides_found.items())
    return tuple(out), residual


# --------------------------------------------------------------------------- units on a preset


def merge_units(base: Sequence[UnitSpec], extra: Sequence[UnitSpec]) -> tuple[UnitSpec, ...]:
    """``base`` with ``extra`` on top: a unit of ``extra`` replaces that unit of ``base`` on
    its side (``--au 12:0.5`` on happy sets its 12 to 0.5; ``--au L12:0`` keeps the right
    side's 12 and takes the left one away); the other units of ``extra`` are added."""
    out: list[UnitSpec] = []
    for spec in base:
        over = [e for e in extra if e.number == spec.number]
        if not over:
            out.append(spec)
            continue
        sides = {e.side for e in over}
        if None in sides:
            continue  # replaced on both sides
        if spec.side is None:  # split a two-sided unit: keep the side not overridden
            out.extend(
                UnitSpec(spec.number, s, spec.intensity) for s in ("R", "L") if s not in sides
            )
        elif spec.side not in sides:
            out.append(spec)
    return (*out, *extra)


def with_units(
    preset: Preset | None,
    codes: Sequence[str],
    *,
    library: UnitLibrary | None = None,
) -> Preset:
    """The expression of ``preset`` with the action units ``codes`` on top (``--au``).

    - No preset: the units alone (:func:`compose`).
    - A preset written as units (``units = [...]``): one composition of its units merged
      with ``codes`` (:func:`merge_units`: a unit given again replaces the preset's on its
      side), the composition rules applied across both, then the preset's own vectors. Its
      ``[check]`` and the added units' checks apply when the codes only add units; when
      they change one of its units the check is the units' own
      (:func:`~elasticgl.face.action_units.composed_check`).
    - The mouth: the preset's (its ``[mouth]`` table, or its units' opening) and the added
      units' opening make one jaw, the larger drop (the interior's source is the preset's).
    - Any other preset: its vectors and the units' vectors summed (no rule can apply: its
      vectors name no features); its check and the units' checks.

    Raises
    ------
    UserError
        A code is malformed, unknown, out of range, or repeats a unit (``--au``).
    """
    from dataclasses import replace

    lib = load_library() if library is None else library
    extra = parse_units(codes, library=lib)
    if preset is None:
        return compose(extra, library=lib)
    own = preset.vectors[preset.unit_vectors :]
    if preset.units:
        base = parse_units(preset.units, library=lib, where=f"preset {preset.name}: units")
        merged = merge_units(base, extra)
        vectors = composed_vectors(merged, lib)
        changed = any(e.number in {b.number for b in base} for e in extra)
        if changed:
            check = composed_check(merged, lib)
        else:
            check = _merged_check(preset.check, composed_check(extra, lib))
    else:
        merged = tuple(extra)
        vectors = composed_vectors(merged, lib)
        check = _merged_check(preset.check, composed_check(merged, lib))
    return replace(
        preset,
        mouth=_merged_mouth(preset.mouth, composed_mouth(extra, lib)),
        name=f"{preset.name}+AU{format_units(extra)}",
        vectors=vectors + own,
        check=check,
        units=tuple(s.code for s in merged),
        unit_vectors=len(vectors),
        path=None,
    )


def _merged_check(
    first: Sequence[Requirement], second: Sequence[Requirement]
) -> tuple[Requirement, ...]:
    """Requirements of both; a measure they ask to move opposite ways is dropped."""
    out: dict[str, Requirement] = {r.measure: r for r in first}
    dropped: set[str] = set()
    for r in second:
        old = out.get(r.measure)
        if old is not None and (old.amount > 0) != (r.amount > 0):
            dropped.add(r.measure)
        elif old is None or abs(r.amount) > abs(old.amount):
            out[r.measure] = r
    return tuple(r for m, r in out.items() if m not in dropped)


def _merged_mouth(own: PresetMouth | None, added: PresetMouth | None) -> PresetMouth | None:
    """One mouth of a preset's and added units': the larger jaw drop and least gap, the
    preset's closing of an open start and its source."""
    if own is None or added is None:
        return own if added is None else added
    return PresetMouth(
        jaw=max(own.jaw, added.jaw),
        source=own.source,
        gap=max(own.gap, added.gap),
        close=own.close,
    )

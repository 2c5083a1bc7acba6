"""FACS action units as landmark-anchored vectors, and their composition into an expression.

The Facial Action Coding System (Ekman and Friesen) describes a face by its action units
(AU): AU12 lip corner puller, AU4 brow lowerer, ... each with an intensity from A (trace)
to E (maximum). The bundled library (``presets/action_units/action_units.toml``, read by
:func:`load_library`) gives each unit as preset vectors
(:class:`~elasticgl.face.preset_model.PresetVector`, the ``[[vector]]`` format of
docs/presets.md) written for both sides of the face, and
:func:`elasticgl.face.unit_expressions.compose` turns a list of unit codes into an
ordinary :class:`~elasticgl.face.presets.Preset` that places like any other.

Unit codes (:func:`parse_unit`): ``12``, ``AU12``, ``12C`` or ``12:0.6`` (an intensity as
a FACS letter, A = 0.2, B = 0.4, C = 0.6, D = 0.8, E = 1.0, or a number in [0, 1]),
``R12`` / ``L14:0.3`` (the subject's right or left side only: the right side is on the
image's left).

The library file (TOML, UTF-8)::

    version = 1

    [[unit]]
    number = 12
    name = "Lip Corner Puller"
    region = "mouth"                  # where it acts, one word or two
    moves = "lip corners up and out"  # what moves, one line
    # sides = "one"                   # a one-sided unit (46 wink): written for the
                                      #   subject's right; plain 46 is R46; or "none":
                                      #   no L/R codes (gaze: both eyes turn together)
    [[unit.vector]]                   # the [[vector]] keys of a preset, plus:
    feature = "mouth_corner"          #   which feature it moves (composition rules)
    anchor = 48
    ...
    [unit.check]                      # what `elasticgl check` must see move at E
    mouth_corner_rise = 0.03
    # [unit.own_check]                # what the warp's own motion must do at E, where
    # eye_aperture = -0.05            #   dlib misreads the unit (the lids): the [check]
    # opening_shown = 0.6             #   keys on the moved landmarks, and the largest
                                      #   share of each eye opening still shown
                                      #   (elasticgl.face.unit_measures)
    # [unit.mouth]                    # a unit that opens the mouth (25, 26, 27):
    # jaw = 0.2                       #   the jaw drop at E, IOD (docs/mouth.md)

    [[rule]]                          # two units acting on one feature
    units = [5, 43]
    feature = "upper_lid"
    mode = "opposed"                  # sum | opposed | first | max
    why = "one line"

Composition (:func:`composed_vectors`): the units' displacements add (docs/method.md 4.8), each
vector's d0 (or a goal vector's reach and max_d0) times its unit's intensity, except on a
feature named by a rule whose two units are both present, per side of the face:

- ``sum``: they add (stated, so a reader knows it was meant);
- ``opposed``: antagonists (AU5 raises the upper lid, AU43 lowers it): the stronger acts
  on the feature at the difference of the intensities, the weaker not at all;
- ``first``: the first unit of the rule moves the feature, the other's vectors on it are
  dropped (AU5 and AU7: the upper lid is AU5's, AU7 keeps the lower lid);
- ``max``: two units that do the same thing (AU43, AU45): only the stronger acts on it.

A unit with a ``[unit.mouth]`` table opens the mouth (docs/mouth.md): with it its vectors
move the side of the mouth seam their anchors say, and the composition drops the jaw by the
largest of the units' ``jaw`` times its intensity (one jaw; :func:`composed_mouth`).

A unilateral code (``R12``) keeps a mirrored vector's own side (``L``: its twin, by
:meth:`~elasticgl.face.presets.PresetVector.mirrored`), a vector on the midline at half
its d0, and drops vectors written for the other side only.
"""

from __future__ import annotations

import functools
import math
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal


import numpy as np

from elasticgl.core.controls import ControlVector
from elasticgl.errors import UserError
from elasticgl.face.measures import (
    DIRECTION_MIN,
    CheckReport,
    OwnVerdict,
    Requirement,
    parse_check,
)
from elasticgl.face.mouth_spec import PresetMouth, parse_mouth
from elasticgl.face.preset_model import Preset, PresetVector
from elasticgl.face.unit_measures import NO_OWN_CHECK, OwnCheck, parse_own_check
from elasticgl.face.vector_format import parse_vector
from elasticgl.io.tomlfile import check_keys, load_toml
from elasticgl.resources import preset_dir

#: The library file format version this module reads.
LIBRARY_VERSION = 1
#: The bundled library, relative to the presets folder (a subfolder: not a preset).
LIBRARY_FILE = Path("action_units") / "action_units.toml"
#: FACS intensity letters and the intensity each stands for.
INTENSITY_LETTERS: dict[str, float] = {"A": 0.2, "B": 0.4, "C": 0.6, "D": 0.8, "E": 1.0}
#: Composition modes of a ``[[rule]]``.
RULE_MODES = ("sum", "opposed", "first", "max")
#: A vector whose point lies within this distance of the midline (IOD) is a midline vector.
MIDLINE_IOD = 0.05
#: Below this intensity a unit's check asks for nothing (its change is within the
#: detector's noise, docs/presets.md).
CHECK_MIN_INTENSITY = 0.4

Side = Literal["L", "R"]
TOP_KEYS = ("version", "unit", "rule")
UNIT_KEYS = ("number", "name", "region", "moves", "sides", "vector", "check", "own_check", "mouth")
RULE_KEYS = ("units", "feature", "mode", "why")

_CODE = re.compile(r"^(?:AU)?([LR])?(\d{1,3})([A-E])?$", re.IGNORECASE)


# --------------------------------------------------------------------------- the library


@dataclass(frozen=True)
class ActionUnit:
    """One action unit: its FACS number and name, and its vectors (both sides).

    Attributes
    ----------
    number, name : the FACS number and name (``12``, ``"Lip Corner Puller"``)
    region : where it acts (``"mouth"``); moves : what moves, one line
    vectors : the vectors at intensity E, as written (``mirror`` not expanded)
    features : the feature each vector moves (None: no composition rule applies)
    check : what ``elasticgl check`` must see change at intensity E, both sides
    one_sided : a unit that acts on one side only (46 wink), written for the right
    unsided : a unit without L/R codes (gaze: both eyes turn together)
    mouth : its ``[unit.mouth]`` table (a unit that opens the mouth), else None
    own_check : its ``[unit.own_check]``: what the warp's own motion must do at E where
        dlib's re-detection misreads the unit (the closed eyes;
        :mod:`elasticgl.face.unit_measures`), else empty
    """

    number: int
    name: str
    region: str
    moves: str
    vectors: tuple[PresetVector, ...]
    features: tuple[str | None, ...]
    check: tuple[Requirement, ...] = ()
    one_sided: bool = False
    unsided: bool = False
    mouth: PresetMouth | None = None
    own_check: OwnCheck = NO_OWN_CHECK

    def sided(self, side: Side | None) -> list[tuple[PresetVector, str | None, str]]:
        """(vector, feature, side of the face) for the unit on ``side`` (None: both).

        The side of a vector is ``"R"``, ``"L"`` or ``"M"`` (midline), from where its point
        lies on the canonical face. A one-side code of a two-sided unit keeps that side's
        vectors and the midline ones at half their d0; ``L`` is the mirror image of ``R``.
        """
        if self.one_sided and side is None:
            side = "R"
        expanded = [
            (v, feature, _side_of(v))
            for vector, feature in zip(self.vectors, self.features, strict=True)
            for v in vector.expanded()
        ]
        if side is None or (self.one_sided and side == "R"):
            return expanded
        if self.one_sided:
            return [(v.mirrored(), f, _mirror_side(w)) for v, f, w in expanded]
        right = [(v if w == "R" else _scaled(v, 0.5), f, w) for v, f, w in expanded if w != "L"]
        if side == "R":
            return right
        return [(v.mirrored(), f, _mirror_side(w)) for v, f, w in right]

    def requirements(self, side: Side | None) -> tuple[Requirement, ...]:
        """The check on ``side`` only (None: both sides).

        A one-side code keeps its side's measures of a pair and drops the unsided ones
        (a mouth widened on one side only changes its width by about half).
        """
        if self.one_sided or side is None:
            if not self.one_sided or side in (None, "R"):
                return self.check
            return tuple(replace(r, measure=_mirror_measure(r.measure)) for r in self.check)
        keep = "_right" if side == "R" else "_left"
        return tuple(r for r in self.check if r.measure.endswith(keep))

    def own_requirements(self, side: Side | None) -> OwnCheck:
        """The ``[unit.own_check]`` on ``side`` only (None: both sides), as
        :meth:`requirements` takes the check."""
        if self.one_sided:
            return self.own_check.mirrored() if side == "L" else self.own_check
        if side is None:
            return self.own_check
        return self.own_check.only("right" if side == "R" else "left")

    @property
    def code(self) -> str:
        return f"AU{self.number}"


@dataclass(frozen=True)
class CompositionRule:
    """A ``[[rule]]``: how two units that move one feature combine (module docstring)."""

    units: tuple[int, ...]
    feature: str
    mode: str
    why: str


@dataclass(frozen=True)
class UnitLibrary:
    """The action units of a library file, by number, and its composition rules."""

    units: Mapping[int, ActionUnit]
    rules: tuple[CompositionRule, ...]
    path: Path | None = None

    def unit(self, number: int, *, where: str = "action unit") -> ActionUnit:
        """The unit ``number``, or a one-line error listing the known ones."""
        try:
            return self.units[number]
        except KeyError:
            raise UserError(
                f"{where}: unknown action unit {number} (known: {self.numbers_text()}; "
                "'elasticgl aus' lists them)"
            ) from None

    def numbers_text(self) -> str:
        return ", ".join(str(n) for n in sorted(self.units))

    def __iter__(self) -> Any:
        return iter(self.units[n] for n in sorted(self.units))

    def __len__(self) -> int:
        return len(self.units)


def _side_of(vector: PresetVector) -> str:
    from elasticgl.face.frame import CANONICAL_SHAPE

    x = float(vector.anchor.position(CANONICAL_SHAPE)[0] + vector.offset[0])
    if abs(x) < MIDLINE_IOD:
        return "M"
    return "R" if x < 0 else "L"


def _mirror_measure(name: str) -> str:
    if name.endswith("_right"):
        return name[: -len("_right")] + "_left"
    if name.endswith("_left"):
        return name[: -len("_left")] + "_right"
    return name


def _mirror_side(where: str) -> str:
    return {"R": "L", "L": "R"}.get(where, where)


def _scaled(vector: PresetVector, intensity: float) -> PresetVector:
    """``vector`` at ``intensity`` (> 0): d0 times it, or a goal's reach and max_d0."""
    if vector.goal is None:
        assert vector.d0 is not None
        return replace(vector, d0=vector.d0 * intensity)
    max_d0 = None if vector.max_d0 is None else vector.max_d0 * intensity
    return replace(vector, reach=vector.reach * intensity, max_d0=max_d0)


def _text(table: Mapping[str, Any], key: str, *, where: str) -> str:
    if key not in table:
        raise UserError(f"{where}: missing key '{key}'")
    value = table[key]
    if not isinstance(value, str) or not value.strip() or "\n" in value:
        raise UserError(f"{where}: '{key}' must be a non-empty one-line string, got {value!r}")
    return value


def _number(table: Mapping[str, Any], *, where: str) -> int:
    value = table.get("number")
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 999:
        raise UserError(f"{where}: 'number' must be a FACS unit number 1-999, got {value!r}")
    return value


def parse_unit_table(table: Any, *, where: str) -> ActionUnit:
    """One ``[[unit]]`` table; errors name ``where``."""
    if not isinstance(table, dict):
        raise UserError(f"{where}: must be a table ([[unit]])")
    check_keys(table, UNIT_KEYS, where=where)
    number = _number(table, where=where)
    where = f"{where} (AU{number})"
    sides = table.get("sides", "both")
    if sides not in ("both", "one", "none"):
        raise UserError(f'{where}: \'sides\' must be "both", "one" or "none", got {sides!r}')
    raw = table.get("vector", [])
    if not isinstance(raw, list) or not raw:
        raise UserError(f"{where}: give at least one [[unit.vector]]")
    vectors, features = [], []
    for k, item in enumerate(raw):
        at = f"{where}: vector #{k + 1}"
        if not isinstance(item, dict):
            raise UserError(f"{at}: must be a table, got {item!r}")
        feature = item.get("feature")
        if feature is not None and (not isinstance(feature, str) or not feature.isidentifier()):
            raise UserError(f"{at}: 'feature' must be a name such as upper_lid, got {feature!r}")
        rest = {key: value for key, value in item.items() if key != "feature"}
        vectors.append(parse_vector(rest, where=at))
        features.append(feature)
    check = parse_check(table["check"], where=f"{where}: [check]") if "check" in table else ()
    own = NO_OWN_CHECK
    if "own_check" in table:
        own = parse_own_check(table["own_check"], where=f"{where}: [own_check]")
    mouth = None
    if "mouth" in table:
        mouth = parse_mouth(table["mouth"], where=f"{where}: [mouth]")
        if mouth.source is not None:
            raise UserError(
                f"{where}: [mouth]: a unit takes only 'jaw' (the source is the render's)"
            )
    return ActionUnit(
        number=number,
        name=_text(table, "name", where=where),
        region=_text(table, "region", where=where),
        moves=_text(table, "moves", where=where),
        vectors=tuple(vectors),
        features=tuple(features),
        check=check,
        one_sided=sides == "one",
        unsided=sides == "none",
        mouth=mouth,
        own_check=own,
    )


def _parse_rule(table: Any, units: Mapping[int, ActionUnit], *, where: str) -> CompositionRule:
    if not isinstance(table, dict):
        raise UserError(f"{where}: must be a table ([[rule]])")
    check_keys(table, RULE_KEYS, where=where)
    pair = table.get("units")
    if (
        not isinstance(pair, list)
        or len(pair) < 2
        or not all(isinstance(n, int) and not isinstance(n, bool) for n in pair)
        or len(set(pair)) != len(pair)
    ):
        raise UserError(
            f"{where}: 'units' must list two or more different unit numbers, got {pair!r}"
        )
    for n in pair:
        if n not in units:
            raise UserError(f"{where}: 'units' names AU{n}, which this file does not define")
    feature = _text(table, "feature", where=where)
    for n in pair:
        if feature not in units[n].features:
            raise UserError(f"{where}: AU{n} has no vector with feature {feature!r}")
    mode = table.get("mode")
    if mode not in RULE_MODES:
        raise UserError(f"{where}: 'mode' must be one of {', '.join(RULE_MODES)}, got {mode!r}")
    if mode == "opposed" and len(pair) != 2:
        raise UserError(f"{where}: an 'opposed' rule takes two units, got {pair!r}")
    return CompositionRule(tuple(pair), feature, mode, _text(table, "why", where=where))


def parse_library(data: Mapping[str, Any], *, path: Path) -> UnitLibrary:
    """A :class:`UnitLibrary` from parsed TOML ``data``; errors name ``path``."""
    check_keys(data, TOP_KEYS, where=str(path))
    version = data.get("version")
    if isinstance(version, bool) or version != LIBRARY_VERSION:
        raise UserError(f"{path}: 'version' must be {LIBRARY_VERSION}, got {version!r}")
    raw = data.get("unit", [])
    if not isinstance(raw, list) or not raw:
        raise UserError(f"{path}: give at least one [[unit]]")
    units: dict[int, ActionUnit] = {}
    for k, table in enumerate(raw):
        unit = parse_unit_table(table, where=f"{path}: unit #{k + 1}")
        if unit.number in units:
            raise UserError(f"{path}: unit #{k + 1}: AU{unit.number} is defined twice")
        units[unit.number] = unit
    rules_raw = data.get("rule", [])
    if not isinstance(rules_raw, list):
        raise UserError(f"{path}: 'rule' must be an array of tables ([[rule]])")
    rules = tuple(
        _parse_rule(t, units, where=f"{path}: rule #{k + 1}") for k, t in enumerate(rules_raw)
    )
    return UnitLibrary(units, rules, path)


def library_path() -> Path:
    """The bundled library file."""
    return preset_dir() / LIBRARY_FILE


@functools.lru_cache(maxsize=4)
def _load(path: Path, mtime: float) -> UnitLibrary:
    return parse_library(load_toml(path, what="action unit library"), path=path)


def load_library(path: str | os.PathLike[str] | None = None) -> UnitLibrary:
    """Read an action unit library (default: the bundled one); cached while unchanged."""
    file = library_path() if path is None else Path(path)
    try:
        mtime = file.stat().st_mtime
    except OSError:
        raise UserError(f"{file}: action unit library not found") from None
    return _load(file, mtime)


# --------------------------------------------------------------------------- codes


@dataclass(frozen=True)
class UnitSpec:
    """One unit as asked for: number, side (None: both) and intensity in [0, 1]."""

    number: int
    side: Side | None = None
    intensity: float = 1.0

    @property
    def code(self) -> str:
        """The short FACS code: ``R12A``, ``6C``, ``14:0.3`` (a letter when one fits)."""
        base = f"{self.side or ''}{self.number}"
        for letter, value in INTENSITY_LETTERS.items():
            if math.isclose(self.intensity, value, abs_tol=1e-9):
                return base if letter == "E" else base + letter
        return f"{base}:{self.intensity:g}"

    @property
    def key(self) -> str:
        """The unit without its intensity (``R12``, ``6``): a column or slider name."""
        return f"{self.side or ''}{self.number}"

    def with_intensity(self, intensity: float) -> UnitSpec:
        return replace(self, intensity=_check_intensity(intensity, where=self.key))


def _check_intensity(value: float, *, where: str) -> float:
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise UserError(
            f"{where}: intensity {value:g} is out of range (a number in [0, 1] or a FACS "
            "letter A-E: A=0.2 B=0.4 C=0.6 D=0.8 E=1)"
        )
    return float(value)


def parse_intensity(text: str, *, where: str) -> float:
    """An intensity: a FACS letter A-E or a number in [0, 1]."""
    letter = text.strip().upper()
    if letter in INTENSITY_LETTERS:
        return INTENSITY_LETTERS[letter]
    try:
        value = float(text)
    except ValueError:
        raise UserError(
            f"{where}: intensity {text!r} must be a number in [0, 1] or a FACS letter A-E "
            "(A=0.2 B=0.4 C=0.6 D=0.8 E=1)"
        ) from None
    return _check_intensity(value, where=where)


def parse_unit(text: str, *, library: UnitLibrary | None = None, where: str = "--au") -> UnitSpec:
    """A unit code: ``[AU][L|R]NUMBER[A-E][:INTENSITY]`` (module docstring).

    Raises
    ------
    UserError
        One line naming the code and what is allowed: a malformed code, an unknown unit,
        a side for a unit given as one-sided the other way, an intensity out of [0, 1].
    """
    lib = load_library() if library is None else library
    raw = str(text).strip()
    at = f"{where} {raw}"
    code, _, rest = raw.partition(":")
    match = _CODE.match(code.strip())
    if match is None:
        raise UserError(
            f"{at}: not an action unit code (allowed: [L|R]NUMBER[A-E][:INTENSITY], e.g. 12, "
            f"R12A, 6:C, L14:0.3; units: {lib.numbers_text()})"
        )
    side_text, number_text, letter = match.groups()
    number = int(number_text)
    unit = lib.unit(number, where=at)
    if side_text is not None and unit.unsided:
        raise UserError(f"{at}: AU{number} has no left/right variants (give {number})")
    side: Side | None = None if side_text is None else side_text.upper()  # type: ignore[assignment]
    if letter and rest:
        raise UserError(f"{at}: give the intensity once, as a letter or after ':'")
    intensity = 1.0
    if letter:
        intensity = INTENSITY_LETTERS[letter.upper()]
    elif rest:
        intensity = parse_intensity(rest, where=at)
    return UnitSpec(number, side, intensity)


def parse_units(
    texts: Iterable[str], *, library: UnitLibrary | None = None, where: str = "--au"
) -> tuple[UnitSpec, ...]:
    """Several codes (:func:`parse_unit`); a unit may be named once per side."""
    lib = load_library() if library is None else library
    specs = tuple(parse_unit(t, library=lib, where=where) for t in texts)
    seen: dict[tuple[int, str], str] = {}
    for spec in specs:
        for s in ("L", "R") if spec.side is None else (spec.side,):
            if (spec.number, s) in seen:
                raise UserError(
                    f"{where} {spec.code}: AU{spec.number} is given twice for one side "
                    f"(also {seen[(spec.number, s)]})"
                )
            seen[(spec.number, s)] = spec.code
    return specs


def format_units(specs: Sequence[UnitSpec]) -> str:
    """Codes joined FACS style: ``6+12``, ``R12A+R14A``."""
    return "+".join(s.code for s in specs)


# --------------------------------------------------------------------------- composition


def composed_vectors(
    specs: Sequence[UnitSpec], library: UnitLibrary | None = None
) -> tuple[PresetVector, ...]:
    """The vectors of ``specs`` at their intensities, after the composition rules."""
    lib = load_library() if library is None else library
    # (unit number, intensity, vector at E, feature, side of the face)
    items: list[tuple[int, float, PresetVector, str | None, str]] = []
    for spec in specs:
        unit = lib.unit(spec.number)
        for v, feature, where in unit.sided(spec.side):
            items.append((spec.number, spec.intensity, v, feature, where))
    weight = [it[1] for it in items]  # each vector's intensity after the rules
    for rule in lib.rules:
        if rule.mode == "sum":
            continue
        for where in ("R", "L", "M"):
            on = {
                n: [
                    k
                    for k, it in enumerate(items)
                    if it[0] == n and it[3] == rule.feature and it[4] == where
                ]
                for n in rule.units
            }
            present = [n for n in rule.units if on[n]]
            if len(present) < 2:
                continue
            level = {n: items[on[n][0]][1] for n in present}
            if rule.mode == "first":
                winner = present[0]
            else:  # max, opposed: the strongest (the first listed of equals)
                winner = max(present, key=lambda n: (level[n], -rule.units.index(n)))
            for n in present:
                if n == winner:
                    if rule.mode == "opposed":
                        other = next(m for m in present if m != n)
                        for k in on[n]:
                            weight[k] = level[n] - level[other]
                else:
                    for k in on[n]:
                        weight[k] = 0.0
    out: list[PresetVector] = []
    k = 0
    while k < len(items):
        v, w = items[k][2], weight[k]
        paired = (
            k + 1 < len(items)
            and items[k + 1][0] == items[k][0]
            and weight[k + 1] == w
            and items[k + 1][2] == v.mirrored()
            and _side_of(v) != "M"
        )
        if w > 0.0:  # a twin pair at one weight stays one mirrored vector
            out.append(_scaled(replace(v, mirror=True) if paired else v, w))
        k += 2 if paired else 1
    return tuple(out)


def composed_mouth(
    specs: Sequence[UnitSpec], library: UnitLibrary | None = None
) -> PresetMouth | None:
    """The mouth opening of ``specs``: None when no unit opens the mouth, else one jaw drop,
    the largest of the opening units' ``jaw`` times its intensity (half on one side: the jaw
    is on the midline). A unit at intensity 0 opens nothing."""
    lib = load_library() if library is None else library
    drops = [
        unit.mouth.jaw * spec.intensity * (1.0 if spec.side is None else 0.5)
        for spec in specs
        if spec.intensity > 0.0 and (unit := lib.unit(spec.number)).mouth is not None
    ]
    return PresetMouth(jaw=max(drops)) if drops else None


def composed_check(
    specs: Sequence[UnitSpec], library: UnitLibrary | None = None
) -> tuple[Requirement, ...]:
    """What a render of ``specs`` must show: each unit's check on its sides.

    Numeric amounts scale with the intensity (never under ``"+"``'s 0.008 IOD); a unit
    below :data:`CHECK_MIN_INTENSITY` asks for nothing; a measure two units move opposite
    ways is dropped; of two asking the same way the larger amount stays.
    """
    lib = load_library() if library is None else library
    wanted: dict[str, Requirement] = {}
    dropped: set[str] = set()
    for spec in specs:
        if spec.intensity < CHECK_MIN_INTENSITY - 1e-9:
            continue
        for r in lib.unit(spec.number).requirements(spec.side):
            sign = 1.0 if r.amount > 0 else -1.0
            amount = sign * max(DIRECTION_MIN, abs(r.amount) * spec.intensity)
            req = Requirement(r.measure, amount, r.measure, f"{amount:g}")
            old = wanted.get(r.measure)
            if old is not None and (old.amount > 0) != (amount > 0):
                dropped.add(r.measure)
            elif old is None or abs(amount) > abs(old.amount):
                wanted[r.measure] = req
    return tuple(r for m, r in wanted.items() if m not in dropped)


def with_own_checks(
    report: CheckReport,
    preset: Preset,
    points: np.ndarray,
    controls: Sequence[ControlVector],
    *,
    mobility: np.ndarray | None = None,
    library: UnitLibrary | None = None,
) -> CheckReport:
    """``report`` (dlib's reading of a render of ``preset``) with its units' own checks.

    A unit of ``preset.units`` with a ``[unit.own_check]`` (the lids: 6, 7, 43, 45, 46),
    at an intensity the check counts, judges the measures the report asks for *because of
    it* (the requirement its ``[check]`` gives at that intensity, as
    :func:`~elasticgl.face.action_units.composed_check` makes it) by its own check at that
    intensity (:meth:`OwnCheck.scaled`) on the warp of ``points`` by ``controls``; dlib's
    rows stay in the report, beside. Only where the check is the units' own, that of
    their composition (``--au`` alone, a file of units with no ``[check]``, happy's 6+12):
    a preset's own ``[check]`` table (anger's) stays dlib's. This is what
    ``bench/aus.py``, ``render --check`` and ``elasticgl check`` judge by
    (:mod:`elasticgl.face.unit_measures` measures the warp).
    """
    if not preset.units:
        return report
    lib = load_library() if library is None else library
    specs = parse_units(preset.units, library=lib, where=f"preset {preset.name}: units")
    if {(r.measure, r.amount) for r in preset.check} != {
        (r.measure, r.amount) for r in composed_check(specs, lib)
    }:
        return report
    wanted = {r.requirement.measure: r.requirement for r in report.rows if r.requirement}
    verdicts: list[OwnVerdict] = []
    for spec in specs:
        unit = lib.unit(spec.number)
        own = unit.own_requirements(spec.side)
        if not own or spec.intensity < CHECK_MIN_INTENSITY - 1e-9:
            continue
        judged = []
        for r in unit.requirements(spec.side):
            amount = math.copysign(max(DIRECTION_MIN, abs(r.amount) * spec.intensity), r.amount)
            asked = wanted.get(r.measure)
            if asked is not None and abs(asked.amount - amount) < 1e-9:
                judged.append(r.measure)
        if not judged:
            continue
        passed, text = own.scaled(spec.intensity).judge(points, controls, mobility=mobility)
        verdicts.append(OwnVerdict(f"AU{spec.code}", tuple(judged), passed, text))
    return replace(report, own=report.own + tuple(verdicts)) if verdicts else report


def unit_names(library: UnitLibrary | None = None) -> list[str]:
    """One line per unit: number, name, region (what ``elasticgl aus`` prints)."""
    lib = load_library() if library is None else library
    width = max(len(u.name) for u in lib)
    return [f"AU{u.number:<3} {u.name:<{width}}  {u.region}" for u in lib]


# --------------------------------------------------------------------------- continua (batch)


def parse_unit_axis(
    text: str, *, library: UnitLibrary | None = None, where: str = "--au"
) -> tuple[str, tuple[float, ...]]:
    """A unit and its intensities for a batch: ``12:0:1:0.25`` (start:stop:step, the stop
    included), or one code (``6C``, ``L14:0.3``, ``12``). Returns (unit key such as ``R12``,
    intensities)."""
    lib = load_library() if library is None else library
    raw = str(text).strip()
    parts = raw.split(":")
    if len(parts) != 4:
        spec = parse_unit(raw, library=lib, where=where)
        return spec.key, (spec.intensity,)
    at = f"{where} {raw}"
    spec = parse_unit(parts[0], library=lib, where=where)
    if spec.intensity != 1.0 and parts[0].strip()[-1:].isalpha():
        raise UserError(f"{at}: give a range as CODE:START:STOP:STEP, without a letter")
    start, stop, step = (parse_intensity(p, where=at) for p in parts[1:])
    if not step > 0 or stop < start:
        raise UserError(
            f"{at}: a range is CODE:START:STOP:STEP with 0 <= START <= STOP <= 1 and STEP > 0"
        )
    count = math.floor((stop - start) / step + 1e-9) + 1
    if count > 1000:
        raise UserError(f"{at}: {count} intensities; at most 1000")
    values = tuple(round(start + k * step, 10) for k in range(count))
    return spec.key, values


def unit_grid(
    texts: Sequence[str], *, library: UnitLibrary | None = None, where: str = "--au"
) -> tuple[tuple[str, ...], list[tuple[str, ...]]]:
    """(unit keys, every combination of their intensities as codes ``12:0.25``), the last
    unit varying fastest; a unit may be given once per side."""
    lib = load_library() if library is None else library
    axes = [parse_unit_axis(t, library=lib, where=where) for t in texts]
    keys = tuple(k for k, _ in axes)
    parse_units(list(keys), library=lib, where=where)  # once per side
    combos: list[tuple[str, ...]] = [()]
    for key, values in axes:
        combos = [(*c, f"{key}:{v:g}") for c in combos for v in values]
    return keys, combos

"""Landmark-anchored expression presets (docs/method.md E3, E6, 4.7, 4.8).

A preset defines an expression once, relative to the 68-point landmarks, in the canonical
face frame of :mod:`elasticgl.face.frame` (lengths in interocular distances, IOD; x to the
image's right, y down; the subject's right eye at (-0.5, 0)). :meth:`Preset.place` maps it
onto a face: each vector's point is its anchor on *that face's* landmarks plus an offset,
and offsets, directions, sigmas and d0 go through the similarity
:func:`elasticgl.face.frame.canonical_to_image` fitted to the face.

The file format (TOML, UTF-8)::

    version = 1
    name = "happy"                       # the preset's name (bundled: the file's stem)
    description = "one line"
    # units = ["6", "12"]                #   FACS action units (docs/aus.md): their vectors
                                         #   first, then the [[vector]] tables below
    # creases = 1.0                      # crease strength (docs/method.md E7), times --creases

    [[vector]]
    anchor = 48                          # a landmark index 0-67, or
    # anchor = [48, 60]                  #   a list of indices (their mean), or
    # anchor = { 48 = 0.7, 60 = 0.3 }    #   a weighted mix (weights normalised to sum 1)
    offset = [-0.02, 0.0]                # IOD, canonical frame, added to the anchor
    angle = 150.0                        # degrees CCW on screen in the canonical frame, or
    # toward = 36                        #   another anchor (same forms as 'anchor'),
    # toward_offset = [0.0, -0.1]        #   plus an offset in IOD
    sigma = 0.18                         # IOD, > 0, along the direction
    # sigma_q = 0.12                     # IOD, > 0, across it (docs/method.md E1)
    d0 = 0.12                            # IOD, >= 0: the displacement at the point, or
    # goal = [51, 57]                    #   an anchor (+ goal_offset) to reach: d0 becomes
    # goal_offset = [0.0, 0.08]          #   reach * (how far the goal lies along the
    # reach = 1.0                        #   direction, >= 0), at most max_d0 (IOD); with
    # max_d0 = 0.3                       #   no angle/toward the direction is toward the goal
    mirror = true                        # also place the left-right twin
    # label = "mouth corner"             # optional, for people and editors

    [check]                              # optional: what `elasticgl check` asks of a render
    mouth_corner_rise = 0.03             # both corners up by >= 0.03 IOD (a pair name);
    mouth_width = "+"                    #   "+" / "-": a change of >= 0.008 IOD that way;
    # nose_lip_distance = -0.02          #   negative: down by >= 0.02 (elasticgl.face.measures)

    [detail]                             # optional: the Laplacian-pyramid detail pass
    photo = "astronaut"                  # a bundled face name, or a path relative to the file;
                                         # optional: without it only --detail PHOTO gives one
    # landmarks = "photo.landmarks.json" # its landmarks (relative); default: bundled/detected
    levels = 2                           # pyramid bands first_level..levels-1 are blended,
    # first_level = 0                    #   counted at the detail photo's own scale (below)
    mode = "luma"                        # "luma" or "rgb"
    strength = 0.8                       # >= 0
    # feather = 0.15                     # IOD: the regions' soft edge
    # transfer = "bands"                 # "bands" (default) or "ratio" (--detail-mode)
    # ratio_photo = "obama_smiling"      # the ratio transfer (docs/method.md E8): an
    # ratio_neutral = "obama_neutral"    #   expressive photo and the same person's neutral,
                                         #   bundled ratio photos or paths (relative)

    [[detail.region]]
    points = [19, 24, { anchor = 24, offset = [0.0, -0.35] },
              { anchor = 19, offset = [0.0, -0.35] }]   # polygon: anchors (+ offsets)
    # mirror = true                      # also the left-right twin polygon

Detail levels are counted at the detail photo's own scale: when the alignment magnifies the
photo by ``m`` (a small face put on a large one), both ``levels`` and ``first_level`` are
shifted by ``round(log2(m))`` on the target (first_level clamped at 0), so the same bands of
skin detail are taken whatever the two faces' sizes, and a magnified photo's empty finest
bands never wipe out the target's own skin texture. Bands coarser than 1/16 IOD on the
target are never blended (:data:`elasticgl.face.detail.MAX_BAND_IOD`): they carry shading,
not folds, and a photo of another face, lit otherwise, would leave a blotch there.

A ``goal`` makes a vector adapt to the face it is placed on: on a photo that already
smiles, "mouth corners to 0.1 IOD below the lips' middle" moves the corners further than on
a neutral photo. ``d0`` is then ``reach * max(0, (goal - point) . u)`` in pixels (capped
by ``max_d0``), computed on the input landmarks before any warp.

``mirror = true`` makes the twin by flipping the canonical frame left-right: every landmark
index goes through :data:`elasticgl.face.landmarks.MIRROR_INDEX`, offsets' x change sign and an
angle ``a`` becomes ``180 - a``.

Detail regions are placed on the landmarks *after* the global warp (each landmark moved
by ``T(y) = y + d(y)``), so a region follows the skin it covers, and the detail photo is
aligned to those warped landmarks piecewise-affinely over the face mesh
(:mod:`elasticgl.face.mesh`; docs/method.md E5b); the similarity over the stable points
(eyes, nose, brows, upper jaw) only sets the level shift below.

Pose: on a turned face each vector's horizontal lengths (its offset, its push and its sigma,
across the face in the canonical frame) are scaled by its side's
:meth:`elasticgl.face.measures.Pose.scale_at`, so the far half of the face gets a
foreshortened push; a frontal face (estimated yaw under 5 degrees) is not changed at all.
Placement notes a yaw over 30 degrees, and a face that does not start neutral (smiling,
mouth open, brows raised: :func:`elasticgl.face.measures.expression_state`).
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from elasticgl.errors import UserError
from elasticgl.face.landmarks import bundled_faces
from elasticgl.face.measures import Requirement, parse_check
from elasticgl.face.mouth_spec import PresetMouth, parse_mouth
from elasticgl.io.tomlfile import check_keys, get_number, load_toml
from elasticgl.resources import preset_dir
from elasticgl.face.vector_format import (  # re-exported: the [[vector]] format
    MAX_FACE_UNITS,  # noqa: F401
    VECTOR_KEYS,  # noqa: F401
    _bool,
    _label,
    _offset,
    parse_anchor,
    parse_vector,
)
from elasticgl.face.preset_model import (
    PRESET_VERSION,
    DEFAULT_FEATHER,
    DEFAULT_LEVELS,
    DEFAULT_MODE,
    DEFAULT_STRENGTH,
    DETAIL_MODES,
    Preset,
    PresetVector,
    PresetDetail,
    PresetRegion,
    RegionPoint,
    _check_text,
)

if TYPE_CHECKING:
    from elasticgl.face.action_units import UnitLibrary, UnitSpec


TOP_KEYS = (
    "version",
    "name",
    "description",
    "units",
    "creases",
    "vector",
    "detail",
    "check",
    "mouth",
)
#: The most a preset's ``creases`` strength may be.
MAX_PRESET_CREASES = 4.0


DETAIL_KEYS = (
    "photo",
    "landmarks",
    "transfer",
    "ratio_photo",
    "ratio_neutral",
    "levels",
    "first_level",
    "mode",
    "strength",
    "feather",
    "region",
)

REGION_KEYS = ("points", "mirror", "label")

POINT_KEYS = ("anchor", "offset")


def _parse_region(table: Any, *, where: str) -> PresetRegion:
    if not isinstance(table, dict):
        raise UserError(f"{where}: must be a table, got {table!r}")
    check_keys(table, REGION_KEYS, where=where)
    raw = table.get("points")
    if not isinstance(raw, list) or len(raw) < 3:
        raise UserError(f"{where}: 'points' must list at least 3 polygon points, got {raw!r}")
    points = []
    for k, item in enumerate(raw):
        at = f"{where} point #{k + 1}"
        if isinstance(item, dict) and "anchor" in item:
            check_keys(item, POINT_KEYS, where=at)
            anchor = parse_anchor(item["anchor"], where=at)
            points.append(RegionPoint(anchor, _offset(item, "offset", where=at)))
        else:
            points.append(RegionPoint(parse_anchor(item, where=at, key="points")))
    mirror = _bool(table, "mirror", where=where)
    return PresetRegion(tuple(points), mirror, _label(table, where=where))


def _resolve_photo(value: str, base: Path, *, where: str) -> tuple[Path, Path | None]:
    """(image path, bundled landmark path or None) for a ``photo`` value."""
    faces = bundled_faces()
    if value in faces:
        image, points = faces[value]
        return image, points
    path = base / value
    if not path.is_file():
        raise UserError(
            f"{where}: 'photo' {value!r} is neither a bundled face ({', '.join(faces)}) "
            f"nor a file ({path})"
        )
    return path, None


def _resolve_ratio_photo(table: Any, key: str, base: Path, *, where: str) -> Any:
    """(as written, image path, bundled landmarks or None) of ``ratio_photo`` /
    ``ratio_neutral``: a bundled ratio photo's name or a path relative to the file."""
    from elasticgl.face.preset_sources import bundled_ratio_photos

    value = table.get(key)
    if value is None:
        return None, None, None
    photos = bundled_ratio_photos()
    if not isinstance(value, str) or not value:
        raise UserError(f"{where}: '{key}' must be a bundled ratio photo name or a path")
    if value in photos:
        image, points = photos[value]
        return value, image, points
    path = base / value
    if not path.is_file():
        raise UserError(
            f"{where}: '{key}' {value!r} is neither a bundled ratio photo "
            f"({', '.join(photos)}) nor a file ({path})"
        )
    return value, path, None


def _parse_detail(table: Any, *, where: str, base: Path) -> PresetDetail:
    if not isinstance(table, dict):
        raise UserError(f"{where}: must be a table ([detail])")
    check_keys(table, DETAIL_KEYS, where=where)
    photo = table.get("photo")
    photo_path = landmarks_path = None
    if photo is not None:
        if not isinstance(photo, str) or not photo:
            raise UserError(f"{where}: 'photo' must be a bundled face name or a path")
        photo_path, landmarks_path = _resolve_photo(photo, base, where=where)
    landmarks = table.get("landmarks")
    if landmarks is not None:
        if not isinstance(landmarks, str) or not landmarks:
            raise UserError(f"{where}: 'landmarks' must be a path to a landmark file")
        if photo is None:
            raise UserError(f"{where}: 'landmarks' needs 'photo'")
        landmarks_path = base / landmarks
        if not landmarks_path.is_file():
            raise UserError(f"{where}: 'landmarks' file {landmarks_path} does not exist")
    levels = table.get("levels", DEFAULT_LEVELS)
    if isinstance(levels, bool) or not isinstance(levels, int) or not 1 <= levels <= 8:
        raise UserError(f"{where}: 'levels' must be an integer 1-8, got {levels!r}")
    first_level = table.get("first_level", 0)
    if (
        isinstance(first_level, bool)
        or not isinstance(first_level, int)
        or not 0 <= first_level < levels
    ):
        raise UserError(
            f"{where}: 'first_level' must be an integer 0-{levels - 1} (below 'levels'), "
            f"got {first_level!r}"
        )
    mode = table.get("mode", DEFAULT_MODE)
    if mode not in DETAIL_MODES:
        raise UserError(f"{where}: 'mode' must be one of {', '.join(DETAIL_MODES)}, got {mode!r}")
    strength = get_number(table, "strength", where=where, default=DEFAULT_STRENGTH, minimum=0.0)
    feather = get_number(
        table, "feather", where=where, default=DEFAULT_FEATHER, exclusive_minimum=0.0
    )
    from elasticgl.core.detail import DETAIL_TRANSFERS

    transfer = table.get("transfer", "bands")
    if transfer not in DETAIL_TRANSFERS:
        raise UserError(
            f"{where}: 'transfer' must be one of {', '.join(DETAIL_TRANSFERS)}, got {transfer!r}"
        )
    ratio_photo = _resolve_ratio_photo(table, "ratio_photo", base, where=where)
    ratio_neutral = _resolve_ratio_photo(table, "ratio_neutral", base, where=where)
    if (ratio_photo[0] is None) != (ratio_neutral[0] is None):
        raise UserError(
            f"{where}: give both 'ratio_photo' and 'ratio_neutral' (a pair), or neither"
        )
    if transfer == "ratio" and ratio_photo[0] is None:
        raise UserError(f"{where}: 'transfer' = \"ratio\" needs 'ratio_photo' and 'ratio_neutral'")
    raw = table.get("region", [])
    if not isinstance(raw, list) or not raw:
        raise UserError(f"{where}: give at least one [[detail.region]] polygon")
    regions = tuple(_parse_region(r, where=f"{where} region #{k + 1}") for k, r in enumerate(raw))
    return PresetDetail(
        regions=regions,
        photo=photo,
        photo_path=photo_path,
        landmarks=landmarks,
        landmarks_path=landmarks_path,
        levels=levels,
        first_level=first_level,
        mode=mode,
        strength=strength,
        feather=feather,
        transfer=transfer,
        ratio_photo=ratio_photo[0],
        ratio_photo_path=ratio_photo[1],
        ratio_photo_landmarks_path=ratio_photo[2],
        ratio_neutral=ratio_neutral[0],
        ratio_neutral_path=ratio_neutral[1],
        ratio_neutral_landmarks_path=ratio_neutral[2],
    )


def parse_preset(data: Mapping[str, Any], *, path: Path) -> Preset:
    """A :class:`Preset` from parsed TOML ``data``; errors name ``path``."""
    where = str(path)
    check_keys(data, TOP_KEYS, where=where)
    version = data.get("version")
    if version is None:
        raise UserError(f"{path}: missing key 'version' (this reader knows version = 1)")
    if isinstance(version, bool) or version != PRESET_VERSION:
        raise UserError(f"{path}: 'version' must be {PRESET_VERSION}, got {version!r}")
    if "name" not in data:
        raise UserError(f"{path}: missing key 'name'")
    if "description" not in data:
        raise UserError(f"{path}: missing key 'description' (one line)")
    name = _check_text(data["name"], "name", where=where)
    description = _check_text(data["description"], "description", where=where)
    raw = data.get("vector", [])
    if not isinstance(raw, list):
        raise UserError(f"{path}: 'vector' must be an array of tables ([[vector]])")
    vectors = tuple(
        parse_vector(table, where=f"{path}: vector #{k + 1}") for k, table in enumerate(raw)
    )
    units: tuple[str, ...] = ()
    unit_vectors: tuple[PresetVector, ...] = ()
    unit_check: tuple[Requirement, ...] = ()
    unit_mouth: PresetMouth | None = None
    if "units" in data:  # FACS action units (docs/aus.md): their vectors come first
        from elasticgl.face.action_units import (
            composed_check,
            composed_mouth,
            composed_vectors,
            parse_units,
        )

        codes = data["units"]
        if not isinstance(codes, list) or not all(isinstance(c, str) for c in codes):
            raise UserError(f'{path}: \'units\' must be a list of unit codes, e.g. ["6", "12"]')
        specs = parse_units(codes, where=f"{path}: 'units'")
        units = tuple(s.code for s in specs)
        unit_vectors = composed_vectors(specs)
        unit_check = composed_check(specs)
        unit_mouth = composed_mouth(specs)
    detail = None
    if "detail" in data:
        detail = _parse_detail(data["detail"], where=f"{path}: [detail]", base=path.parent)
    check = parse_check(data["check"], where=f"{path}: [check]") if "check" in data else ()
    creases = 1.0
    if "creases" in data:
        value = data["creases"]
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not 0.0 <= value <= MAX_PRESET_CREASES
        ):
            raise UserError(
                f"{path}: 'creases' must be a number in [0, {MAX_PRESET_CREASES:g}] (the "
                f"preset's crease strength, 1 = as --creases says), got {value!r}"
            )
        creases = float(value)
    if units and "check" not in data:  # the units' own checks
        check = unit_check
    # its own [mouth] table states its mouth; without one, its units' opening
    mouth = parse_mouth(data["mouth"], where=f"{path}: [mouth]") if "mouth" in data else unit_mouth
    return Preset(
        name,
        description,
        unit_vectors + vectors,
        detail,
        path,
        check,
        units=units,
        unit_vectors=len(unit_vectors),
        creases=creases,
        mouth=mouth,
    )


def bundled_preset_names() -> list[str]:
    """The names of the bundled presets, sorted."""
    return sorted(p.stem for p in preset_dir().glob("*.toml"))


def bundled_name(text: str) -> str:
    """The bundled preset ``text`` names, in any case (``Happy`` is ``happy``).

    Raises
    ------
    UserError
        No such bundled preset: the message lists them and suggests the closest name.
    """
    import difflib

    names = bundled_preset_names()
    by_case = {name.lower(): name for name in names}
    key = text.strip().lower()
    if key in by_case:
        return by_case[key]
    close = difflib.get_close_matches(key, list(by_case), n=1, cutoff=0.6)
    hint = f"; did you mean {by_case[close[0]]!r}?" if close else ""
    raise UserError(
        f"unknown preset {text!r}{hint} (bundled: {', '.join(names)}; or give a .toml file)"
    )


def load_preset(name_or_path: str | os.PathLike[str]) -> Preset:
    """Read a preset: a bundled name (``"happy"``, in any case) or a TOML file path.

    A value that names an existing file, ends in ``.toml`` or contains a path separator
    is a path; anything else a bundled name (a near miss is answered "did you mean").

    Raises
    ------
    UserError
        Unknown bundled name (the message lists them), missing file, TOML syntax error
        (with its line), unknown key, landmark index out of range, invalid value; one
        line naming the file.
    """
    text = os.fspath(name_or_path)
    if isinstance(name_or_path, str) and _UNIT_NAME.match(text):
        return units_preset([text])
    is_path = (
        not isinstance(name_or_path, str)
        or text.endswith(".toml")
        or os.sep in text
        or "/" in text
        or Path(text).is_file()
    )
    if is_path:
        path = Path(text)
    else:
        path = preset_dir() / f"{bundled_name(text)}.toml"
    data = load_toml(path, what="preset file")
    return parse_preset(data, path=path)


#: A preset name that is an action unit code (docs/aus.md): ``AU12``, ``AUR12A``, ``AU6:0.5``.
_UNIT_NAME = re.compile(r"^AU[LR]?\d{1,3}[A-E]?(:[0-9.]+)?$", re.IGNORECASE)


def units_preset(
    codes: Sequence[str], *, name: str | None = None, description: str | None = None
) -> Preset:
    """The expression of FACS action unit codes (``["6", "12C", "L14:0.3"]``) as a preset.

    Its vectors are the units' at their intensities after the composition rules, its
    ``[check]`` the units' checks (:mod:`elasticgl.face.action_units`); named like
    ``AU6+12C`` unless ``name`` is given. A preset name ``AU12`` (:func:`load_preset`) is
    this preset of one unit, so timelines, blends and ``--preset`` take units by name.
    """
    from elasticgl.face.action_units import load_library, parse_units

    library = load_library()
    specs = parse_units(codes, library=library)
    return preset_of_units(specs, library, name=name, description=description)


def preset_of_units(
    specs: Sequence[UnitSpec],
    library: UnitLibrary,
    *,
    name: str | None = None,
    description: str | None = None,
) -> Preset:
    """The preset of parsed unit ``specs`` from ``library``: their composed vectors and
    checks, named like ``AU6+12C`` unless ``name`` is given, described by the units' names
    unless ``description`` is (the one place a preset is made of units: :func:`units_preset`,
    :func:`elasticgl.face.unit_expressions.compose`)."""
    from elasticgl.face.action_units import (
        composed_check,
        composed_mouth,
        composed_vectors,
        format_units,
    )

    if description is None:
        parts = [f"AU{s.key} {library.unit(s.number).name}" for s in specs]
        description = "; ".join(parts) or "no action units"
    vectors = composed_vectors(specs, library)
    return Preset(
        name=name or f"AU{format_units(specs)}",
        description=description,
        vectors=vectors,
        check=composed_check(specs, library),
        units=tuple(s.code for s in specs),
        unit_vectors=len(vectors),
        mouth=composed_mouth(specs, library),
    )


def list_presets() -> list[Preset]:
    """The bundled presets, sorted by name."""
    return [load_preset(preset_dir() / f"{name}.toml") for name in bundled_preset_names()]


def _toml_value(value: Any) -> str:
    """A TOML value on one line: scalars, arrays and inline tables (keys in order)."""
    from elasticgl.io.tomlfile import _scalar

    if isinstance(value, Mapping):
        items = ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items())
        return "{ " + items + " }" if items else "{}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return _scalar(value)


def _toml_key(key: str) -> str:
    if key and all(ch.isalnum() or ch in "_-" for ch in key) and key.isascii():
        return key
    return _toml_value(str(key))


def dumps_preset(preset: Preset, *, base: Path | None = None) -> str:
    """The preset as TOML text (what :func:`save_preset` writes).

    ``base`` is the folder the file will live in: a detail photo or landmark path is
    written relative to it (a bundled face name stays a name).
    """
    data = preset.to_table()
    lines = ["# elasticgl expression preset: vectors in IOD units, in the canonical face frame"]
    for key in ("version", "name", "description", "units", "creases"):
        if key in data:
            lines.append(f"{key} = {_toml_value(data[key])}")
    for table in data.get("vector", []):
        lines.append("")
        lines.append("[[vector]]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in table.items())
    detail = preset.detail
    if detail is not None:
        table = dict(data["detail"])
        regions = table.pop("region")
        if base is not None:
            if detail.photo is not None and detail.photo not in bundled_faces():
                assert detail.photo_path is not None
                table["photo"] = Path(os.path.relpath(detail.photo_path, base)).as_posix()
            if detail.landmarks_path is not None and detail.landmarks is not None:
                rel = os.path.relpath(detail.landmarks_path, base)
                table["landmarks"] = Path(rel).as_posix()
            for key in ("ratio_photo", "ratio_neutral"):
                path = getattr(detail, f"{key}_path")
                if getattr(detail, f"{key}_landmarks_path") is None and path is not None:
                    table[key] = Path(os.path.relpath(path, base)).as_posix()  # not bundled
        lines.append("")
        lines.append("[detail]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in table.items())
        for region in regions:
            lines.append("")
            lines.append("[[detail.region]]")
            lines.extend(f"{k} = {_toml_value(v)}" for k, v in region.items())
    if "check" in data:
        lines.append("")
        lines.append("[check]")
        lines.extend(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in data["check"].items())
    if "mouth" in data:
        table = dict(data["mouth"])
        source = preset.mouth.source if preset.mouth is not None else None
        if base is not None and source is not None and preset.path is not None:
            from elasticgl.face.mouth_spec import MOUTH_MODES

            if source not in MOUTH_MODES and not source.startswith("donor:"):
                photo = Path(preset.path).parent / source
                table["source"] = Path(os.path.relpath(photo, base)).as_posix()
        lines.append("")
        lines.append("[mouth]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in table.items())
    return "\n".join(lines) + "\n"


def save_preset(path: str | os.PathLike[str], preset: Preset) -> None:
    """Write ``preset`` as a TOML preset file, atomically (numbers round-trip exactly).

    A detail photo or landmark path is rewritten relative to the new file's folder.
    """
    from elasticgl.io.images import atomic_output

    path = Path(path)
    text = dumps_preset(preset, base=path.resolve().parent)
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def preset_input_files(
    *presets: str | os.PathLike[str] | None, detail: str | os.PathLike[str] | None = None
) -> tuple[Path, ...]:
    """The files presets read: each preset file itself, and its ``[detail]`` photo and
    landmarks unless ``detail`` (a ``--detail`` photo) replaces them; outputs must not
    overwrite them."""
    files: list[Path] = []
    for name in presets:
        if name is None:
            continue
        preset = load_preset(name)
        if preset.path is not None:
            files.append(Path(preset.path))
        spec = preset.detail
        if spec is not None and detail is None:
            files.extend(p for p in (spec.photo_path, spec.landmarks_path) if p is not None)
        if spec is not None:  # the ratio pair is read whatever --detail says
            ratio = (spec.ratio_photo_path, spec.ratio_neutral_path)
            files.extend(p for p in ratio if p is not None)
    return tuple(files)

"""A batch job: what to render (inputs x expressions x intensities x variants) and where.

A :class:`JobSpec` comes from command-line options, a ``JOB.toml`` file, or both
(:func:`load_job`, the options winning). :func:`expand_items` turns it into
:class:`Item` rows, each fully determined by the job and its seed: the same job gives the
same items, seeds and output names on any machine and with any engine.

NumPy and the standard library only: no GL, no image decoding.
"""

from __future__ import annotations

import csv
import glob
import hashlib
import itertools
import math
import os
import re
import stat
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from elasticgl.core.controls import SIGMA_RANGE, ControlVector
from elasticgl.errors import UserError
from elasticgl.io.files import MAX_IMAGE_BYTES, MAX_TEXT_BYTES
from elasticgl.jobs.job_values import (
    _template,
    _iterations,
    _field_step,
    _creases,
    _detail_strength,
    _path,
    _regular,
    _int,
    _str,
    _bool,
    _choice,
)
from elasticgl.jobs.templates import check_template

#: The output name of every item unless the job gives a ``template``.
DEFAULT_TEMPLATE = "{stem}_{preset}_{intensity:.2f}_{variant}{suffix}.{format}"
#: ... with action units (``--au``): their intensities in the name too, e.g. ``au12-0.25``.
UNITS_TEMPLATE = "{stem}_{preset}_{au}_{intensity:.2f}_{variant}{suffix}.{format}"
#: The template of a one-expression job: the old ``elasticgl batch`` naming.
SINGLE_TEMPLATE = "{stem}{suffix}.{format}"
#: Extensions a folder input contributes (what :func:`elasticgl.io.images.read_image` reads).
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".webp", ".tif", ".tiff", ".bmp")
ENGINES = ("default", "ray")
FORMATS = ("png", "jpg")
#: Keys a JOB.toml may hold (the long option names, with ``-`` as ``_``).
JOB_KEYS = (
    "inputs",
    "output",
    "presets",
    "action_units",
    "controls",
    "intensity",
    "variants",
    "jitter",
    "seed",
    "template",
    "format",
    "size",
    "suffix",
    "engine",
    "workers",
    "address",
    "export_field",
    "flo",
    "manifest",
    "overwrite",
    "protect",
    "no_fade",
    "allow_folds",
    "landmarks",
    "face",
    "detail",
    "detail_landmarks",
    "no_detail",
    "detail_strength",
    "detail_mode",
    "creases",
    "iterations",
    "field_step",
    "mouth",
)


@dataclass(frozen=True)
class Jitter:
    """Per-vector random spreads (standard deviations) of a variant (CLEESE-style).

    ``d0`` and ``sigma`` are relative (0.1: +-10 %), ``angle`` in degrees. Each variant
    multiplies every vector's d0 by ``1 + d0 * z``, its sigma (and sigma_q) by
    ``1 + sigma * z'`` and turns it by ``angle * z''`` degrees, with z's standard normal
    from the item's seed.
    """

    d0: float = 0.0
    angle: float = 0.0
    sigma: float = 0.0

    @property
    def active(self) -> bool:
        return bool(self.d0 or self.angle or self.sigma)


@dataclass(frozen=True)
class InputSpec:
    """One input photo, with its optional landmark file and face index."""

    path: Path
    landmarks: Path | None = None
    face: int | str = 0  # an index (0: the largest face) or "all"


@dataclass(frozen=True)
class JobSpec:
    """Everything a batch job needs; see ``elasticgl batch --help`` for each field."""

    inputs: tuple[InputSpec, ...]
    output: Path
    presets: tuple[str, ...] = ()
    action_units: tuple[str, ...] = ()
    controls: Path | None = None
    intensities: tuple[float, ...] = (1.0,)
    variants: int = 1
    jitter: Jitter = field(default_factory=Jitter)
    seed: int = 0
    template: str | None = None
    format: str = "png"
    size: int | None = None
    suffix: str = ""
    engine: str = "default"
    workers: int = 1
    address: str | None = None
    export_field: bool = False
    flo: bool = False
    manifest: bool | None = None
    #: replace existing files in the output folder that this job's manifest does not list
    overwrite: bool = False
    #: a protect mask (white = keep still), for every input of its size (docs/method.md 4.12)
    protect: Path | None = None
    #: with presets: no fade of the displacement outside the face's outline and hairline
    no_fade: bool = False
    #: render items whose warp folds (by default such an item fails)
    allow_folds: bool = False
    detail: Path | None = None
    detail_landmarks: Path | None = None
    no_detail: bool = False
    detail_strength: float | None = None
    #: ``--detail-mode``: "bands", "ratio" (docs/method.md E8) or None (the presets' own)
    detail_mode: str | None = None
    creases: float = 1.0
    iterations: int | None = None
    field_step: float | str = "auto"
    #: ``--mouth``: auto, closed, procedural, donor:NAME or a photo's path (docs/mouth.md)
    mouth: str = "auto"

    @property
    def expressions(self) -> tuple[str, ...]:
        """The expression of every item: preset specs, or ``("scene",)`` with ``controls``."""
        if self.controls is not None:
            return ("scene",)
        return self.presets or (("units",) if self.action_units else ("scene",))

    @property
    def unit_keys(self) -> tuple[str, ...]:
        """The units of ``--au``, by key (``12``, ``R14``): a manifest column each."""
        return self._units[0]

    @property
    def unit_combos(self) -> list[tuple[str, ...]]:
        """Every combination of the units' intensities, as codes (``("12:0.25", "6:0.6")``)."""
        return self._units[1]

    @property
    def _units(self) -> tuple[tuple[str, ...], list[tuple[str, ...]]]:
        if not self.action_units:
            return (), [()]
        from elasticgl.face.action_units import unit_grid

        return unit_grid(self.action_units)

    @property
    def single(self) -> bool:
        """True for the old one-expression form: one expression, intensity and variant."""
        return (
            len(self.expressions) == 1
            and len(self.intensities) == 1
            and self.variants == 1
            and len(self.unit_combos) == 1
        )

    @property
    def writes_manifest(self) -> bool:
        """Whether ``OUTDIR/manifest.csv`` is written (and the job resumable).

        ``manifest`` decides when given; by default every job writes one except the old
        one-expression form of ``elasticgl batch`` with nothing else asked of it, which
        writes the images alone, as it always did.
        """
        if self.manifest is not None:
            return self.manifest
        return not (
            self.single
            and self.template is None
            and not self.export_field
            and self.engine == "default"
            and self.workers == 1
        )

    @property
    def output_template(self) -> str:
        if self.template is not None:
            return self.template
        if self.single:
            return SINGLE_TEMPLATE
        return UNITS_TEMPLATE if self.action_units else DEFAULT_TEMPLATE

    def render_key(self) -> str:
        """A digest of every option that changes a render (for resuming)."""
        options = (
            self.controls and _digest_file(self.controls),
            self.detail and _digest_file(self.detail),
            self.no_detail,
            self.detail_strength,
            *(() if self.detail_mode is None else (self.detail_mode,)),  # old digests hold
            self.creases,
            self.iterations,
            self.field_step,
            self.size,
            self.format,
            self.jitter,
            self.export_field,
            self.flo,
            _mouth_key(self.mouth),
            self.protect and _digest_file(self.protect),
            self.no_fade,
        )
        return hashlib.sha256(repr(options).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Item:
    """One output of a job."""

    index: int
    input: int  # index into JobSpec.inputs
    expression: int  # index into JobSpec.expressions
    intensity: float
    variant: int
    seed: int  # the item's own seed (from the job's seed, the input and the expression)
    output: Path  # relative to the job's output folder
    key: str  # digest of everything that makes this output (resume compares it)
    units: tuple[str, ...] = ()  # the action units at their intensities (``12:0.25``)


# --------------------------------------------------------------------------- parsing


def parse_intensities(value: Any, *, where: str = "--intensity") -> tuple[float, ...]:
    """Intensities from ``0.5``, ``"0.5"``, ``"0,0.5,1"``, ``"0:1:0.2"`` or a list.

    A range ``START:STOP:STEP`` includes STOP when the steps reach it (to 1e-9), so
    ``0:1:0.2`` is 0, 0.2, 0.4, 0.6, 0.8, 1 (values rounded to 12 digits).
    """
    if isinstance(value, (list, tuple)):
        out: list[float] = []
        for v in value:
            out.extend(parse_intensities(v, where=where))
        return _check_intensities(out, where)
    if isinstance(value, bool):
        raise UserError(f"{where}: intensity must be a number, got {value!r}")
    if isinstance(value, (int, float)):
        return _check_intensities([float(value)], where)
    if not isinstance(value, str):
        raise UserError(f"{where}: intensity must be a number or a range, got {value!r}")
    text = value.strip()
    if not text:
        raise UserError(f"{where}: no intensity given (a number, a list 0,0.5,1 or 0:1:0.2)")
    if "," in text:
        parts = [t for t in text.split(",") if t.strip()]
        if not parts:
            raise UserError(f"{where}: {text!r} lists no intensity (e.g. 0,0.5,1)")
        return parse_intensities(parts, where=where)
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise UserError(f"{where}: a range is START:STOP:STEP (e.g. 0:1:0.2), got {text!r}")
        start, stop, step = (_float(p, where) for p in parts)
        if step <= 0 or stop < start:
            raise UserError(f"{where}: range {text!r} needs STEP > 0 and STOP >= START")
        count = math.floor((stop - start) / step + 1e-9) + 1
        if count > 10000:
            raise UserError(f"{where}: range {text!r} has {count} values (10000 at most)")
        return _check_intensities([round(start + k * step, 12) for k in range(count)], where)
    return _check_intensities([_float(text, where)], where)


def _float(text: str, where: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise UserError(f"{where}: {text!r} is not a number") from None


def _check_intensities(values: Sequence[float], where: str) -> tuple[float, ...]:
    for v in values:
        if not (math.isfinite(v) and v >= 0):
            raise UserError(f"{where}: intensities must be finite and >= 0, got {v:g}")
    if len(set(values)) != len(values):
        raise UserError(f"{where}: intensity listed twice in {list(values)}")
    return tuple(float(v) for v in values)


def parse_jitter(value: Any, *, where: str = "--jitter") -> Jitter:
    """Spreads from ``0.1`` (d0, sigma 10 %, angle 0.1 rad), ``"d0=0.1,angle=5"`` or a table."""
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - {"d0", "angle", "sigma"})
        if unknown:
            raise UserError(f"{where}: unknown key {unknown[0]!r} (allowed: d0, angle, sigma)")
        spreads = {k: value[k] for k in value}
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        s = float(value)
        spreads = {"d0": s, "sigma": s, "angle": math.degrees(s)}
    elif isinstance(value, str):
        text = value.strip()
        if "=" not in text:
            return parse_jitter(_float(text, where), where=where)
        spreads = {}
        for part in text.split(","):
            key, sep, number = part.partition("=")
            if not sep:
                raise UserError(f"{where}: expected KEY=SPREAD in {text!r}")
            spreads[key.strip()] = _float(number.strip(), where)
        return parse_jitter(spreads, where=where)
    else:
        raise UserError(f"{where}: expected a number or d0=..,angle=..,sigma=.., got {value!r}")
    for key, v in spreads.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 <= v < math.inf):
            raise UserError(f"{where}: {key} spread must be a finite number >= 0, got {v!r}")
    return Jitter(**{k: float(v) for k, v in spreads.items()})


def parse_expression(text: str) -> tuple[tuple[str, float], ...]:
    """A preset spec: ``happy``, ``my.toml`` or a blend ``happy+surprise*0.5``.

    Returns ((preset name or file, weight), ...). A spec naming an existing file is never
    split.
    """
    if "+" not in text or Path(text).is_file():
        return ((text, 1.0),)
    parts: list[tuple[str, float]] = []
    for part in text.split("+"):
        name, star, weight = part.strip().rpartition("*")
        if not star:
            name, weight = weight, "1"
        if not name:
            raise UserError(f"--preset {text!r}: empty name in a blend (write a+b*0.5)")
        parts.append((name, _float(weight, f"--preset {text!r}")))
    return tuple(parts)


def expression_label(text: str, controls: Path | None = None) -> str:
    """The ``{preset}`` of an output name: the preset's name, file stem, or blend."""
    if text == "scene":
        return controls.stem if controls is not None else "scene"
    labels = []
    for name, weight in parse_expression(text):
        stem = Path(name).stem if name.endswith(".toml") or "/" in name else name
        labels.append(stem if weight == 1.0 else f"{stem}{weight:g}")
    return "+".join(labels)


# --------------------------------------------------------------------------- inputs


def expand_inputs(entries: Sequence[str | Path], *, base: Path | None = None) -> list[InputSpec]:
    """Files, globs, folders (their images, sorted) and CSVs (a ``path`` column) -> inputs.

    Relative entries are taken from ``base`` (a job file's folder) when given. A CSV may
    hold ``landmarks`` and ``face`` columns too; its paths are relative to the CSV.
    """
    out: list[InputSpec] = []
    for entry in entries:
        path = Path(entry)
        if base is not None and not path.is_absolute():
            path = base / path
        text = str(path)
        if path.suffix.lower() == ".csv" and path.is_file():
            out.extend(_read_input_csv(path))
        elif path.is_dir():
            found = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS)
            if not found:
                raise UserError(f"{path}: folder holds no images ({', '.join(IMAGE_EXTENSIONS)})")
            out.extend(InputSpec(p) for p in found)
        elif glob.has_magic(text):
            matches = sorted(Path(p) for p in glob.glob(text))
            if not matches:
                raise UserError(f"{entry}: no file matches this pattern")
            out.extend(InputSpec(p) for p in matches if p.is_file())
        else:
            out.append(InputSpec(path))  # a missing or bad file fails its own items
    if not out:
        raise UserError("no input images given")
    return out


def _read_input_csv(path: Path) -> list[InputSpec]:
    try:
        with path.open(newline="", encoding="utf-8-sig") as handle:
            rows = list(csv.DictReader(handle))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise UserError(f"{path}: cannot read the input list ({exc})") from None
    if not rows or "path" not in rows[0]:
        raise UserError(f"{path}: an input CSV needs a 'path' column (and maybe 'landmarks')")
    out = []
    for lineno, row in enumerate(rows, start=2):
        if not (row.get("path") or "").strip():
            raise UserError(f"{path}: line {lineno}: empty path")
        landmarks = (row.get("landmarks") or "").strip()
        face_text = (row.get("face") or "").strip().lower() or "0"
        if not face_text.isdigit() and face_text != "all":
            raise UserError(f"{path}: line {lineno}: face must be a whole number >= 0 or all")
        out.append(
            InputSpec(
                path.parent / row["path"].strip(),
                path.parent / landmarks if landmarks else None,
                face_text if face_text == "all" else int(face_text),
            )
        )
    return out


def file_checksum(path: Path) -> str | None:
    """sha256 of a file's bytes (hex), or None when it cannot be read or is not a regular
    file (a pipe or a device such as ``/dev/zero`` would block or never end)."""
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            return None
        with Path(path).open("rb") as handle:
            return hashlib.file_digest(handle, "sha256").hexdigest()  # type: ignore[attr-defined]
    except AttributeError:  # Python < 3.11
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def _digest_file(path: Path) -> str:
    return file_checksum(path) or str(path)


# --------------------------------------------------------------------------- items


def item_seed(job_seed: int, input_checksum: str, expression: str, variant: int) -> int:
    """The seed of one variant: a 63-bit digest of the job seed, the input, the expression.

    The intensity is left out, so variant k of a continuum is the same perturbation at
    every intensity.
    """
    text = f"{job_seed}|{input_checksum}|{expression}|{variant}"
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "big") >> 1


def expand_items(spec: JobSpec, checksums: Sequence[str | None]) -> list[Item]:
    """Every output of ``spec``: inputs x expressions x intensities x variants, in that order.

    ``checksums[k]`` is the sha256 of input k (None if unreadable): it seeds the jitter,
    so a renamed or moved photo keeps its variants.
    """
    template = spec.output_template
    base = spec.render_key()
    items: list[Item] = []
    for k, inp in enumerate(spec.inputs):
        ident = checksums[k] or str(inp.path)
        for e, expression in enumerate(spec.expressions):
            label = expression_label(expression, spec.controls)
            for units, intensity in itertools.product(spec.unit_combos, spec.intensities):
                au = "_".join("au" + code.replace(":", "-") for code in units)
                for variant in range(spec.variants):
                    seed = item_seed(spec.seed, ident, expression, variant)
                    fields = {
                        "stem": inp.path.stem,
                        "name": inp.path.name,
                        "preset": label,
                        "au": au,
                        "intensity": intensity,
                        "variant": variant,
                        "face": inp.face,
                        "index": len(items),
                        "input_index": k,
                        "seed": seed,
                        "suffix": spec.suffix,
                        "format": spec.format,
                    }
                    output = format_output(template, fields, spec.format)
                    key_text = f"{base}|{ident}|{inp.face}|{expression}|{intensity!r}|{seed}"
                    if units:
                        key_text += "|" + "+".join(units)
                    key = hashlib.sha256(key_text.encode()).hexdigest()[:16]
                    items.append(
                        Item(len(items), k, e, intensity, variant, seed, output, key, units)
                    )
    return items


_EXTENSIONS = {"png": (".png",), "jpg": (".jpg", ".jpeg")}


def format_output(template: str, fields: Mapping[str, Any], fmt: str) -> Path:
    """An item's output path (relative to the job's folder) from ``template``."""
    check_template(template)
    try:
        name = template.format(**fields)
    except (KeyError, IndexError, ValueError) as exc:
        allowed = ", ".join(sorted(fields))
        raise UserError(f"--template {template!r}: {exc} (fields: {allowed})") from None
    path = Path(name)
    if path.suffix.lower() not in _EXTENSIONS[fmt]:
        if path.suffix.lower() in (".png", ".jpg", ".jpeg"):
            raise UserError(f"--template {template!r} gives {path.suffix} but --format is {fmt}")
        path = path.with_name(path.name + f".{fmt}")
    if path.is_absolute() or ".." in path.parts or not path.name:
        raise UserError(f"--template {template!r}: {name!r} must stay inside the output folder")
    return path


# --------------------------------------------------------------------------- jitter


def jitter_controls(
    controls: Sequence[ControlVector], jitter: Jitter, seed: int
) -> tuple[ControlVector, ...]:
    """``controls`` perturbed by ``jitter`` from ``seed`` (every vector draws 3 normals).

    Factors are clipped to [0, 4] for d0 and [0.25, 4] for sigma so that every vector stays
    valid; sigma_q follows sigma's factor.
    """
    if not jitter.active:
        return tuple(controls)
    z = np.random.default_rng(seed).standard_normal((len(controls), 3))
    out = []
    for c, (zd, za, zs) in zip(controls, z, strict=True):
        fd = min(max(1.0 + jitter.d0 * float(zd), 0.0), 4.0)
        fs = min(max(1.0 + jitter.sigma * float(zs), 0.25), 4.0)
        sigma = min(max(c.sigma * fs, SIGMA_RANGE[0]), SIGMA_RANGE[1])
        sigma_q = min(max(c.sigma_q * fs, SIGMA_RANGE[0]), SIGMA_RANGE[1])
        out.append(
            c.replace(
                d0=min(c.d0 * fd, SIGMA_RANGE[1]),
                angle=(c.theta + jitter.angle * float(za)) % 360.0,
                sigma=sigma,
                sigma_q=sigma_q,
            )
        )
    return tuple(out)


# --------------------------------------------------------------------------- job files


_NAME = re.compile(r"^[a-z_]+$")

#: At most this many worker processes or Ray actors (each holds a GL context and a copy of
#: the job; more than a machine's or a cluster's cores only queue).
MAX_WORKERS = 256


def load_job(
    path: Path | None, overrides: Mapping[str, Any], *, inputs: Sequence[str | Path] = ()
) -> JobSpec:
    """The job of ``JOB.toml`` (if given) with ``overrides`` (the CLI's options) on top.

    ``overrides`` holds option values by key (:data:`JOB_KEYS`), None for "not given";
    ``inputs`` (the CLI's positional inputs) replace the file's ``inputs`` when given.
    Paths in the file are relative to its folder.
    """
    from elasticgl.io.tomlfile import check_keys, load_toml

    table: dict[str, Any] = {}
    base: Path | None = None
    if path is not None:
        table = dict(load_toml(path, what="job file"))
        check_keys(table, JOB_KEYS, where=str(path))
        base = path.parent
        for key in ("output", "controls", "detail", "detail_landmarks", "landmarks", "protect"):
            if key in table:
                if not isinstance(table[key], str) or not table[key]:
                    raise UserError(f"{path}: {key} must be a path, got {table[key]!r:.60}")
                table[key] = base / table[key]
        if isinstance(table.get("presets"), str):
            table["presets"] = [table["presets"]]
        presets = table.get("presets")
        if isinstance(presets, list):
            table["presets"] = [
                str(base / p) if isinstance(p, str) and p.endswith(".toml") else p for p in presets
            ]
    where = str(path) if path is not None else "options"
    for key, value in overrides.items():
        if value is not None:
            table[key] = value
    if inputs:
        entries: Sequence[Any] = list(inputs)
        base_for_inputs = None
    else:
        entries = table.get("inputs") or []
        base_for_inputs = base
        if isinstance(entries, str):
            entries = [entries]
    if not isinstance(entries, list) or not all(isinstance(e, (str, Path)) for e in entries):
        raise UserError(f"{where}: inputs must be a list of paths, globs, folders or CSVs")
    if "output" not in table:
        raise UserError(f"{where}: no output folder (-o OUTDIR or output = ...)")
    expanded = expand_inputs(entries, base=base_for_inputs)
    landmarks = table.get("landmarks")
    face_value = table.get("face", 0)
    face: int | str = (
        "all"
        if isinstance(face_value, str) and face_value.strip().lower() == "all"
        else _int(face_value, "face", where, minimum=0)
    )
    if landmarks is not None:
        if len(expanded) > 1:
            raise UserError("--landmarks gives one face's points; with several images leave it out")
        expanded = [replace(expanded[0], landmarks=Path(landmarks))]
    if face:
        expanded = [replace(e, face=face) if e.face == 0 else e for e in expanded]
    presets = table.get("presets") or ()
    if isinstance(presets, str):
        presets = (presets,)
    if not isinstance(presets, (list, tuple)) or not all(isinstance(p, str) for p in presets):
        raise UserError(f"{where}: presets must be a list of names, files or blends")
    if len(set(presets)) != len(presets):
        raise UserError(f"{where}: a preset is listed twice in {list(presets)}")
    units = table.get("action_units") or ()
    if isinstance(units, str):
        units = (units,)
    if not isinstance(units, (list, tuple)) or not all(isinstance(u, str) for u in units):
        raise UserError(f"{where}: action_units must be a list of unit codes such as 12:0:1:0.25")
    spec = JobSpec(
        inputs=tuple(expanded),
        output=Path(table["output"]),
        presets=tuple(presets),
        action_units=tuple(units),
        controls=_path(table.get("controls")),
        intensities=parse_intensities(table.get("intensity", 1.0), where=f"{where}: intensity"),
        variants=_int(table.get("variants", 1), "variants", where, minimum=1),
        jitter=parse_jitter(table.get("jitter", 0.0), where=f"{where}: jitter"),
        seed=_int(table.get("seed", 0), "seed", where, minimum=0),
        template=_template(_str(table.get("template"), "template", where), where),
        format=_choice(table.get("format", "png"), FORMATS, "format", where),
        size=_int(table["size"], "size", where, minimum=16) if table.get("size") else None,
        suffix=_str(table.get("suffix", ""), "suffix", where) or "",
        engine=_choice(table.get("engine", "default"), ENGINES, "engine", where),
        workers=_int(table.get("workers", 1), "workers", where, minimum=1, maximum=MAX_WORKERS),
        address=_str(table.get("address"), "address", where),
        export_field=_bool(table.get("export_field", False), "export_field", where),
        flo=_bool(table.get("flo", False), "flo", where),
        manifest=None
        if table.get("manifest") is None
        else _bool(table["manifest"], "manifest", where),
        overwrite=_bool(table.get("overwrite", False), "overwrite", where),
        protect=_regular(_path(table.get("protect")), "protect mask", MAX_IMAGE_BYTES),
        no_fade=_bool(table.get("no_fade", False), "no_fade", where),
        allow_folds=_bool(table.get("allow_folds", False), "allow_folds", where),
        detail=_regular(_path(table.get("detail")), "detail photo", MAX_IMAGE_BYTES),
        detail_landmarks=_regular(
            _path(table.get("detail_landmarks")), "landmark file", MAX_TEXT_BYTES
        ),
        no_detail=_bool(table.get("no_detail", False), "no_detail", where),
        detail_strength=_detail_strength(table.get("detail_strength"), where),
        detail_mode=_detail_mode(table.get("detail_mode"), where),
        creases=_creases(table.get("creases", 1.0), where),
        iterations=_iterations(table.get("iterations"), where),
        field_step=_field_step(table.get("field_step", "auto"), where),
        mouth=_mouth(table.get("mouth", "auto"), base, where),
    )
    _check(spec, where)
    return spec


def _detail_mode(value: Any, where: str) -> str | None:
    """A job's ``detail_mode``: "bands", "ratio" or absent."""
    from elasticgl.core.detail import DETAIL_TRANSFERS

    if value is None or value in DETAIL_TRANSFERS:
        return None if value is None else str(value)
    raise UserError(
        f"{where}: detail_mode must be one of {', '.join(DETAIL_TRANSFERS)}, got {value!r}"
    )


def _mouth(value: Any, base: Path | None, where: str) -> str:
    """A job's ``mouth``: a mode, or a photo's path (relative to the job file)."""
    from elasticgl.face.mouth_spec import MOUTH_MODES, check_mouth_mode

    value = check_mouth_mode(value, where=f"{where}: mouth")
    if value in MOUTH_MODES or value.startswith("donor:") or base is None:
        return value
    return str(base / value)


def _mouth_key(mouth: str) -> str:
    """A mouth option's part of the render key: a photo by its bytes."""
    return _digest_file(Path(mouth)) if mouth != "auto" and Path(mouth).is_file() else mouth


def _check(spec: JobSpec, where: str) -> None:
    if spec.presets and spec.controls is not None:
        raise UserError("give --controls SCENE or --preset NAME|FILE, not both")
    if spec.action_units:
        if spec.controls is not None:
            raise UserError("--au places action units on the landmarks: not with --controls")
        spec.unit_combos  # noqa: B018  (the codes' one-line errors, before any render)
    from elasticgl.io.scene import has_mouth

    if not spec.presets and not spec.action_units:
        if spec.detail is not None:
            raise UserError("--detail needs --preset")
        opens = has_mouth(spec.controls)  # a scene's mouth opens on the landmarks' faces
        if any(i.landmarks is not None for i in spec.inputs) and spec.controls is not None:
            if not opens:
                raise UserError("--landmarks needs --preset (or a scene with a [mouth] table)")
        if any(i.face for i in spec.inputs) and not opens:
            raise UserError("--face needs --preset (or a scene with a [mouth] table)")
    if spec.variants > 1 and not spec.jitter.active:
        raise UserError(
            f"{where}: --variants {spec.variants} needs --jitter SPREAD (or they are equal)"
        )
    if spec.detail_landmarks is not None and spec.detail is None:
        raise UserError("--detail-landmarks gives the --detail photo's points: it needs --detail")
    if spec.flo and not spec.export_field:
        raise UserError("--flo needs --export-field")
    scene_mouth = not spec.presets and not spec.action_units and has_mouth(spec.controls)
    if spec.export_field and (spec.presets or scene_mouth) and spec.mouth != "closed":
        raise UserError(
            "--export-field writes one source position per pixel, which a mouth that opens "
            "does not have between the lips: add --mouth closed (docs/mouth.md)"
        )
    if spec.address is not None and spec.engine != "ray":
        raise UserError("--address needs --engine ray")

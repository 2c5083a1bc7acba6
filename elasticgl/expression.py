"""The expression builder: what a user asks for, turned into one immutable :class:`Expression`.

Every caller that renders an expression (``elasticgl render``, ``animate``, ``batch``,
``preview``, the fit's render and the Python API) describes what it wants in an
:class:`ExpressionRequest` and calls :func:`build_expression`, which

1. parses and validates every user file the request names (the scene, the presets, the
   detail photo and its landmarks): this module never opens a GL context, so a caller that
   builds first and opens its renderer after reports a bad file in the file's own words
   even where EGL is missing;
2. places the presets on each face (:meth:`elasticgl.face.presets.Preset.place`), or takes
   the scene's pixel vectors;
3. applies the intensity, in one place: :func:`elasticgl.core.controls.scale_controls`
   and :func:`~elasticgl.core.controls.scale_strength` (docs/method.md E6), which the
   animation keys use too (placement places at intensity 1; a preset's detail regions are
   placed on the face as the scaled vectors warp it);
4. combines several faces into one render, in one place: :func:`combine_faces`;
5. records what was asked in a :class:`Provenance` that manifests and reports can print.

The fold report (:attr:`Expression.fold_report`) is computed on first use and then kept by
the one fold cache (:data:`elasticgl.core.folds.FOLDS`, keyed by the controls and the
shape, so the report can never describe other controls): callers check cheap limits first
(the renderer's capacity) and only then ask for it.

Extension points
----------------
The coming layers add fields to :class:`ExpressionRequest` and one step each to
:func:`build_expression`, between placement (2) and combination (4), on the per-face
:class:`~elasticgl.face.presets.PlacedExpression` values:

* action units (``--au AU[:INTENSITY]``, on top of presets): a field ``action_units``;
* a mouth layer (``--mouth ...``): a field ``mouth``;
* creases (``--creases S``): a field ``creases``.

Each layer's vectors go through the same :func:`~elasticgl.core.controls.scale_controls` and
:func:`combine_faces`, and each layer adds its own entry to :class:`Provenance`
(:attr:`Provenance.layers`), so the manifests show it without a change to their writers.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from elasticgl.core.controls import ControlVector, scale_controls, scale_strength
from elasticgl.core.folds import FOLD_STEP, FOLDS, FoldReport
from elasticgl.errors import UserError

if TYPE_CHECKING:
    from elasticgl.core.mouth import MouthLayer, SideFolds
    from elasticgl.face.creases import CreaseSpec
    from elasticgl.face.detail import DetailSpec
    from elasticgl.face.presets import PlacedExpression, Preset
    from elasticgl.io.scene import Scene

__all__ = [
    "Expression",
    "ExpressionRequest",
    "Provenance",
    "build_expression",
    "combine_faces",
    "face_motion",
    "mobility_field",
    "scale_controls",
    "scale_strength",
    "scaled_scene_controls",
]


@dataclass(frozen=True)
class ExpressionRequest:
    """What a user asks for: the inputs of :func:`build_expression`.

    Attributes
    ----------
    scene
        A scene file (``--controls``) or a parsed :class:`~elasticgl.io.scene.Scene`; not
        with ``presets``.
    scene_controls
        The scene's vectors already moved into the image (a framed input); default: the
        scene's own.
    presets
        ``(preset, weight)`` pairs: a bundled name, a ``.toml`` file or a parsed
        :class:`~elasticgl.face.presets.Preset`; several make a blend (each placed at
        ``intensity * weight`` and summed, docs/method.md 4.8).
    faces
        The (68, 2) landmarks of each face of the image, largest first (``--face N|all``);
        a preset is placed on each.
    intensity
        Expression intensity s >= 0 (E6): scales every d0 and the detail strength.
    detail_photo, detail_landmarks
        ``--detail PHOTO`` and ``--detail-landmarks FILE`` (or an array).
    detail_strength
        ``--detail-strength S``: the detail strength, replacing intensity * the source's.
    use_detail
        False: ``--no-detail``.
    detail_mode
        ``--detail-mode``: ``"bands"`` (band replacement) or ``"ratio"`` (the ratio image
        of an expressive photo over its own neutral, docs/method.md E8); None: what the
        preset's or scene's ``[detail]`` table says (``transfer``, default bands).
    image_path
        The image's file, if known (a detail photo that is the image itself is skipped).
    landmark_source
        Where ``faces`` came from (a file, "bundled", "detected"), for the provenance.
    protect
        ``--protect MASK.png`` (white = keep still) or the mask as a picture array; a
        scene's own ``protect`` is used when this is None (docs/method.md 4.12).
    protect_face
        True (default): where presets are placed on faces, the displacement also fades to
        0 outside each face's outline and above its estimated hairline.
    label
        How messages name the expression (default: the scene file or the preset).
    action_units
        FACS unit codes (``--au AU[:INTENSITY]``, docs/aus.md), alone or on top of the
        preset: :func:`elasticgl.face.unit_expressions.with_units` (a preset written as
        units composes them with its own, a unit given again replacing its); with a blend,
        one more part of the blend. Not with a scene.
    mouth
        ``--mouth``: ``auto`` (default), ``closed``, ``procedural``, ``donor:NAME`` or a
        photo's path (the same person with the lips apart: face 0's; the other faces take
        ``auto``); a preset with a ``[mouth]`` table then opens the mouth of every face
        (at most :data:`elasticgl.core.mouths.MAX_MOUTHS`; a face whose mouth region meets
        a larger face's keeps its closed variant, with a note; docs/mouth.md). ``closed``:
        every preset's closed variant, the render of before.
    mouth_landmarks
        The mouth photo's landmarks (an array or a file); default: bundled or detected.
    creases
        ``--creases S``: the crease layer's strength (docs/method.md E7), times each
        preset's own ``creases`` (a blend: their mean by weight); 0 (the default here; the
        commands' default is 1) renders without the layer. Presets only: a scene has no
        landmarks to fold.

    Later issues add ``action_units`` and ``mouth`` here (see the module docstring); a
    request without them builds what it builds today.
    """

    scene: str | os.PathLike[str] | Scene | None = None
    scene_controls: tuple[ControlVector, ...] | None = None
    presets: tuple[tuple[str | os.PathLike[str] | Preset, float], ...] = ()
    faces: tuple[np.ndarray, ...] = ()
    intensity: float = 1.0
    detail_photo: str | os.PathLike[str] | None = None
    detail_landmarks: np.ndarray | str | os.PathLike[str] | None = None
    detail_strength: float | None = None
    use_detail: bool = True
    detail_mode: str | None = None
    image_path: str | os.PathLike[str] | None = None
    landmark_source: str | None = None
    label: str | None = None
    action_units: tuple[str, ...] = ()
    mouth: str = "auto"
    mouth_landmarks: np.ndarray | str | os.PathLike[str] | None = None
    protect: str | os.PathLike[str] | np.ndarray | None = None
    protect_face: bool = True
    creases: float = 0.0


@dataclass(frozen=True)
class Provenance:
    """What an expression was built from, for manifests and reports.

    ``layers`` holds one ``(name, value)`` entry per later layer (action units, mouth,
    creases): ``("creases", "S")`` when a preset was placed with creases asked for, S the
    strength used (the request's times the presets').
    """

    presets: tuple[str, ...] = ()
    weights: tuple[float, ...] = ()
    scene: str | None = None
    faces: int = 0
    intensity: float = 1.0
    detail: str | None = None
    detail_strength: float | None = None
    landmarks: str | None = None
    layers: tuple[tuple[str, str], ...] = ()
    #: "bands" or "ratio" (docs/method.md E8) when there is a detail, else None
    detail_mode: str | None = None
    #: what keeps parts of the photo still: "mask.png", "face", "mask.png+face" or None
    protect: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The record as plain JSON/TOML-ready values (None fields left out)."""
        out: dict[str, Any] = {}
        if self.presets:
            out["presets"] = list(self.presets)
            if any(w != 1.0 for w in self.weights):
                out["weights"] = list(self.weights)
        if self.scene is not None:
            out["scene"] = self.scene
        out["faces"] = self.faces
        out["intensity"] = self.intensity
        for key in ("detail", "detail_mode", "detail_strength", "landmarks", "protect"):
            value = getattr(self, key)
            if value is not None:
                out[key] = value
        for name, value in self.layers:
            out[name] = value
        return out

    def describe(self) -> str:
        """One line: ``preset happy on 1 face at intensity 0.5, detail from astronaut.png``."""
        what = (
            "preset " + "+".join(self.presets)
            if self.presets
            else f"scene {self.scene}"
            if self.scene is not None
            else "no vectors"
        )
        faces = f" on {self.faces} face{'s' if self.faces != 1 else ''}" if self.presets else ""
        kind = "ratio detail" if self.detail_mode == "ratio" else "detail"
        detail = f", {kind} from {self.detail}" if self.detail is not None else ", no detail"
        return f"{what}{faces} at intensity {self.intensity:g}{detail}"


def _detail_name(source: object, detail: object) -> str:
    """How the provenance names a detail source: its file; an image given as an array (a
    preset's bundled photo) by where it was named (``happy.toml: [detail]``); else "scene"."""
    if source is None:
        return "scene"
    if isinstance(source, np.ndarray):
        origin = str(getattr(detail, "origin", "detail"))
        return f"{origin} ({source.shape[1]} x {source.shape[0]} image)"
    return str(source)


@dataclass(frozen=True)
class Expression:
    """One expression ready to render: immutable (its tuples and frozen values included).

    Attributes
    ----------
    controls
        The control vectors in pixels, intensity applied, every face's included.
    detail
        The :class:`~elasticgl.face.detail.DetailSpec` at its final strength, or None.
    creases
        The :class:`~elasticgl.face.creases.CreaseSpec` (the faces and the strength), or
        None: no crease layer.
    shape
        (height, width) of the image the vectors are placed on.
    provenance
        What was asked (:class:`Provenance`).
    origin
        How messages name it: the scene file or the preset's file (or name).
    face_notes
        The placement's one-line remarks, one tuple per face (presets only).
    messages
        ``(level, text)`` lines the command line prints in order: ``"warning"`` or
        ``"note"``.
    placed
        The per-face :class:`~elasticgl.face.presets.PlacedExpression` values (presets only).
    mouths
        The mouth layers that part the lips, one per opened face, largest first
        (docs/mouth.md), intensity applied, their interiors made on the image by the
        pipeline; (): the one-sided render. :attr:`mouth` is the first.
    mobility
        float32 (H, W) in [0, 1]: what multiplies the displacement (the protect mask and the
        face's fade, docs/method.md 4.12), or None where nothing is protected. Read-only.
    """

    controls: tuple[ControlVector, ...]
    detail: DetailSpec | None
    shape: tuple[int, int]
    provenance: Provenance
    origin: str = ""
    face_notes: tuple[tuple[str, ...], ...] = ()
    messages: tuple[tuple[str, str], ...] = ()
    placed: tuple[PlacedExpression, ...] = field(default=(), repr=False)
    mouths: tuple[MouthLayer, ...] = field(default=(), repr=False)
    mobility: np.ndarray | None = field(default=None, repr=False, compare=False)
    creases: CreaseSpec | None = None

    @property
    def fold_report(self) -> FoldReport:
        """The fold check of :attr:`controls` on :attr:`shape` (docs/method.md 4.4, with
        :attr:`mobility` 4.12), made on first use (after the caller's cheaper checks) and
        kept by the one fold cache (:data:`elasticgl.core.folds.FOLDS`), where the renderer
        finds it too."""
        return FOLDS.check(self.controls, self.shape, step=FOLD_STEP, mobility=self.mobility)

    @property
    def mouth(self) -> MouthLayer | None:
        """The largest opened face's mouth layer (None: no mouth opens)."""
        return self.mouths[0] if self.mouths else None

    @functools.cached_property
    def mouth_folds(self) -> SideFolds | None:
        """The mouths' per-side fold check, computed once: the face whose sheets come
        nearest a fold (every face's is checked; None without a layer)."""
        if not self.mouths:
            return None
        from elasticgl.core.mouths import find_faces_folds

        checks = find_faces_folds(
            self.controls, self.mouths, self.shape, step=FOLD_STEP, mobility=self.mobility
        )
        return min(checks, key=lambda one: min(one.upper, one.lower))

    @property
    def notes(self) -> tuple[str, ...]:
        """Every face's notes, each once, in order."""
        return tuple(dict.fromkeys(n for one in self.face_notes for n in one))


def combine_faces(placed: Sequence[PlacedExpression]) -> PlacedExpression:
    """Several faces of one image in one render: the union of their vectors (displacement
    is a sum, docs/method.md E6) and the detail of the first (largest) face only, as the
    detail pass takes one photo per render. The one place faces are combined."""
    from elasticgl.face.presets import combine

    if len(placed) == 1:
        return placed[0]
    return replace(combine(placed), detail=placed[0].detail)


def scaled_scene_controls(
    controls: Sequence[ControlVector], intensity: float, origin: str
) -> tuple[ControlVector, ...]:
    """A scene's ``controls`` at ``intensity``, or a one-line error naming the most
    ``--intensity`` allows (a d0 is at most SIGMA_RANGE[1] pixels)."""
    from elasticgl.core.controls import SIGMA_RANGE

    try:
        return scale_controls(controls, intensity)
    except ValueError:
        strongest = max(c.d0 for c in controls)
        raise UserError(
            f"--intensity {intensity:g} is too strong for {origin}: its d0 would pass "
            f"{SIGMA_RANGE[1]:g} px; at most {SIGMA_RANGE[1] / strongest:.4g}"
        ) from None


def _detail_mode(request: ExpressionRequest) -> Any:
    """The request's ``--detail-mode`` (None: the tables' own), checked."""
    from elasticgl.core.detail import DETAIL_TRANSFERS

    mode = request.detail_mode
    if mode is not None and mode not in DETAIL_TRANSFERS:
        raise UserError(f"--detail-mode must be one of {', '.join(DETAIL_TRANSFERS)}, got {mode!r}")
    return mode


def _vector_creases(placed: PlacedExpression | None) -> tuple[tuple[ControlVector, float], ...]:
    """(control, crease strength) of each vector when some vector has its own ``creases``
    (:mod:`elasticgl.face.crease_vectors`), else ()."""
    if placed is None or not placed.creases or len(placed.creases) != len(placed.controls):
        return ()
    return tuple(zip(placed.controls, placed.creases, strict=True))


def _place(
    preset: Preset,
    points: np.ndarray,
    intensity: float,
    request: ExpressionRequest,
    *,
    mouth: bool = False,
) -> PlacedExpression:
    """``preset`` on the face ``points`` at ``intensity``: placed at 1 (opening the mouth
    where ``mouth``), its vectors and jaw drop scaled, then its detail placed on the face
    they warp and its strength scaled."""
    from elasticgl.face.placement import check_intensity, placement_error

    intensity = check_intensity(intensity)
    placed = preset.place(points, use_detail=False, mouth=mouth)
    try:
        controls = scale_controls(placed.controls, intensity)
        placed = replace(
            placed, controls=controls, jaw=placed.jaw * intensity, close=placed.close * intensity
        )
    except ValueError:
        pts = np.asarray(points, dtype=np.float64)
        raise placement_error(preset, pts, placed.frame, intensity) from None
    if not request.use_detail:
        return placed
    placed = preset.place_detail(
        placed,
        points,
        detail_photo=request.detail_photo,
        detail_landmarks=request.detail_landmarks,
        image_path=request.image_path,
        detail_mode=_detail_mode(request),
    )
    if placed.detail is None:
        return placed
    detail = placed.detail.with_strength(scale_strength(placed.detail.strength, intensity))
    return replace(placed, detail=detail)


def _load_scene(scene: Any) -> Scene:
    from elasticgl.io.scene import Scene, load_scene

    return scene if isinstance(scene, Scene) else load_scene(scene)


def _load_preset(preset: Any) -> Preset:
    from elasticgl.face.presets import Preset, load_preset

    return preset if isinstance(preset, Preset) else load_preset(preset)


def _with_action_units(
    request: ExpressionRequest, cache: Mapping[str, Preset]
) -> tuple[tuple[str | os.PathLike[str] | Preset, float], ...]:
    """The request's presets with its action units applied (the action-unit layer)."""
    if not request.action_units:
        return request.presets
    if request.scene is not None:
        raise UserError(
            "--au places action units on the face's landmarks: give it with --preset or "
            "alone, not with --controls"
        )
    from elasticgl.face.unit_expressions import with_units

    if len(request.presets) > 1:  # a blend: the units are one more part
        return (*request.presets, (with_units(None, request.action_units), 1.0))
    if not request.presets:
        return ((with_units(None, request.action_units), 1.0),)
    ((preset, weight),) = request.presets
    base = cache[preset] if isinstance(preset, str) and preset in cache else _load_preset(preset)
    return ((with_units(base, request.action_units), weight),)


def _unit_layer(request: ExpressionRequest) -> tuple[tuple[str, str], ...]:
    """The provenance entry of the action units: ``("action_units", "6+12C")``."""
    if not request.action_units:
        return ()
    from elasticgl.face.action_units import format_units, parse_units

    return (("action_units", format_units(parse_units(request.action_units))),)


def build_expression(
    request: ExpressionRequest,
    *,
    shape: tuple[int, ...],
    presets: Mapping[str, Preset] | None = None,
) -> Expression:
    """Build the :class:`Expression` that ``request`` asks for on an image of ``shape``.

    Parameters
    ----------
    request
        What is asked (:class:`ExpressionRequest`).
    shape
        The image's shape, (height, width, ...).
    presets
        Already parsed presets by name, reused instead of reading their files again (a
        batch's cache).

    Raises
    ------
    UserError
        A file cannot be read or is invalid, the intensity is out of range, or neither a
        scene nor a preset is given. Nothing here touches GL.
    """
    from elasticgl.face.placement import check_intensity

    size = (int(shape[0]), int(shape[1]))
    intensity = check_intensity(request.intensity)
    crease_strength = float(request.creases)
    if not (crease_strength >= 0.0 and crease_strength != float("inf")):
        raise UserError(f"--creases must be a number >= 0, got {request.creases!r}")
    creases: CreaseSpec | None = None
    layers: tuple[tuple[str, str], ...] = ()
    if request.presets and request.scene is not None:
        raise UserError("give --controls SCENE or --preset NAME|FILE, not both")
    requested = _with_action_units(request, presets or {})
    messages: list[tuple[str, str]] = []
    detail: DetailSpec | None = None
    mouth: tuple[MouthLayer, ...] = ()
    face_notes: tuple[tuple[str, ...], ...] = ()
    placed: tuple[PlacedExpression, ...] = ()
    if requested:
        cache = presets or {}
        loaded = [
            (cache[p] if isinstance(p, str) and p in cache else _load_preset(p), float(w))
            for p, w in requested
        ]
        opening = mouth_mode(request.mouth) != "closed"
        per_face = [
            _place_face(loaded, points, intensity, request, mouth=opening)
            for points in request.faces
        ]
        name = "+".join(p.name for p, _ in loaded)
        controls: tuple[ControlVector, ...] = ()
        if opening:
            first = loaded[0][0]
            from elasticgl.face.open_mouths import open_mouths

            per_face, controls, mouths = open_mouths(
                per_face,
                request.faces,
                mouth=request.mouth,
                mouth_landmarks=request.mouth_landmarks,
                named=first.mouth.source if first.mouth is not None else None,
                base=None if first.path is None else Path(first.path).parent,
                reclose=lambda k: _place_face(
                    loaded, request.faces[k], intensity, request, mouth=False
                ),
            )
            for k, why in mouths[1]:
                messages.append(("note", f"{name}: face {k} keeps its mouth closed: {why}"))
            mouth = mouths[0]
        placed = tuple(per_face)
        for k, one in enumerate(placed):
            prefix = f"face {k}: " if len(placed) > 1 else ""
            messages.extend(("warning", f"{name}: {prefix}{text}") for text in one.notes)
        face_notes = tuple(one.notes for one in placed)
        result = combine_faces(placed) if placed else None
        if len(placed) > 1 and any(p.detail is not None for p in placed[1:]):
            messages.append(
                ("note", f"{name}: the detail pass is applied to face 0 (the largest) only")
            )
        if not mouth:
            controls = tuple(result.controls) if result is not None else ()
        detail = result.detail if result is not None else None
        first = loaded[0][0]
        origin = request.label or str(first.path or first.name)
        provenance_presets = tuple(p.name for p, _ in loaded)
        weights = tuple(w for _, w in loaded)
        scene_name = None
        total = sum(abs(w) for _, w in loaded)
        factor = sum(abs(w) * p.creases for p, w in loaded) / total if total > 0 else 0.0
        if crease_strength > 0.0:  # asked for: recorded, even where a preset turns it off
            crease_strength *= factor
            layers = (("creases", f"{crease_strength:g}"),)
        if crease_strength > 0.0 and request.faces:
            from elasticgl.face.creases import CreaseSpec
            from elasticgl.face.open_mouths import MOUTH_MAX_YAW_DEGREES, too_turned_to_open

            turned = [too_turned_to_open(face) is not None for face in request.faces]
            creasing = tuple(f for f, t in zip(request.faces, turned, strict=True) if not t)
            for k in (k for k, t in enumerate(turned) if t):
                messages.append(
                    (
                        "note",
                        f"{origin}: face {k} gets no creases: it is turned more than"
                        f" {MOUTH_MAX_YAW_DEGREES:g} degrees, where the crease maps placed"
                        " from its landmarks miss its skin",
                    )
                )
            if not creasing:
                layers = (("creases", "0"),)  # asked for, but no face takes it: none applied
            else:
                vectors = _vector_creases(result)
                if vectors:
                    layers += (("vector_creases", ",".join(f"{c:g}" for _, c in vectors)),)
                creases = CreaseSpec(creasing, crease_strength, vectors)
    elif request.scene is not None:
        from elasticgl.io.scene import scene_mismatch

        scene = _load_scene(request.scene)
        origin = request.label or str(scene.path or "<scene>")
        if request.scene_controls is None:
            controls = tuple(scene.controls)
            mismatch = scene_mismatch(scene, request.image_path, shape)
            if mismatch is not None:
                messages.append(("warning", mismatch))
        else:
            controls = tuple(request.scene_controls)
        if request.use_detail:
            from elasticgl.face.detail import scene_detail

            scene_notes: list[str] = []
            detail = scene_detail(scene, detail_mode=_detail_mode(request), notes=scene_notes)
            messages.extend(("note", f"{origin}: {text}") for text in scene_notes)
        if not controls and detail is None and scene.path is not None:  # a user's file
            raise UserError(
                f"{origin}: the scene has no [[control]] vectors"
                + ("" if request.use_detail else " (and --no-detail)")
                + ": nothing would change; add [[control]] tables (x, y, sigma, d0, angle)"
            )
        if intensity != 1.0:
            controls = scaled_scene_controls(controls, intensity, origin)
            if detail is not None:
                detail = detail.with_strength(scale_strength(detail.strength, intensity))
        if scene.mouth_table is None and scene.sides:
            messages.append(
                ("warning", f"{origin}: 'side' parts the lips only with a [mouth] table")
            )
        elif scene.mouth_table is not None and mouth_mode(request.mouth) != "closed":
            controls, mouth, closed = _scene_mouths(request, scene, controls, intensity, origin)
            for k, why in closed:
                messages.append(("note", f"{origin}: face {k} keeps its mouth closed: {why}"))
        provenance_presets, weights = (), ()
        scene_name = str(scene.path) if scene.path is not None else "<scene>"
    else:
        raise UserError("nothing to apply: give a scene (--controls) or a preset (--preset)")
    if detail is not None and request.detail_strength is not None:
        detail = detail.with_strength(request.detail_strength)
    mask = request.protect
    if mask is None and request.scene is not None and not request.presets:
        mask = scene.protect
    placed_on_faces = bool(request.presets or request.action_units)  # not a pixel scene
    faces = request.faces if placed_on_faces and request.protect_face else ()
    moving, jaw = face_motion(controls, mouth)
    mobility, protected = mobility_field(mask, faces, size, moving, jaw=jaw)
    source = getattr(detail, "source", None)
    provenance = Provenance(
        presets=provenance_presets,
        weights=weights,
        scene=scene_name,
        faces=len(request.faces) if requested else 0,
        intensity=intensity,
        detail=None if detail is None else _detail_name(source, detail),
        detail_strength=None if detail is None else float(detail.strength),
        detail_mode=None if detail is None else str(getattr(detail, "transfer", "bands")),
        landmarks=request.landmark_source,
        layers=_unit_layer(request)
        + (() if not mouth else (("mouth", "+".join(_mouth_label(m) for m in mouth)),))
        + layers,
        protect=protected,
    )
    return Expression(
        controls=controls,
        detail=detail,
        shape=size,
        provenance=provenance,
        origin=origin,
        face_notes=face_notes,
        messages=tuple(messages),
        placed=placed,
        mouths=mouth,
        mobility=mobility,
        creases=creases,
    )


def face_motion(
    controls: Sequence[ControlVector], mouth: MouthLayer | Sequence[MouthLayer] | None
) -> tuple[tuple[ControlVector, ...], float]:
    """What moves the face, for the width of its fade (:func:`mobility_field`): ``controls``
    with the mouth layers' side vectors, and the largest jaw drop in pixels (0 without)."""
    from elasticgl.core.mouths import as_layers

    layers = as_layers(mouth)
    if not layers:
        return tuple(controls), 0.0
    jaw = max(0.0 if m.jaw is None else float(m.jaw.drop) for m in layers)
    return (*controls, *(c for m in layers for c in (*m.upper, *m.lower))), jaw


def mobility_field(
    mask: str | os.PathLike[str] | np.ndarray | None,
    faces: Sequence[np.ndarray],
    size: tuple[int, int],
    controls: Sequence[ControlVector],
    *,
    jaw: float = 0.0,
) -> tuple[np.ndarray | None, str | None]:
    """The mobility field of a protect ``mask`` (a file or a picture) and of ``faces``'
    default fade for ``controls`` on an image of ``size`` (H, W), and its provenance label
    ("mask.png+face"); (None, None) when nothing is protected (docs/method.md 4.12).

    With a mouth that opens, ``controls`` include its side vectors and ``jaw`` is its jaw
    drop (pixels), which moves the face as a vector of that d0 would: the fade is as wide
    as the strongest of them needs."""
    if not controls or (mask is None and not faces):
        return None, None
    from elasticgl.face.protect import (
        MIN_FADE_PX,
        WIDTH_PER_D0,
        combine,
        face_mobility,
        fade_width,
        mask_mobility,
        read_protect_mask,
    )

    width = fade_width(controls, minimum=max(MIN_FADE_PX, WIDTH_PER_D0 * jaw))
    fields, labels = [], []
    if mask is not None:
        if isinstance(mask, np.ndarray):
            fields.append(mask_mobility(mask, size, width=width))
            labels.append("mask")
        else:
            fields.append(read_protect_mask(mask, size, width=width))
            labels.append(Path(mask).name)
    if faces:
        fields.append(face_mobility(faces, size, minimum=width))
        labels.append("face")
    mobility = combine(*fields)
    if mobility is not None:
        mobility.flags.writeable = False
        if bool(np.all(mobility == 1.0)):  # nothing protected where it could matter
            mobility = None
    return mobility, "+".join(labels)


def expression_inputs(expression: Expression) -> tuple[Path, ...]:
    """The files an expression reads (its detail's source photo, its mouth photo), to
    protect them from -o."""
    source = getattr(expression.detail, "source", None)
    files = [source] if isinstance(source, Path) else []
    spec = None if expression.mouth is None else expression.mouth.source
    photo = getattr(spec, "photo_path", None)
    if isinstance(photo, Path):
        files.append(photo)
    return tuple(files)


def mouth_mode(value: str) -> str:
    """``auto``, ``closed``, ``procedural``, ``donor:NAME``, or ``photo`` for a path."""
    from elasticgl.face.open_mouths import mouth_mode as mode

    return mode(value)


def _place_face(
    loaded: Sequence[tuple[Preset, float]],
    points: np.ndarray,
    intensity: float,
    request: ExpressionRequest,
    *,
    mouth: bool,
) -> PlacedExpression:
    """The presets (a blend: each at ``intensity * weight``, summed) placed on one face."""
    blend = len(loaded) > 1
    parts = [
        _place(preset, points, intensity * weight if blend else intensity, request, mouth=mouth)
        for preset, weight in loaded
    ]
    if not blend:
        return parts[0]
    from elasticgl.face.presets import combine

    return combine(parts)


def _scene_mouths(
    request: ExpressionRequest,
    scene: Scene,
    controls: tuple[ControlVector, ...],
    intensity: float,
    origin: str,
) -> tuple[tuple[ControlVector, ...], tuple[MouthLayer, ...], tuple[tuple[int, str], ...]]:
    """A scene with a ``[mouth]`` table on the image's faces (``request.faces``; none: it
    renders closed): each vector goes to its nearest face with its side
    (:mod:`elasticgl.face.scene_mouth`), each face with vectors drops its jaw by ``jaw``
    IOD times ``intensity``; returns the controls that move both sides, the opened faces'
    layers and the faces left closed (:func:`elasticgl.face.open_mouths.open_mouths`)."""
    from elasticgl.face.mouth_spec import parse_mouth
    from elasticgl.face.open_mouths import open_mouths
    from elasticgl.face.scene_mouth import scene_placements

    table = parse_mouth(scene.mouth_table, where=f"{origin}: [mouth]")
    if not request.faces or not controls:
        return controls, (), ()
    placed = scene_placements(controls, scene.sides, request.faces, table.jaw * intensity)
    _, both, (layers, closed) = open_mouths(
        placed,
        request.faces,
        mouth=request.mouth,
        mouth_landmarks=request.mouth_landmarks,
        named=table.source,
        base=None if scene.path is None else scene.path.parent,
        reclose=lambda k: replace(placed[k], sides=(), jaw=0.0),
    )
    return both, layers, closed


def _mouth_label(layer: MouthLayer) -> str:
    """What a manifest records for a mouth layer: its source's label."""
    return str(getattr(layer.source, "label", "auto"))

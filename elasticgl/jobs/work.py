"""One item of a batch job, rendered: the code every engine's workers run.

:class:`Worker` holds one lazily made :class:`~elasticgl.gpu.renderer.Renderer` (made on
the thread of its first call, where its EGL context is then current) and small caches of
the last image and placed expressions. :meth:`Worker.render` returns an
:class:`ItemResult`: the manifest's fields and the encoded files, which the driver writes.
Nothing here writes to disk, so an engine may run it on another machine.
"""

from __future__ import annotations

import hashlib
import io
import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from elasticgl.errors import FoldWarning, UserError

if TYPE_CHECKING:
    from elasticgl.core.controls import ControlVector
    from elasticgl.core.mouth import MouthLayer

from elasticgl.face.mouth import moved_landmarks
from elasticgl.jobs.fields import field_paths, flo_bytes, npy_bytes, push_forward
from elasticgl.jobs.spec import Item, JobSpec, jitter_controls, parse_expression


@dataclass(frozen=True)
class Task:
    """What a worker needs for one item (picklable; small)."""

    item: Item
    input_path: Path
    input_checksum: str | None
    landmarks_file: Path | None
    face: int | str  # an index, largest face first, or "all"
    points: tuple[tuple[float, float], ...] | None  # detected (or cached); "all": 68 per face
    expression: str


@dataclass
class ItemResult:
    """The manifest fields of one item and the files to write (relative path -> bytes)."""

    index: int
    fields: dict[str, Any]
    files: dict[str, bytes] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    fold_warning: str | None = None


def encode_image(image: np.ndarray, fmt: str, *, quality: int = 95) -> bytes:
    """The bytes :func:`elasticgl.io.images.write_image` writes for ``image`` as ``fmt``."""
    from PIL import Image

    from elasticgl.io.images import to_uint8

    img = Image.fromarray(to_uint8(image))
    pil_format = "JPEG" if fmt == "jpg" else "PNG"
    if pil_format == "JPEG" and img.mode == "RGBA":
        img = img.convert("RGB")
    buffer = io.BytesIO()
    img.save(buffer, format=pil_format, **({"quality": quality} if pil_format == "JPEG" else {}))
    return buffer.getvalue()


def _controls_json(controls: Any) -> str:
    rows = [
        [round(c.x, 4), round(c.y, 4), round(c.sigma, 4), round(c.d0, 4), round(c.theta, 4)]
        + ([] if c.sigma_q == c.sigma else [round(float(c.sigma_q), 4)])
        for c in controls
    ]
    return json.dumps(rows, separators=(",", ":"))


def _provenance_json(provenance: Any) -> str:
    """An expression's :class:`~elasticgl.expression.Provenance` as one JSON object."""
    return json.dumps(provenance.to_dict(), sort_keys=True, separators=(",", ":"))


def _points_json(points: np.ndarray | None) -> str:
    if points is None:
        return ""
    return json.dumps(np.round(np.asarray(points), 3).tolist(), separators=(",", ":"))


def resize_to(image: np.ndarray, size: int) -> tuple[np.ndarray, float, float]:
    """``image`` scaled down (Lanczos) so its long side is at most ``size``; (sx, sy) factors."""
    height, width = image.shape[:2]
    if max(height, width) <= size:
        return image, 1.0, 1.0
    from PIL import Image

    scale = size / max(height, width)
    new = (max(1, round(width * scale)), max(1, round(height * scale)))
    small = np.asarray(Image.fromarray(image).resize(new, Image.Resampling.LANCZOS))
    return small, new[0] / width, new[1] / height


class Worker:
    """Renders items of one job; holds one renderer, made on first use.

    Parameters
    ----------
    spec
        The job.
    renderer
        A renderer to use instead of making one (the caller keeps owning it).
    """

    def __init__(self, spec: JobSpec, renderer: Any = None) -> None:
        self.spec = spec
        self._renderer = renderer
        self._owns_renderer = renderer is None
        self._image_key: tuple[str, int] | None = None
        self._image: tuple[np.ndarray, float, float] | None = None
        self._placed: dict[tuple[Any, ...], Any] = {}
        self._presets: dict[str, Any] = {}
        self._scene: Any = None
        self._original: np.ndarray | None = None
        self._protect: np.ndarray | None = None  # the job's protect mask, read once

    @property
    def renderer(self) -> Any:
        if self._renderer is None:
            from elasticgl.gpu.renderer import Renderer

            try:
                self._renderer = Renderer()
            except RuntimeError as exc:
                raise UserError(str(exc)) from None
        return self._renderer

    def close(self) -> None:
        """Release the renderer if this worker made it."""
        if self._owns_renderer and self._renderer is not None:
            self._renderer.close()
        self._renderer = None

    # ------------------------------------------------------------------ inputs

    def _load_image(self, task: Task, image: np.ndarray | None) -> tuple[np.ndarray, float, float]:
        key = (str(task.input_path), id(image) if image is not None else 0)
        if self._image_key != key or self._image is None:
            from elasticgl.io.images import read_image

            self._placed.clear()  # placed expressions belong to one image
            array = read_image(task.input_path) if image is None else np.asarray(image)
            self._original = array
            self._image = (
                (array, 1.0, 1.0) if self.spec.size is None else resize_to(array, self.spec.size)
            )
            self._image_key = key
        return self._image

    def _points(self, task: Task, scale: tuple[float, float]) -> np.ndarray:
        """The item's landmarks on the (maybe scaled) image."""
        if task.points is not None:
            points = np.array(task.points, dtype=np.float64)
        else:
            from elasticgl.face.landmarks import ALL_FACES, faces_for_image, landmarks_for_image

            assert self._original is not None  # read by the caller before the landmarks
            if task.face == ALL_FACES:
                points = np.concatenate(
                    faces_for_image(task.input_path, self._original, landmarks=task.landmarks_file)
                )
            else:
                points = landmarks_for_image(
                    task.input_path,
                    self._original,
                    landmarks=task.landmarks_file,
                    face=int(task.face),
                )
        if scale != (1.0, 1.0):  # pixel-centre coordinates scale with the image's edges
            points = points * np.array(scale)
        return points

    def _preset(self, name: str) -> Any:
        preset = self._presets.get(name)
        if preset is None:
            from elasticgl.face.presets import load_preset

            preset = self._presets[name] = load_preset(name)
        return preset

    def expression(
        self, task: Task, image: np.ndarray, scale: tuple[float, float]
    ) -> tuple[
        tuple[Any, ...],
        Any,
        np.ndarray | None,
        tuple[str, ...],
        str,
        Any,
        np.ndarray | None,
        Any,
    ]:
        """(controls at the item's intensity, detail spec or None, landmarks, notes, the
        expression's provenance as JSON (empty without an expression), mouth layer or None,
        mobility or None, crease spec or None)."""
        spec, s = self.spec, task.item.intensity
        key = (task.expression, s, task.item.units)
        cached = self._placed.get(key)
        if cached is not None:
            return cached
        from elasticgl.expression import ExpressionRequest, build_expression

        points = None
        notes: tuple[str, ...] = ()
        provenance = ""
        controls: tuple[ControlVector, ...]
        detail: Any
        from dataclasses import replace

        common = ExpressionRequest(
            intensity=s,
            detail_strength=spec.detail_strength,
            use_detail=not spec.no_detail,
            detail_mode=spec.detail_mode,
            image_path=task.input_path,
            action_units=task.item.units,
            mouth=spec.mouth,
            protect=self._protect_for(task, image),
            protect_face=not spec.no_fade,
            creases=spec.creases,
        )
        mouth: tuple[MouthLayer, ...] = ()
        creases = None
        if task.expression == "scene":
            if spec.controls is None:
                controls, detail, mobility = (), None, None
            else:
                from elasticgl.io.scene import load_scene

                if self._scene is None:
                    self._scene = load_scene(spec.controls)
                assert self._original is not None
                scene_faces: tuple[np.ndarray, ...] = ()
                if self._scene.mouth_table is not None and spec.mouth != "closed":
                    from elasticgl.face.landmarks import N_LANDMARKS

                    found = self._points(task, scale)  # a scene's mouth opens on its faces
                    scene_faces = tuple(np.split(found, len(found) // N_LANDMARKS))
                built = build_expression(
                    replace(common, scene=self._scene, faces=scene_faces),
                    shape=image.shape,
                )
                controls, detail, mobility = built.controls, built.detail, built.mobility
                mouth = built.mouths
                provenance = _provenance_json(built.provenance)
                notes = tuple(f"{task.input_path}: {text}" for _, text in built.messages)
        else:
            from elasticgl.face.landmarks import N_LANDMARKS

            points = self._points(task, scale)
            parts = () if task.expression == "units" else parse_expression(task.expression)
            faces = np.split(points, len(points) // N_LANDMARKS)  # several with face "all"
            built = build_expression(
                replace(
                    common,
                    presets=tuple((self._preset(name), weight) for name, weight in parts),
                    faces=tuple(faces),
                    detail_photo=spec.detail,
                    detail_landmarks=spec.detail_landmarks,
                ),
                shape=image.shape,
            )
            controls, detail = built.controls, built.detail
            mouth, mobility = built.mouths, built.mobility
            creases = built.creases
            provenance = _provenance_json(built.provenance)
            notes = tuple(
                dict.fromkeys(
                    f"{task.input_path}: {task.expression}: "
                    + (f"face {k}: " if len(built.face_notes) > 1 else "")
                    + n
                    for k, one in enumerate(built.face_notes)
                    for n in one
                )
            )
        cached = self._placed[key] = (
            controls,
            detail,
            points,
            notes,
            provenance,
            mouth,
            mobility,
            creases,
        )
        return cached

    def _protect_for(self, task: Task, image: np.ndarray) -> np.ndarray | None:
        """The job's protect mask for this input: its own size, scaled as the input is
        (``--size``); another size is a one-line error naming both."""
        if self.spec.protect is None:
            return None
        from elasticgl.io.images import read_image

        if self._protect is None:
            self._protect = read_image(self.spec.protect)
        mask = self._protect
        original = self._original if self._original is not None else image
        if mask.shape[:2] != original.shape[:2]:
            raise UserError(
                f"{task.input_path}: the protect mask {self.spec.protect} is "
                f"{mask.shape[1]}x{mask.shape[0]}, the photo {original.shape[1]}x"
                f"{original.shape[0]}: they must be the same size"
            )
        if mask.shape[:2] != image.shape[:2]:
            from PIL import Image

            size = (int(image.shape[1]), int(image.shape[0]))
            mask = np.asarray(Image.fromarray(mask).resize(size, Image.Resampling.BOX))
        return mask

    # ------------------------------------------------------------------ render

    def render(self, task: Task, image: np.ndarray | None = None) -> ItemResult:
        """Render one item; user errors become a failed result, never an exception."""
        try:
            return self._render(task, image)
        except UserError as exc:
            return failed_result(task, str(exc))
        except (ValueError, RuntimeError, OSError, MemoryError) as exc:
            return failed_result(task, f"{task.input_path}: {type(exc).__name__}: {exc}")

    def _render(self, task: Task, image: np.ndarray | None) -> ItemResult:
        spec, item = self.spec, task.item
        array, sx, sy = self._load_image(task, image)
        controls, detail, points, notes, provenance, mouth, mobility, creases = self.expression(
            task, array, (sx, sy)
        )
        controls = jitter_controls(controls, spec.jitter, item.seed)
        renderer = self.renderer
        count = len(controls) + sum(len(m.upper) + len(m.lower) for m in mouth)
        if count > renderer.capacity:
            raise UserError(
                f"{task.input_path}: {count} control vectors do not fit this GPU's "
                f"uniform block ({renderer.capacity} at most)"
            )
        # the fold check first (the renderer keeps it: the render does not check again)
        report = None
        if controls:
            report = renderer.fold_report(array.shape, controls, mobility=mobility)
        fold_warning = None
        if report is not None and report.folds:
            what = f"{task.input_path}: {item_label(task)}: {report.describe(controls)}"
            if not spec.allow_folds:
                raise UserError(f"{what}; refused (it would smear; --allow-folds renders it)")
            fold_warning = what
        if fold_warning is None and mouth:
            from elasticgl.core.mouths import find_faces_folds

            shape = (int(array.shape[0]), int(array.shape[1]))
            checks = find_faces_folds(controls, mouth, shape, mobility=mobility)
            sides = min(checks, key=lambda one: min(one.upper, one.lower))
            if sides.folds:
                what = f"{task.input_path}: {item_label(task)}: {sides.describe()}"
                if not spec.allow_folds:
                    raise UserError(f"{what}; refused (it would smear; --allow-folds renders it)")
                fold_warning = what
        options = {"iterations": spec.iterations, "field_step": spec.field_step}
        try:
            with warnings.catch_warnings():  # the fold is said above, once, naming the item
                warnings.simplefilter("ignore", FoldWarning)
                out = renderer.render(
                    array,
                    controls,
                    detail=detail,
                    mouth=mouth,
                    mobility=mobility,
                    creases=creases,
                    **options,
                )
        except UserError as exc:
            raise UserError(f"{task.input_path}: {exc}") from None
        data = encode_image(out, spec.format)
        files = {item.output.as_posix(): data}
        fields = _common_fields(task)
        field_name = ""
        if spec.export_field:
            npy_path, flo_path = field_paths(item.output)
            grid = renderer.field(array.shape, controls, mobility=mobility, **options)
            files[npy_path.as_posix()] = npy_bytes(grid)
            field_name = npy_path.as_posix()
            if spec.flo:
                files[flo_path.as_posix()] = flo_bytes(grid)
        fields.update(
            width=int(array.shape[1]),
            height=int(array.shape[0]),
            controls=_controls_json(controls),
            landmarks=_points_json(points),
            output_landmarks=_points_json(
                None if points is None else _moved_landmarks(points, controls, mouth)
            ),
            mouth="+".join(str(getattr(m.source, "label", "auto")) for m in mouth),
            fold_margin=round(report.min_det, 6) if report is not None else 1.0,
            # the crease strength used: the job's, times the presets' (0: no layer)
            creases=0.0 if creases is None else creases.strength,
            output_sha256=hashlib.sha256(data).hexdigest(),
            field=field_name,
            status="ok",
            error="",
            provenance=provenance,
        )
        return ItemResult(item.index, fields, files, notes, fold_warning)


#: The manifest's columns, in order (``provenance``: the expression's
#: :meth:`~elasticgl.expression.Provenance.to_dict` as JSON, empty for an item without one).
COLUMNS = (
    "item",
    "input",
    "input_sha256",
    "face",
    "preset",
    "action_units",
    "intensity",
    "creases",
    "variant",
    "seed",
    "width",
    "height",
    "controls",
    "landmarks",
    "output_landmarks",
    "fold_margin",
    "mouth",
    "output",
    "output_sha256",
    "field",
    "key",
    "status",
    "error",
    "provenance",
)


def item_label(task: Task) -> str:
    """How messages name an item: ``preset happy, intensity 0.5, variant 1``."""
    item = task.item
    return f"{task.expression}, intensity {item.intensity:g}, variant {item.variant}"


def failed_result(task: Task, message: str) -> ItemResult:
    """The result of an item that could not be rendered."""
    fields = _common_fields(task)
    fields.update(status="failed", error=message)
    return ItemResult(task.item.index, fields)


def _common_fields(task: Task) -> dict[str, Any]:
    item = task.item
    fields: dict[str, Any] = dict.fromkeys(COLUMNS, "")
    fields.update(
        item=item.index,
        input=str(task.input_path),
        input_sha256=task.input_checksum or "",
        face=task.face,
        preset=task.expression,
        action_units="+".join(item.units),
        intensity=item.intensity,
        variant=item.variant,
        seed=item.seed,
        output=item.output.as_posix(),
        key=item.key,
    )
    for code in item.units:  # a column per unit (manifest_columns): its intensity
        unit, _, value = code.rpartition(":")
        fields[f"au{unit}"] = float(value)
    return fields


def manifest_columns(spec: JobSpec) -> tuple[str, ...]:
    """The manifest's columns for ``spec``: :data:`COLUMNS`, then ``au<unit>`` for each
    ``--au`` unit (``au12``, ``auR14``) holding that item's intensity of it."""
    return (*COLUMNS, *(f"au{key}" for key in spec.unit_keys))


def _moved_landmarks(
    points: np.ndarray, controls: tuple[ControlVector, ...], mouths: tuple[MouthLayer, ...]
) -> np.ndarray:
    """Where the render takes each face's landmarks (68 per face, faces one after
    another): a face whose mouth opens by its own layer's sheets (the layer whose seam
    starts at its mouth corners), any other by the one-sided map."""
    from elasticgl.face.landmarks import N_LANDMARKS

    pts = np.asarray(points, dtype=np.float64)
    if not mouths:
        return push_forward(pts, controls)
    out = []
    for face in np.split(pts, len(pts) // N_LANDMARKS):
        centre = (face[48] + face[54]) / 2.0
        layer = next((m for m in mouths if np.allclose(m.seam.centre, centre, atol=1e-6)), None)
        out.append(
            push_forward(face, controls)
            if layer is None
            else moved_landmarks(face, controls, layer)
        )
    return np.concatenate(out)

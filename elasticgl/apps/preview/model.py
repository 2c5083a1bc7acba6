"""The preview's editing model: documents, saving, file watching, playback and fold checks.

No GL, no glfw, no ImGui: the window (:mod:`elasticgl.apps.preview.window`) forwards its
events here and draws what this says, and the tests drive it without a display. Vectors,
selection, drags, undo and hit testing are the :class:`elasticgl.apps.preview.editor.Editor`
it holds; everything is in image pixels.

What the window draws each frame is :meth:`PreviewModel.frame_request`: the vectors scaled by
the intensity and the animation's weight (docs/method.md E6), and the detail to blend with its
strength, or none while something moves ("draft while moving").
"""

from __future__ import annotations

import math
import os
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from elasticgl.apps.preview.editor import Editor, View
from elasticgl.apps.preview.files import FileWatch, one_line, save_target
from elasticgl.core.controls import ControlVector, scale_controls
from elasticgl.core.folds import FOLDS
from elasticgl.errors import UserError
from elasticgl.io.timeline import EasingName

#: The vectors must rest this long (seconds) before the fold check runs.
FOLD_CHECK_AFTER_S = 0.3
#: The preview checks folds on this grid (pixels): coarser than a render's, it is interactive.
PREVIEW_FOLD_STEP = 4.0
#: Frames per second of R's recordings.
RECORD_FPS = 30.0
#: At most this many copies of one frame are written when the frames fall behind the clock.
RECORD_CATCH_UP = 5
#: Shader file suffixes the model watches in its shader folder.
SHADER_SUFFIXES = (".frag", ".vert", ".glsl")


@dataclass
class Document:
    """What the vectors came from and where Ctrl+S writes them.

    ``kind`` is ``"preset"`` (landmark-relative, saved back in that form), ``"scene"``
    (pixels) or ``"image"`` (no file yet: saved as a scene). ``path`` is the file on disk
    (watched for changes), ``save_path`` where Ctrl+S writes: ``path`` itself, except for a
    bundled file, which is never overwritten (a copy goes to the output folder).
    """

    kind: str
    path: Path | None
    save_path: Path
    preset: Any = None
    scene: Any = None

    @property
    def label(self) -> str:
        """One line for the panel: kind and file name."""
        if self.kind == "preset":
            name = self.preset.name if self.preset is not None else "?"
            return f"preset {name!r} ({self.path.name if self.path else '-'})"
        if self.kind == "scene":
            return f"scene {self.path.name if self.path else '-'}"
        return "new scene (unsaved)"


@dataclass(frozen=True, eq=False)
class FrameRequest:
    """What to render: ``controls`` (d0 already scaled), ``detail`` (a
    :class:`elasticgl.face.detail.DetailSpec`, or None for the warp only) at ``strength``,
    the ``mouth`` layer that parts the lips (scaled, or None; docs/mouth.md) and
    ``creases`` (a :class:`elasticgl.face.creases.CreaseSpec`, or None: no crease
    layer, docs/method.md E7)."""

    controls: tuple[ControlVector, ...]
    detail: Any
    strength: float
    mouth: Any = None
    #: the document's mobility (the protect mask and the face's fade, docs/method.md 4.12)
    mobility: Any = None

    #: the crease layer (a CreaseSpec, docs/method.md E7), or None
    creases: Any = None

    def same_as(self, other: FrameRequest | None) -> bool:
        """Whether ``other`` renders the same picture (the same detail, mobility and crease objects,
        not copies)."""
        return (
            other is not None
            and other.controls == self.controls
            and other.detail is self.detail
            and other.strength == self.strength
            and other.mouth == self.mouth
            and other.mobility is self.mobility
            and other.creases is self.creases
        )


class PreviewModel:
    """The state the preview window shows and its panel and shortcuts change.

    Parameters
    ----------
    image
        The neutral photo, uint8 (H, W, 3|4).
    image_path
        Its file (for a scene's ``image`` key, bundled landmarks and output names).
    preset, scene
        A bundled preset name or preset file (placed on the face's landmarks), or a scene
        file (pixels); at most one. Neither: no vectors (Ctrl+S writes a new scene).
    landmarks
        (68, 2) landmarks of the face; default: bundled or detected when a preset needs them.
    output_dir
        Where saves of bundled files and numbered outputs go (default: the working directory).
    action_units
        FACS unit codes (``--au``, docs/aus.md) on top of ``preset`` or alone; the panel's
        action unit sliders (:meth:`set_unit`) start from them and the preset's own units.
    detail_mode
        ``--detail-mode``: ``"bands"`` or ``"ratio"`` (docs/method.md E8); None: what the
        preset's or scene's ``[detail]`` table says.

    Raises
    ------
    UserError
        Both ``preset`` and ``scene``, or a file that cannot be read.
    """

    def __init__(
        self,
        image: np.ndarray,
        *,
        image_path: str | os.PathLike[str] | None = None,
        preset: str | os.PathLike[str] | None = None,
        scene: str | os.PathLike[str] | None = None,
        landmarks: np.ndarray | None = None,
        output_dir: str | os.PathLike[str] | None = None,
        action_units: Sequence[str] = (),
        mouth: str = "auto",
        protect: np.ndarray | None = None,
        protect_face: bool = True,
        creases: float = 1.0,
        detail_mode: str | None = None,
    ) -> None:
        #: ``--detail-mode``: "bands", "ratio" (docs/method.md E8) or None (the tables' own)
        self.detail_mode = detail_mode
        if preset is not None and scene is not None:
            raise UserError("give a preset or a scene (--controls), not both")
        if action_units and scene is not None:
            raise UserError("--au places action units on the landmarks: not with --controls")
        self.image = image
        self.image_path = Path(image_path) if image_path is not None else None
        self.output_dir = Path(output_dir) if output_dir is not None else Path.cwd()
        self._landmarks = None if landmarks is None else np.asarray(landmarks, np.float64)
        self.messages: deque[tuple[str, str]] = deque(maxlen=6)  # (level, text)
        self.shader_error: str | None = None
        self.fold_warning: str | None = None
        self.notes: tuple[str, ...] = ()
        #: the folder of shader files watched for hot reload (the window sets it)
        self.shader_folder: Path | None = None

        # state the panel and the shortcuts change
        self.intensity = 1.0
        #: how the preset's mouth opens (``--mouth``: auto, closed, procedural, donor:NAME)
        self.mouth_mode = mouth
        #: the document's mouth layer at intensity 1 (None: the lips stay closed), face 0's
        #: of :attr:`mouths`, every opened face's (a preset's on the face, as placed)
        self.mouth: Any = None
        self.mouths: tuple[Any, ...] = ()
        #: a scene's mouths, opened on its vectors as they are edited (apps/preview/scenes.py)
        self.scene_mouths: Any = None
        #: the opening slider: the mouth layer's scale on top of the weight
        self.opening = 1.0
        self.view = View()  # the canvas's zoom and pan
        self.overlay = True
        self.show_before = False
        self.show_panel = True
        self.show_help = False
        self.detail_enabled = True
        self.detail_strength = 1.0
        self.draft_while_moving = True  # skip the detail pass during drags and playback
        #: the crease strength (``--creases``; the panel's slider); 0: no crease layer
        self.creases = float(creases)
        self._crease_spec: tuple[tuple[object, ...], Any] | None = None
        self.busy = False  # a panel widget (a slider) is being dragged
        self.playing = False
        self.play_time = 0.0
        self.play_speed = 1.0
        self.easing: EasingName = "smoothstep"
        self._timeline: Any = None
        self._timeline_key: tuple[float, str] | None = None
        self._fold_pending: tuple[ControlVector, ...] | None = None  # waiting to rest
        self._fold_failed: tuple[ControlVector, ...] | None = None  # the check raised
        # (mobility, shape, vectors) of fold_warning: not looked up again (that hashes the field)
        self._fold_shown: tuple[Any, ...] | None = None
        self._changed_at = 0.0
        self._recorder: Any = None
        self._record_start = 0.0
        self._record_size: tuple[int, int] | None = None

        self.detail: Any = None  # the DetailSpec of the document, at intensity 1
        #: the action unit sliders: unit key ("12", "R14") -> intensity in [0, 1]
        self.units: dict[str, float] = {}
        self._unit_base: Any = None  # the preset the sliders' units go on (None: units only)
        #: the ``--protect`` picture (white = keep still), and the document's mobility
        #: (that mask and, for a preset, the face's fade; docs/method.md 4.12)
        self.protect = protect
        self.protect_face = protect_face  # False: --no-fade
        self.mobility: np.ndarray | None = None
        #: the same field's two parts for live frames: (the mask's, fixed in the frame; the
        #: face's fade, moved with the head), either None
        self.mobility_parts: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
        self.document = Document("image", None, self._default_save_path())
        self.editor = Editor()
        self._quiet = True  # notes of the first document are shown as info, not warnings
        if preset is not None or action_units:
            self._open_preset(preset, record=False, action_units=action_units)
        elif scene is not None:
            self._open_scene(Path(scene), record=False)
        self._quiet = False
        note: str
        for note in self.notes:
            self.message(note)
        self.watch = FileWatch()
        self.reset_watch()

    def _default_save_path(self) -> Path:
        stem = self.image_path.stem if self.image_path is not None else "scene"
        return self.output_dir / f"{stem}.toml"

    # -- messages ----------------------------------------------------------------------------
    def message(self, text: str, level: str = "info") -> None:
        """Show one line in the panel (``level`` ``info``, ``warning`` or ``error``)."""
        self.messages.append((level, one_line(text)))

    def error(self, text: str) -> None:
        """Show an error line in the panel."""
        self.message(text, "error")

    # -- documents ---------------------------------------------------------------------------
    def landmarks(self) -> np.ndarray:
        """The face's 68 landmarks (bundled, given or detected); UserError if none."""
        if self._landmarks is None:
            from elasticgl.face.landmarks import landmarks_for_image

            try:
                self._landmarks = landmarks_for_image(self.image_path, self.image)
            except UserError as exc:
                raise UserError(f"presets need the face's landmarks: {exc}") from None
        return self._landmarks

    def _open_preset(
        self,
        name_or_path: str | os.PathLike[str] | None,
        *,
        record: bool = True,
        action_units: Sequence[str] = (),
    ) -> None:
        from elasticgl.face.action_units import parse_units
        from elasticgl.face.presets import load_preset
        from elasticgl.face.unit_expressions import with_units

        base = None if name_or_path is None else load_preset(name_or_path)
        preset = with_units(base, action_units) if action_units else base
        assert preset is not None
        self._unit_base = base
        self.units = {s.key: s.intensity for s in parse_units(preset.units)}
        controls, detail, notes = self._place(preset)
        self.mobility = self._mobility(
            presets=((preset, 1.0),), faces=(self.landmarks(),), mouth=self.mouth_mode
        )
        path = preset.path
        self.document = Document(
            "preset",
            path,
            save_target(path, self.output_dir) if path else self._default_save_path(),
            preset=preset,
        )
        self._set_controls(controls, detail, notes, record=record)

    def _place(self, preset: Any) -> tuple[tuple[ControlVector, ...], Any, tuple[str, ...]]:
        """The preset on the face at intensity 1, by the expression builder (the window
        scales it live by :meth:`weight`)."""
        from elasticgl.expression import ExpressionRequest, build_expression

        request = ExpressionRequest(
            presets=((preset, 1.0),),
            faces=(self.landmarks(),),
            image_path=self.image_path,
            mouth=self.mouth_mode,
            detail_mode=self.detail_mode,
        )
        try:
            built = build_expression(request, shape=self.image.shape)
        except UserError as exc:  # the detail photo is missing or unreadable: warp only
            built = build_expression(replace(request, use_detail=False), shape=self.image.shape)
            self.mouth, self.mouths, self.scene_mouths = built.mouth, built.mouths, None
            return built.controls, None, (*built.notes, f"detail off: {exc}")
        # the vectors that move both sides are edited; the mouth layer (its side vectors
        # and jaw) scales with the intensity and the opening slider
        self.mouth, self.mouths, self.scene_mouths = built.mouth, built.mouths, None
        return built.controls, built.detail, built.notes

    def _mobility(self, **request: Any) -> np.ndarray | None:
        """The document's mobility, by the expression builder (None: nothing protected)."""
        from elasticgl.expression import (
            ExpressionRequest,
            build_expression,
            face_motion,
            mobility_field,
        )

        built = build_expression(
            ExpressionRequest(
                use_detail=False, protect=self.protect, protect_face=self.protect_face, **request
            ),
            shape=self.image.shape,
        )
        shape = built.shape
        mask = self.protect
        scene = request.get("scene")
        if mask is None and scene is not None:
            mask = scene.protect
        faces = request.get("faces", ()) if self.protect_face and scene is None else ()
        moving, jaw = face_motion(built.controls, built.mouths)  # a mouth's sides and jaw too
        fixed = mobility_field(mask, (), shape, moving, jaw=jaw)[0] if mask is not None else None
        face = mobility_field(None, faces, shape, moving, jaw=jaw)[0] if faces else None
        self.mobility_parts = (fixed, face)
        return built.mobility

    def _open_scene(self, path: Path, *, record: bool = True) -> None:
        from elasticgl.face.detail import scene_detail
        from elasticgl.io.scene import load_scene

        scene = load_scene(path)
        notes: tuple[str, ...] = ()
        try:
            detail = scene_detail(scene, detail_mode=self.detail_mode)  # type: ignore[arg-type]
        except UserError as exc:
            detail, notes = None, (f"detail off: {exc}",)
        self.adopt_scene(scene, save_target(path, self.output_dir))
        self.mobility = self._mobility(scene=scene) if scene.controls else None
        self._set_controls(scene.controls, detail, notes, record=record, sides=scene.sides)

    def adopt_scene(self, scene: Any, save_path: Path) -> None:
        """Make the parsed ``scene`` (a file on disk) the document, saved to ``save_path``;
        its ``[mouth]`` table opens the photo's faces' mouths on the editor's vectors."""
        from elasticgl.apps.preview.scenes import scene_mouths

        self.document = Document("scene", scene.path, save_path, scene=scene)
        self.mouth, self.mouths = None, ()  # the split of each frame's vectors opens them
        self.scene_mouths = scene_mouths(self, scene)

    def _set_controls(
        self,
        controls: tuple[ControlVector, ...],
        detail: Any,
        notes: tuple[str, ...],
        *,
        record: bool,
        sides: Sequence[str | None] = (),
    ) -> None:
        self.editor.replace_all(controls, record=record, sides=sides)
        self.detail = detail
        self.notes = notes
        if not self._quiet:
            for note in notes:
                self.message(note, "warning")

    # -- action units --------------------------------------------------------------------
    def unit_sliders(self) -> list[tuple[str, str, float]]:
        """(key, label, intensity) of every action unit slider: each unit of the library
        (both sides), then the one-sided keys the document uses."""
        from elasticgl.face.action_units import load_library

        library = load_library()
        keys = [str(u.number) for u in library]
        keys += [k for k in self.units if k not in keys]
        out = []
        for key in keys:
            unit = library.unit(int(key.lstrip("LR")))
            out.append((key, f"AU{key} {unit.name}", float(self.units.get(key, 0.0))))
        return out

    def set_unit(self, key: str, value: float) -> bool:
        """Set one action unit's intensity (a slider; 0 takes it away) and rebuild the
        expression: the units on the document's preset (its vector edits are replaced).
        False, with the error shown, if it fails."""
        from elasticgl.face.unit_expressions import with_units

        if self.document.kind == "scene":
            self.error("action units need a preset or none, not a scene")
            return False
        units = dict(self.units)
        units[key] = min(1.0, max(0.0, float(value)))
        try:
            codes = [f"{k}:{v:g}" for k, v in units.items()]
            preset = with_units(self._unit_base, codes)
            controls, detail, notes = self._place(preset)
        except (UserError, ValueError) as exc:
            self.error(str(exc))
            return False
        self.units = units
        self.document = Document("preset", None, self.document.save_path, preset=preset)
        self._set_controls(controls, detail, notes, record=True)
        return True

    def load_preset(self, name_or_path: str | os.PathLike[str]) -> bool:
        """Switch to a preset (the panel's picker); False, with the error shown, if it fails."""
        try:
            self._open_preset(name_or_path)
        except (UserError, ValueError, OSError) as exc:
            self.error(str(exc))
            return False
        self.reset_watch()
        self.message(f"loaded {self.document.label}")
        return True

    # -- files on disk -----------------------------------------------------------------------
    def watched_files(self) -> list[Path]:
        """The shader files (when :attr:`shader_folder` is set), then the document's file."""
        files: list[Path] = []
        if self.shader_folder is not None:
            files = sorted(p for p in self.shader_folder.glob("*") if p.suffix in SHADER_SUFFIXES)
        if self.document.path is not None:
            files.append(self.document.path)
        return files

    def reset_watch(self) -> None:
        """Take the watched files as they are now (after our own writes)."""
        self.watch.reset(self.watched_files())

    def poll_files(self) -> bool:
        """Reload the document if its file changed on disk (an unreadable edit is shown as an
        error and the vectors stay); True when a shader file changed (the window recompiles)."""
        changed = self.watch.changed(self.watched_files())
        if not changed:
            return False
        doc = self.document.path
        if doc is not None and doc in changed and self.watch.signatures.get(doc) is not None:
            self._reload_document()
        return any(p != doc for p in changed)

    def _reload_document(self) -> None:
        doc = self.document
        try:
            if doc.kind == "preset":
                self._open_preset(doc.path)
            else:
                self._open_scene(doc.path)  # type: ignore[arg-type]
        except (UserError, ValueError) as exc:
            self.error(str(exc))
            return
        self.message(f"reloaded {self.document.label}")

    def shaders_compiled(self, error: str | None) -> None:
        """Record the result of a shader reload: the compiler's message, or None when all
        compiled (a message says so when they failed before)."""
        if error is not None:
            self.shader_error = one_line(error)
            return
        if self.shader_error is not None:
            self.message("shaders compile again")
        self.shader_error = None

    def save(self, path: str | os.PathLike[str] | None = None) -> Path:
        """Write the current vectors atomically (Ctrl+S): a preset in its landmark-relative
        form, otherwise a scene in pixels that renders as the window shows it: the intensity
        is baked into d0, and intensity times the detail slider into ``[detail] strength``;
        with the detail switched off the scene is written without ``[detail]``."""
        target = Path(path) if path is not None else self.document.save_path
        if self.document.kind == "preset":
            self._save_preset(target)
        else:
            self._save_scene(target)
        self.reset_watch()
        return target

    def _save_preset(self, target: Path) -> None:
        from elasticgl.face.presets import load_preset, save_preset

        # vectors left as placed keep their own form (anchor mix, goal, mirror pair);
        # only edited or added ones are re-anchored to their nearest landmark
        controls = self.editor.controls
        if self.mouth is not None:  # the mouth layer's side vectors, as placed, go too
            controls = (*controls, *self.mouth.upper, *self.mouth.lower)
        edited = self.document.preset.with_pixel_controls(
            controls, self.landmarks(), mouth=self.mouth is not None
        )
        save_preset(target, edited)
        saved = load_preset(target)  # what is on disk (it round-trips exactly)
        self.document = Document("preset", target, target, preset=saved)
        # the detail regions sit on the landmarks as the vectors move them: place them
        # again for the saved vectors, so the window shows what 'render --preset' gives
        _controls, self.detail, _notes = self._place(saved)
        self.message(f"saved preset {saved.name!r} (landmark-relative) to {target}")

    def _save_scene(self, target: Path) -> None:
        from elasticgl.apps.preview.scenes import save_scene_document

        save_scene_document(self, target)

    def numbered(self, suffix: str) -> Path:
        """The first free ``<image>-preview-NNN<suffix>`` in the output folder (P and R)."""
        stem = self.image_path.stem if self.image_path is not None else "elasticgl"
        for n in range(1, 10000):
            candidate = self.output_dir / f"{stem}-preview-{n:03d}{suffix}"
            if not candidate.exists():
                return candidate
        raise UserError(f"{self.output_dir}: too many {stem}-preview-*{suffix} files")

    # -- R: recording the window -----------------------------------------------------------
    @property
    def recording(self) -> bool:
        """Whether R's recording is running."""
        return self._recorder is not None

    def start_recording(
        self, now: float, size: tuple[int, int], path: str | os.PathLike[str] | None = None
    ) -> Path:
        """Start an MP4 of the window at :data:`RECORD_FPS` (default file: a numbered one);
        ``now`` is the clock's time, ``size`` the frames' (width, height)."""
        from elasticgl.io.video import open_video

        target = Path(path) if path is not None else self.numbered(".mp4")
        self._recorder = open_video(target, fps=RECORD_FPS)
        self._record_start = now
        self._record_size = size
        self.message(f"recording to {target} (R stops)")
        return target

    def stop_recording(self, reason: str = "") -> Path | None:
        """Finish the recording; its file, or None when nothing was recorded."""
        recorder, self._recorder = self._recorder, None
        if recorder is None:
            return None
        try:
            frames = recorder.frames_written
            if frames:
                recorder.close()
            else:
                recorder.abort()
        except (UserError, OSError, ValueError) as exc:
            self.error(f"recording failed: {exc}")
            return None
        if frames:
            self.message(f"recorded {frames} frames to {recorder.path}{reason}")
            return Path(recorder.path)
        return None

    def frames_due(self, now: float, size: tuple[int, int]) -> int:
        """How many frames the recording needs now to keep pace with the clock (0 when it
        is ahead or not recording, at most :data:`RECORD_CATCH_UP`); a window resized since
        the start stops it (a video has one size)."""
        if self._recorder is None:
            return 0
        if size != self._record_size:
            self.stop_recording(" (stopped: the window was resized)")
            return 0
        due = int((now - self._record_start) * RECORD_FPS) + 1 - self._recorder.frames_written
        return max(0, min(due, RECORD_CATCH_UP))

    def record(self, frame: np.ndarray, count: int = 1) -> None:
        """Write ``frame`` (uint8 (H, W, 3)) ``count`` times; a failure ends the recording."""
        if self._recorder is None:
            return
        try:
            for _ in range(count):
                self._recorder.write(frame)
        except (UserError, OSError, ValueError) as exc:
            self._recorder = None  # write() aborted it
            self.error(f"recording failed: {exc}")

    # -- the view ---------------------------------------------------------------------------
    def face_bounds(self) -> tuple[float, float, float, float] | None:
        """(x0, y0, x1, y1) image pixels around the face, for "fit the face" (F): its
        landmarks, or, without any, the vectors' 1-sigma circles; None (and a message) when
        there is neither."""
        try:
            points = self.landmarks()
        except UserError:
            controls = self.editor.controls
            if not controls:
                self.message("no face to frame: no landmarks and no vectors")
                return None
            r = np.array([max(c.sigma, c.sigma_q) for c in controls])
            xy = np.array([(c.x, c.y) for c in controls])
            lo, hi = (xy - r[:, None]).min(axis=0), (xy + r[:, None]).max(axis=0)
            return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
        lo, hi = points.min(axis=0), points.max(axis=0)
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))

    # -- undo and the toggles the shortcuts make ---------------------------------------------
    def undo(self) -> bool:
        """Undo one step (Ctrl+Z); says so when there is nothing to undo."""
        if self.editor.undo():
            return True
        self.message("nothing to undo")
        return False

    def redo(self) -> bool:
        """Redo one step (Ctrl+Shift+Z, Ctrl+Y); says so when there is nothing to redo."""
        if self.editor.redo():
            return True
        self.message("nothing to redo")
        return False

    def escape(self) -> None:
        """Esc: close the help if it is shown, otherwise deselect."""
        if self.show_help:
            self.show_help = False
        else:
            self.editor.selected = None

    # -- intensity and playback --------------------------------------------------------------
    def set_intensity(self, value: float) -> None:
        """The global intensity s >= 0 (docs/method.md E6): every d0 and the detail scale by it."""
        value = float(value)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"intensity must be a finite number >= 0, got {value!r}")
        self.intensity = value

    def play(self, playing: bool = True) -> None:
        """Start (or pause) the neutral -> expression animation."""
        self.playing = bool(playing)

    def stop(self) -> None:
        """Stop the animation and rewind it to neutral."""
        self.playing = False
        self.play_time = 0.0

    def advance(self, dt: float) -> None:
        """``dt`` seconds passed: the animation moves on while it plays."""
        if self.playing:
            self.play_time += dt

    def weight(self) -> float:
        """The expression's weight this frame: intensity times the animation's weight."""
        if not self.playing and self.play_time == 0.0:
            return self.intensity
        return self.intensity * self._animation_weight()

    def _animation_weight(self) -> float:
        from elasticgl.io.timeline import Timeline

        key = (self.play_speed, self.easing)
        if self._timeline is None or self._timeline_key != key:
            self._timeline = Timeline.from_presets(
                ["expression"],
                duration=4.0 / self.play_speed,
                ease=self.easing,
                loop="ping-pong",
                hold=0.4 / self.play_speed,
            )
            self._timeline_key = key
        return float(self._timeline.weights(self.play_time).get("expression", 0.0))

    @property
    def moving(self) -> bool:
        """Whether a gesture (a drag on the canvas or a panel slider) or playback is going on."""
        return self.editor.drag is not None or self.playing or self.busy

    def effective_controls(self) -> tuple[ControlVector, ...]:
        """The vectors rendered this frame (the editor's, d0 scaled by :meth:`weight`)."""
        return scale_controls(self.editor.controls, self.weight())

    def frame_request(self) -> FrameRequest:
        """What to render now: the effective vectors and the detail, or none when it is off,
        absent, or waiting for a gesture or playback to end ("draft while moving"; the
        detail pass costs several warps on software GL)."""
        controls = self.effective_controls()
        mouth: Any = None
        layers: tuple[Any, ...] = self.mouths
        if self.scene_mouths is not None:  # a scene's: its vectors split as they are now
            both, layers = self.scene_mouths.split(self.editor.controls, self.editor.sides)
            if layers and self.opening > 0 and self.weight() > 0:
                controls = scale_controls(both, self.weight())
        if layers and self.opening > 0 and self.weight() > 0:
            scaled = tuple(layer.scaled(self.weight() * self.opening) for layer in layers)
            mouth = scaled[0] if len(scaled) == 1 else scaled
        detail = self.detail if self.detail_enabled else None
        if detail is not None and self.draft_while_moving and self.moving:
            detail = None
        creases = self.crease_spec()  # one cheap pass: drawn while moving too
        if detail is None:
            return FrameRequest(controls, None, 0.0, mouth, self.mobility, creases)
        return FrameRequest(
            controls,
            detail,
            detail.strength * self.detail_strength * self.weight(),
            mouth,
            self.mobility,
            creases,
        )

    def crease_spec(self) -> Any:
        """The crease layer of what is shown (docs/method.md E7): a
        :class:`~elasticgl.face.creases.CreaseSpec` of the face at :attr:`creases` times
        the preset's own ``creases``, kept while neither changes (so the pipeline prepares
        its map once); None at strength 0 or without the face's landmarks (a scene opened
        without them is not made to detect them)."""
        if self.creases <= 0.0 or self._landmarks is None:
            return None
        preset = self.document.preset if self.document.kind == "preset" else None
        strength = self.creases * (preset.creases if preset is not None else 1.0)
        key = (id(self._landmarks), strength, id(preset))
        if self._crease_spec is None or self._crease_spec[0] != key:
            from elasticgl.face.creases import CreaseSpec

            vectors: tuple[Any, ...] = ()
            if preset is not None and any(v.creases != 1.0 for v in preset.vectors):
                # vectors with their own creases = S: their shares of the preset's motion
                # as placed (face/crease_vectors.py), not followed through edits
                placed = preset.place(self._landmarks, use_detail=False)
                if placed.creases:
                    vectors = tuple(zip(placed.controls, placed.creases, strict=True))
            spec = CreaseSpec((self._landmarks,), strength, vectors) if strength > 0.0 else None
            self._crease_spec = (key, spec)
        return self._crease_spec[1]

    @property
    def opens_mouth(self) -> bool:
        """Whether the document parts the lips (a preset's mouth, a scene's ``[mouth]``)."""
        return bool(self.mouths) or self.scene_mouths is not None

    def set_opening(self, value: float) -> None:
        """The mouth's opening (the panel's slider): its side vectors and jaw drop times
        ``value`` >= 0 on top of the intensity (0: the lips stay closed; docs/mouth.md)."""
        value = float(value)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"opening must be a finite number >= 0, got {value!r}")
        self.opening = value

    def detail_failed(self, exc: Exception) -> None:
        """The detail could not be prepared for the image: switch it off and say why."""
        self.error(f"detail off: {exc}")
        self.detail = None

    # -- fold check --------------------------------------------------------------------------
    def check_folds(self, now: float, controls: tuple[ControlVector, ...] | None) -> None:
        """Warn (:attr:`fold_warning`) when ``controls``, the vectors shown, fold the warp
        (docs/method.md E2); checked once they rested :data:`FOLD_CHECK_AFTER_S` seconds
        (``now``, a monotonic clock), never during a drag or playback."""
        if controls is None or self.editor.drag is not None or self.playing:
            return
        shown = self._fold_shown
        if shown and shown[0] is self.mobility and shown[1:] == (self.image.shape, controls):
            return
        shape = self.image.shape[:2]
        # the results are the one fold cache's; what is kept here is only the debounce
        report = FOLDS.get(controls, shape, step=PREVIEW_FOLD_STEP, mobility=self.mobility)
        if report is None:
            if controls == self._fold_failed:
                return
            if controls != self._fold_pending:
                self._fold_pending = controls
                self._changed_at = now
            if now - self._changed_at < FOLD_CHECK_AFTER_S:
                return
            try:
                with np.errstate(under="ignore"):
                    report = FOLDS.check(
                        controls, shape, step=PREVIEW_FOLD_STEP, mobility=self.mobility
                    )
            except (FloatingPointError, ValueError):  # a check, never a reason to stop
                self._fold_failed = controls
                return
        self.fold_warning = report.describe(controls) if report.folds else None
        self._fold_shown = (self.mobility, self.image.shape, controls)

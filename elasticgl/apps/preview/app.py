"""The preview's app object: its view state, its shortcuts and its per-frame logic.

The glfw window (:mod:`elasticgl.apps.preview.window`) owns the window, the OpenGL context
and the event loop, and hands events to a :class:`PreviewApp`, as moderngl-window's window
hands them to its ``WindowConfig``. The app holds what the user sees and does: the
:class:`~elasticgl.apps.preview.model.PreviewModel` (documents, playback, files), where the
image sits on the canvas (:class:`~elasticgl.apps.preview.editor.Letterbox`), the mouse and
keyboard gestures, and when the pipeline renders. It imports no moderngl, glfw or ImGui:
GL work goes through the :class:`Host` (the window) and the pipeline it was given, so the
app runs with a headless pipeline and a stand-in host, no display needed.

Shortcuts are one table, :data:`KEYMAP`: named keys (glfw's key names without ``KEY_``)
bound to named actions (:data:`ACTIONS`). The window translates its key codes to those
names; nothing else knows a key code.

Coordinates: the cursor is in window units ("screen coordinates"); the framebuffer may have
more pixels (HiDPI). The letterbox is in framebuffer pixels so the GL viewport is exact.
"""

from __future__ import annotations

import math
import os
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

from elasticgl.apps.preview.editor import ZOOM_STEP, Letterbox
from elasticgl.apps.preview.model import FrameRequest, PreviewModel
from elasticgl.core.controls import ControlVector
from elasticgl.errors import UserError

if TYPE_CHECKING:
    from elasticgl.apps.preview.live import LiveFeed
    from elasticgl.gpu.pipeline import Pipeline

#: The panel's width in window units.
PANEL_WIDTH = 360
#: The green direction point is drawn at least this far (window units) from the red one.
MIN_HANDLE = 26.0
#: How near (window units) the cursor must be to a red or green point to grab it.
HIT_RADIUS = 9.0
#: Two presses within this many seconds and window units are a double-click.
DOUBLE_CLICK_S = 0.35
DOUBLE_CLICK_PX = 6.0
#: Files on disk are checked for changes this often (seconds).
POLL_FILES_S = 0.25
#: Seconds without events after which an idle window waits for events instead of polling.
IDLE_AFTER_S = 1.0


class Host(Protocol):
    """What the app asks of the window that holds it."""

    def make_current(self) -> None:
        """Make the window's GL context current on this thread."""

    def reload_programs(self) -> str | None:
        """Recompile every program; the shader error's message, or None when all compiled
        (on an error the last good programs stay)."""

    def request_close(self) -> None:
        """Ask the window to close (after this frame)."""


class Overlays(Protocol):
    """What the app reads from the panel (:class:`elasticgl.apps.preview.panel.Panel`)."""

    busy: bool
    overlay_rects: list[tuple[float, float, float, float]]


class Binding(NamedTuple):
    """One shortcut: ``key`` (glfw's name without ``KEY_``: ``"Z"``, ``"KP_0"``,
    ``"DELETE"``) with or without Ctrl (or Cmd) runs the action ``action``.

    ``shift`` None matches either state; ``repeat`` False ignores the key's auto-repeat.
    """

    key: str
    action: str
    ctrl: bool = False
    shift: bool | None = None
    repeat: bool = True


#: Every shortcut, first match wins (help text: `elasticgl.apps.preview.panel.SHORTCUTS`).
KEYMAP: tuple[Binding, ...] = (
    Binding("Z", "redo", ctrl=True, shift=True),
    Binding("Y", "redo", ctrl=True),
    Binding("Z", "undo", ctrl=True),
    Binding("S", "save", ctrl=True, repeat=False),
    Binding("Q", "quit", ctrl=True),
    *(Binding(k, "zoom_in", ctrl=c) for c in (True, False) for k in ("EQUAL", "KP_ADD")),
    *(Binding(k, "zoom_out", ctrl=c) for c in (True, False) for k in ("MINUS", "KP_SUBTRACT")),
    Binding("DELETE", "delete"),
    Binding("BACKSPACE", "delete"),
    Binding("P", "screenshot", repeat=False),
    Binding("R", "record", repeat=False),
    Binding("H", "help", repeat=False),
    Binding("F1", "help", repeat=False),
    Binding("SPACE", "play", repeat=False),
    Binding("B", "before_after", repeat=False),
    Binding("O", "overlay", repeat=False),
    Binding("ESCAPE", "escape", repeat=False),
    Binding("F", "fit_face", repeat=False),
    Binding("0", "fit_image", repeat=False),
    Binding("KP_0", "fit_image", repeat=False),
)


def action_for(key: str, *, ctrl: bool, shift: bool, repeat: bool) -> str | None:
    """The action :data:`KEYMAP` binds to ``key`` with these modifiers, or None."""
    for binding in KEYMAP:
        if (
            binding.key == key
            and binding.ctrl == ctrl
            and (binding.shift is None or binding.shift == shift)
            and (binding.repeat or not repeat)
        ):
            return binding.action
    return None


class PreviewApp:
    """The preview's state and per-frame logic, driven by a window (or a test).

    Parameters
    ----------
    model
        The GL-free document, playback and file state.
    pipeline
        The :class:`elasticgl.gpu.pipeline.Pipeline` that renders the face, its image set.
    host
        The window (:class:`Host`): context, program reloads, closing.
    clock
        Seconds, monotonic.
    panel
        The panel's busy flag and floating windows (None: no panel drawn).
    """

    def __init__(
        self,
        model: PreviewModel,
        pipeline: Pipeline,
        *,
        host: Host,
        clock: Callable[[], float],
        panel: Overlays | None = None,
    ) -> None:
        self.model = model
        self.pipeline = pipeline
        self.host = host
        self.clock = clock
        self.panel = panel
        self._cursor = (0.0, 0.0)  # window units
        self.panning = False  # the middle button is dragging the image
        self._last_press: tuple[float, float, float] | None = None  # time, x, y
        self._rendered: FrameRequest | None = None  # what the pipeline's output shows
        self._last_frame: float | None = None
        self._last_event = clock()
        self._next_poll = 0.0
        self.frame_ms: deque[float] = deque(maxlen=120)  # wall time between frames
        self.work_ms: deque[float] = deque(maxlen=120)  # time spent inside a frame
        self.renders = 0  # pipeline renders (a frame with no change renders nothing)
        self._fb_size = (1, 1)
        self._win_size = (1, 1)
        #: Live video (``preview --camera`` / ``--source``): each new frame is rendered
        #: with the editor's vectors carried to its face (None: the photo).
        self.live: LiveFeed | None = None
        self.letterbox = self.relayout()

    # -- geometry ----------------------------------------------------------------------------
    def on_framebuffer_size(self, width: int, height: int) -> None:
        """The framebuffer's new size in pixels (the layout follows at the next frame)."""
        self._fb_size = (max(1, int(width)), max(1, int(height)))

    def on_window_size(self, width: int, height: int) -> None:
        """The window's new size in window units."""
        self._win_size = (max(1, int(width)), max(1, int(height)))

    @property
    def framebuffer_size(self) -> tuple[int, int]:
        """(width, height) of the window's framebuffer in pixels (as of this frame)."""
        return self._fb_size

    @property
    def window_size(self) -> tuple[int, int]:
        """(width, height) of the window in window units (cursor coordinates)."""
        return self._win_size

    @property
    def pixel_ratio(self) -> tuple[float, float]:
        """Framebuffer pixels per window unit (2 on a typical HiDPI display)."""
        (fw, fh), (ww, wh) = self._fb_size, self._win_size
        return (fw / ww, fh / wh)

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) of the image in pixels."""
        return self.pipeline.size

    def canvas_right(self) -> float:
        """The canvas's right edge in window units (the panel is to its right)."""
        return self.window_size[0] - (PANEL_WIDTH if self.model.show_panel else 0)

    def _canvas(self) -> tuple[float, float, float, float]:
        """The canvas left of the panel, framebuffer pixels (x, y, width, height)."""
        fw, fh = self.framebuffer_size
        panel = PANEL_WIDTH * self.pixel_ratio[0] if self.model.show_panel else 0.0
        return (0.0, 0.0, max(1.0, fw - panel), float(fh))

    def _layout(self) -> Letterbox:
        return self.model.view.box(self.image_size, self._canvas())

    def relayout(self) -> Letterbox:
        """Place the image on the canvas again (after a size or view change); the new
        :class:`~elasticgl.apps.preview.editor.Letterbox`."""
        self.letterbox = self._layout()
        return self.letterbox

    def zoom(self, factor: float, at: tuple[float, float] | None = None) -> None:
        """Zoom by ``factor`` about window position ``at`` (default: the canvas's centre)."""
        rx, ry = self.pixel_ratio
        if at is None:
            cx, cy, cw, ch = self._canvas()
            fx, fy = cx + cw / 2, cy + ch / 2
        else:
            fx, fy = at[0] * rx, at[1] * ry
        self.model.view.zoom_at(self.letterbox, fx, fy, factor)
        self.letterbox = self._layout()

    def fit_face(self) -> None:
        """Frame the face's landmarks (F); without landmarks, the vectors."""
        bounds = self.model.face_bounds()
        if bounds is not None:
            self.model.view.frame(bounds, self.image_size, self._canvas())
            self.letterbox = self._layout()

    def fit_image(self) -> None:
        """Show the whole image again (0)."""
        self.model.view.reset()
        self.letterbox = self._layout()

    def window_to_image(self, x: float, y: float) -> tuple[float, float]:
        """A cursor position (window units) -> image pixels."""
        rx, ry = self.pixel_ratio
        return self.letterbox.to_image(x * rx, y * ry)

    def image_to_window(self, x: float, y: float) -> tuple[float, float]:
        """Image pixels -> a cursor position (window units)."""
        rx, ry = self.pixel_ratio
        fx, fy = self.letterbox.to_framebuffer(x, y)
        return (fx / rx, fy / ry)

    def image_per_unit(self) -> float:
        """Image pixels per window unit (for tolerances)."""
        return self.pixel_ratio[0] / self.letterbox.scale[0]

    def _on_canvas(self, x: float, y: float) -> bool:
        wh = self.window_size[1]
        panel = self.panel
        if not (0 <= x < self.canvas_right() and 0 <= y < wh) or (panel and panel.busy):
            return False
        rects = panel.overlay_rects if panel is not None else []
        return not any(x0 <= x < x1 and y0 <= y < y1 for x0, y0, x1, y1 in rects)

    # -- events ------------------------------------------------------------------------------
    def note_event(self) -> None:
        """An input event arrived now (an idle window waits for events after a while)."""
        self._last_event = self.clock()

    def on_cursor_pos(self, x: float, y: float) -> None:
        """The cursor moved to (x, y) window units."""
        self.note_event()
        (px, py), self._cursor = self._cursor, (float(x), float(y))
        if self.panning:
            rx, ry = self.pixel_ratio
            self.model.view.pan(self.letterbox, (x - px) * rx, (y - py) * ry)
            self.letterbox = self._layout()
        if self.model.editor.drag is not None:
            self.model.editor.move(*self.window_to_image(x, y))

    def on_mouse_button(self, button: str, pressed: bool) -> None:
        """Mouse ``button`` (``"left"``, ``"middle"`` or ``"right"``) went down or up."""
        self.note_event()
        now = self._last_event
        x, y = self._cursor
        if button == "middle":
            self.panning = pressed and self._on_canvas(x, y)
        if button != "left":
            return
        if not pressed:
            if self.model.editor.drag is not None:
                self.model.editor.release()
            return
        if not self._on_canvas(x, y):
            return
        last = self._last_press
        double = (
            last is not None
            and now - last[0] <= DOUBLE_CLICK_S
            and math.hypot(x - last[1], y - last[2]) <= DOUBLE_CLICK_PX
        )
        self._last_press = None if double else (now, x, y)
        ix, iy = self.window_to_image(x, y)
        unit = self.image_per_unit()
        hit = self.model.editor.press(
            ix, iy, tolerance=HIT_RADIUS * unit, min_length=MIN_HANDLE * unit
        )
        if hit is None and double:
            self.model.editor.add(ix, iy)

    def on_scroll(self, dx: float, dy: float, *, ctrl: bool, shift: bool) -> None:
        """The wheel turned: over a vector sigma, with Shift d0; with Ctrl it zooms about
        the cursor."""
        self.note_event()
        x, y = self._cursor
        if dy == 0 or not self._on_canvas(x, y):
            return
        if ctrl:
            self.zoom(ZOOM_STEP ** float(dy), at=(x, y))
            return
        unit = self.image_per_unit()
        self.model.editor.scroll(
            *self.window_to_image(x, y),
            float(dy),
            d0=shift,
            tolerance=HIT_RADIUS * unit,
            min_length=MIN_HANDLE * unit,
        )

    def on_focus_lost(self) -> None:
        """The window lost focus: a middle-button release will not arrive."""
        self.panning = False

    def on_key(self, key: str, *, ctrl: bool, shift: bool, repeat: bool) -> None:
        """A key named ``key`` was pressed (or repeats): run its :data:`KEYMAP` action.

        A user error from the action (saving, a screenshot) goes to the model's messages.
        """
        name = action_for(key, ctrl=ctrl, shift=shift, repeat=repeat)
        if name is None:
            return
        try:
            self.act(name)
        except (UserError, ValueError, OSError) as exc:
            self.model.error(str(exc))

    def act(self, name: str) -> object:
        """Run the action called ``name`` (:data:`ACTIONS`)."""
        return ACTIONS[name](self)

    # -- files -------------------------------------------------------------------------------
    def poll_files(self) -> None:
        """Reload what changed on disk: the preset or scene (the model), and the shaders."""
        if self.model.poll_files():
            self.reload_shaders()

    def reload_shaders(self) -> bool:
        """Recompile every program; on an error keep the last good ones and show it."""
        error = self.host.reload_programs()
        self.model.shaders_compiled(error)
        if error is not None:
            return False
        self._rendered = None  # the new programs may draw differently
        return True

    # -- frames out: PNG, MP4, readback ------------------------------------------------------
    def current_frame(self) -> np.ndarray:
        """What the canvas shows, without the overlay, at image resolution (reads back)."""
        if self.model.show_before:
            return self.model.image.copy()
        self._render_pipeline()
        return self.pipeline.read()

    def screenshot(self, path: str | os.PathLike[str] | None = None) -> Path:
        """Save the current frame as a PNG (P): the rendered face at image resolution."""
        from elasticgl.io.images import write_image

        self.host.make_current()
        target = Path(path) if path is not None else self.model.numbered(".png")
        write_image(target, self.current_frame())
        self.model.message(f"saved frame to {target}")
        return target

    def toggle_recording(self, path: str | os.PathLike[str] | None = None) -> Path | None:
        """Start or stop recording the window to an MP4 (R); returns the file when stopped."""
        if self.model.recording:
            return self.model.stop_recording()
        self.model.start_recording(self.clock(), self.framebuffer_size, path)
        return None

    @property
    def recording(self) -> bool:
        """Whether R's recording is running."""
        return self.model.recording

    # -- frames ------------------------------------------------------------------------------
    def _render_pipeline(self) -> bool:
        """Render the model's :meth:`~PreviewModel.frame_request` if it differs from what the
        output shows; True if it rendered. Every per-frame call into the pipeline (detail,
        controls, strength, render) is here."""
        request = self.model.frame_request()
        if self.live is not None:
            return self._render_live(request)
        if request.same_as(self._rendered):
            return False
        prepared = None
        if request.detail is not None:
            try:  # prepared only for a new spec or image (the one cache of prepared details)
                prepared = request.detail.prepared(self.model.image)
            except (UserError, ValueError) as exc:
                self.model.detail_failed(exc)
                request = self.model.frame_request()
                if request.same_as(self._rendered):
                    return False
        self._rendered = request  # on an error too: do not retry every frame
        try:
            self.pipeline.render_frame(
                self.model.image,
                request.controls,
                detail=prepared,
                detail_strength=request.strength if prepared is not None else 1.0,
                mouth=request.mouth,
                mobility=request.mobility,
                creases=None
                if request.creases is None
                else request.creases.prepared(self.model.image),
            )
        except (ValueError, UserError) as exc:
            self.model.error(str(exc))
            return False
        self.renders += 1
        return True

    def _render_live(self, request: FrameRequest) -> bool:
        """Render the live source's newest frame (or the last one again, for an edit)."""
        live = self.live
        assert live is not None
        new = live.poll()
        if live.frame is None or (not new and request.same_as(self._rendered)):
            return False
        self._rendered = request
        try:  # the layers of the reference, carried to the frame (live.LiveLayers)
            mobility = (
                live.mobility(self.model.mobility_parts) if request.mobility is not None else None
            )
            layers = live.layers.frame(
                detail=request.detail,
                detail_strength=request.strength,
                mouth=request.mouth,
                creases=request.creases,
            )
            while live.layers.notes:
                self.model.message(live.layers.notes.pop(0), "warning")
            self.pipeline.render_frame(
                live.frame,
                live.controls(request.controls),
                detail=layers.detail,
                detail_strength=layers.detail_strength,
                mouth=layers.mouth,
                mobility=mobility,
                creases=layers.creases,
                detail_motion=layers.detail_motion,  # moved on the GPU
                creases_motion=layers.creases_motion,
            )
        except (ValueError, UserError) as exc:
            self.model.error(str(exc))
            return False
        self.renders += 1
        if new:
            live.shown_frame(self.pipeline.read() if live.recording else live.frame)
        return True

    @property
    def shown_controls(self) -> tuple[ControlVector, ...] | None:
        """The vectors of the picture on the canvas (None before the first render)."""
        return None if self._rendered is None else self._rendered.controls

    def begin_frame(self) -> tuple[float, float]:
        """A frame's logic before drawing: timing, changed files, playback, layout, the
        pipeline's render and the fold check. Returns (now, seconds since the last frame)."""
        now = self.clock()
        dt = 0.0 if self._last_frame is None else now - self._last_frame
        if self._last_frame is not None:
            self.frame_ms.append(1000.0 * dt)
        self._last_frame = now
        if now >= self._next_poll:
            self._next_poll = now + POLL_FILES_S
            self.poll_files()
        self.model.advance(dt)
        self.letterbox = self._layout()
        self._render_pipeline()
        self.model.check_folds(now, self.shown_controls)
        return now, dt

    def end_frame(self, start: float) -> None:
        """The frame that began at ``start`` (the clock's seconds) is on screen."""
        self.work_ms.append(1000.0 * (self.clock() - start))

    @property
    def idle(self) -> bool:
        """Nothing moves and no event came for :data:`IDLE_AFTER_S`: wait for events."""
        return (
            self.live is None
            and not self.model.playing
            and not self.model.recording
            and self.model.editor.drag is None
            and self.clock() - self._last_event > IDLE_AFTER_S
        )


def _toggle(name: str) -> Callable[[PreviewApp], object]:
    return lambda app: setattr(app.model, name, not getattr(app.model, name))


#: The named actions the shortcuts (and anything else) can run on an app.
ACTIONS: dict[str, Callable[[PreviewApp], object]] = {
    "undo": lambda app: app.model.undo(),
    "redo": lambda app: app.model.redo(),
    "save": lambda app: app.model.save(),
    "quit": lambda app: app.host.request_close(),
    "zoom_in": lambda app: app.zoom(ZOOM_STEP),
    "zoom_out": lambda app: app.zoom(1 / ZOOM_STEP),
    "delete": lambda app: app.model.editor.delete(),
    "screenshot": lambda app: app.screenshot(),
    "record": lambda app: app.toggle_recording(),
    "help": _toggle("show_help"),
    "play": lambda app: app.model.play(not app.model.playing),
    "before_after": _toggle("show_before"),
    "overlay": _toggle("overlay"),
    "escape": lambda app: app.model.escape(),
    "fit_face": lambda app: app.fit_face(),
    "fit_image": lambda app: app.fit_image(),
}

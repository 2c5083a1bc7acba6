"""The real-time preview window: see and shape the expression live (``elasticgl preview``).

A thin glfw shell. It owns the window, its OpenGL context (``gc_mode = "context_gc"``,
collected by :func:`collect_garbage` once per frame) and the event loop; it forwards events to
the GL-free :class:`elasticgl.apps.preview.model.PreviewModel` (documents, saving, playback,
file watching, fold checks; its :class:`~elasticgl.apps.preview.editor.Editor` does selection,
drags and undo) and draws: the :class:`elasticgl.gpu.pipeline.Pipeline` (the one the headless
renderer uses) renders the face, the present pass puts its output texture straight into the
window (no readback), letterboxed, and the ImGui pass draws the panel
(:mod:`elasticgl.apps.preview.panel`) and the vectors over it.

Coordinates: glfw reports the cursor in window units ("screen coordinates"); the
framebuffer may have more pixels (HiDPI). ImGui works in window units with
``display_framebuffer_scale``; the letterbox
(:class:`elasticgl.apps.preview.editor.Letterbox`) is in framebuffer pixels so the GL
viewport is exact.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import glfw  # must come before imgui_bundle
import moderngl
import numpy as np
from imgui_bundle import imgui

from elasticgl.apps.preview.editor import ZOOM_STEP, Letterbox
from elasticgl.apps.preview.model import FrameRequest, PreviewModel
from elasticgl.apps.preview.panel import MIN_HANDLE, PANEL_WIDTH, SHORTCUTS, Panel
from elasticgl.core.controls import ControlVector
from elasticgl.errors import UserError
from elasticgl.gpu import gl as _gl
from elasticgl.gpu.gl import ShaderError
from elasticgl.gpu.passes.imgui import ImGuiPass
from elasticgl.gpu.passes.present import PresentPass
from elasticgl.gpu.pipeline import Pipeline
from elasticgl.resources import data_dir

__all__ = ["MIN_HANDLE", "PANEL_WIDTH", "SHORTCUTS", "Window", "display_problem", "open_preview"]

#: How near (window units) the cursor must be to a red or green point to grab it.
HIT_RADIUS = 9.0
#: Two presses within this many seconds and window units are a double-click.
DOUBLE_CLICK_S = 0.35
DOUBLE_CLICK_PX = 6.0
#: Files on disk are checked for changes this often (seconds).
POLL_FILES_S = 0.25
#: Seconds without events after which an idle window waits for events instead of polling.
IDLE_AFTER_S = 1.0

NO_DISPLAY_HELP = (
    "elasticgl preview needs a display ({reason}); without one, render headless with "
    "'elasticgl render IMAGE --controls SCENE -o OUT.png' or make a video with "
    "'elasticgl animate'"
)

_glfw_errors: deque[str] = deque(maxlen=8)


def _on_glfw_error(code: int, description: bytes | str) -> None:
    text = description.decode(errors="replace") if isinstance(description, bytes) else description
    _glfw_errors.append(f"{text} (GLFW error {code:#x})")


def display_problem() -> str | None:
    """Why no window can be opened here, or None when glfw starts on a display."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return "no DISPLAY or WAYLAND_DISPLAY is set"
    glfw.set_error_callback(_on_glfw_error)
    if not glfw.init():
        return "glfw could not start: " + (_glfw_errors[-1] if _glfw_errors else "unknown error")
    return None


def collect_garbage(ctx: moderngl.Context) -> int:
    """Release the GL objects Python dropped since the last call (``gc_mode="context_gc"``).

    What ``ctx.gc()`` does, except that objects released explicitly before Python collected
    them are skipped: moderngl 5.13 queues those too (as ``InvalidObject``), and its
    ``gc()`` then fails on them. Returns how many were released.
    """
    count = 0
    while ctx.objects:
        obj = ctx.objects.popleft()
        if hasattr(obj, "release"):
            obj.release()
            count += 1
    return count


class _GlfwLoader:
    """moderngl's context loader for the window's own context: GL functions come from glfw
    (so the context may be EGL or GLX or anything glfw made) and entering makes it current."""

    def __init__(self, window: Any) -> None:
        self.window = window

    def load_opengl_function(self, name: str) -> int:
        return int(glfw.get_proc_address(name) or 0)

    def __enter__(self) -> None:
        glfw.make_context_current(self.window)

    def __exit__(self, *exc: object) -> None:
        pass

    def release(self) -> None:
        """The window owns the context: glfw destroys it with the window."""


class _ModelField:
    """A window attribute that is the model's (``window.intensity is window.model.intensity``):
    the window's API from before the model was split off (see :data:`MODEL_FIELDS`)."""

    def __init__(self, name: str) -> None:
        self.name = name

    def __get__(self, obj: Any, owner: type | None = None) -> Any:
        return self if obj is None else getattr(obj.model, self.name)

    def __set__(self, obj: Any, value: Any) -> None:
        setattr(obj.model, self.name, value)


class Window:
    """The preview window.

    Parameters
    ----------
    image, image_path, preset, scene, landmarks, output_dir
        As :class:`elasticgl.apps.preview.model.PreviewModel` (P and R write to
        ``output_dir`` too).
    size
        (width, height) of the window in window units.
    visible
        False opens a hidden window (tests, screenshots).
    vsync
        Swap with the display's refresh (True) or as fast as possible (benchmarks).
    clock
        Seconds, monotonic (default :func:`time.perf_counter`); tests may pass their own.

    Raises
    ------
    UserError
        No display, no OpenGL 3.3 window, or a preset / scene that cannot be read.
    ShaderError
        A shader of the installed package does not compile.
    """

    def __init__(
        self,
        image: np.ndarray,
        *,
        image_path: str | os.PathLike[str] | None = None,
        preset: str | os.PathLike[str] | None = None,
        scene: str | os.PathLike[str] | None = None,
        landmarks: np.ndarray | None = None,
        size: tuple[int, int] = (1200, 760),
        visible: bool = True,
        vsync: bool = True,
        title: str = "elasticgl preview",
        output_dir: str | os.PathLike[str] | None = None,
        clock: Callable[[], float] | None = None,
    ) -> None:
        self.closed = True
        # read before any window shows, so a bad file is an error
        self.model = PreviewModel(
            image,
            image_path=image_path,
            preset=preset,
            scene=scene,
            landmarks=landmarks,
            output_dir=output_dir,
        )
        self._clock = clock or time.perf_counter
        problem = display_problem()
        if problem is not None:
            raise UserError(NO_DISPLAY_HELP.format(reason=problem))
        self._win = self._create_window(size, visible, title)
        self.closed = False
        try:
            glfw.make_context_current(self._win)
            glfw.swap_interval(1 if vsync else 0)
            self.ctx = moderngl.create_context(
                require=_gl.GL_VERSION,
                context=_GlfwLoader(self._win),  # type: ignore[arg-type]  # a loader, as documented
            )
            self.ctx.gc_mode = "context_gc"
            self._imgui: Any = imgui.create_context()
            io = imgui.get_io()
            io.set_ini_filename("")
            io.config_flags |= imgui.ConfigFlags_.nav_enable_keyboard
            imgui.style_colors_dark()
            self.pipeline = Pipeline(self.ctx)
            self.present = PresentPass(self.ctx)
            self.gui = ImGuiPass(self.ctx)
            self.pipeline.set_image(image)
        except BaseException:
            self._teardown()
            raise
        self.model.shader_folder = _gl.shader_dir()
        self.model.reset_watch()
        self.panel = Panel()
        self._cursor = (0.0, 0.0)  # window units
        self._mods = 0
        self._panning = False  # the middle button is dragging the image
        self._ctrl_keys: set[int] = set()  # the Ctrl / Cmd keys held down
        self._last_press: tuple[float, float, float] | None = None  # time, x, y
        self._rendered: FrameRequest | None = None  # what the pipeline's output shows
        self._last_frame: float | None = None
        self._last_event = self._clock()
        self._next_poll = 0.0
        self.frame_ms: deque[float] = deque(maxlen=120)  # wall time between frames
        self.work_ms: deque[float] = deque(maxlen=120)  # time spent inside frame()
        self.renders = 0  # pipeline renders (a frame with no change renders nothing)
        self._capture: np.ndarray | None = None
        self._want_capture = False
        self._query_sizes()
        self.letterbox = self._layout()
        self._install_callbacks()

    # -- setup --------------------------------------------------------------------------------
    def _create_window(self, size: tuple[int, int], visible: bool, title: str) -> Any:
        glfw.default_window_hints()
        glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
        glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
        glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
        glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
        glfw.window_hint(glfw.VISIBLE, bool(visible))
        glfw.window_hint(glfw.SCALE_TO_MONITOR, True)
        glfw.window_hint(glfw.COCOA_RETINA_FRAMEBUFFER, True)
        win = None
        if sys.platform.startswith("linux"):
            # EGL, as the headless renderer uses: a GLX context made after an EGL one in the
            # same process fails with BadAccess in X_GLXMakeCurrent (Mesa 22.3)
            glfw.window_hint(glfw.CONTEXT_CREATION_API, glfw.EGL_CONTEXT_API)
            win = glfw.create_window(int(size[0]), int(size[1]), title, None, None)
            glfw.window_hint(glfw.CONTEXT_CREATION_API, glfw.NATIVE_CONTEXT_API)
        if not win:
            win = glfw.create_window(int(size[0]), int(size[1]), title, None, None)
        if not win:
            reason = _glfw_errors[-1] if _glfw_errors else "unknown error"
            raise UserError(NO_DISPLAY_HELP.format(reason=f"no OpenGL 3.3 window: {reason}"))
        return win

    def _install_callbacks(self) -> None:
        win = self._win
        glfw.set_cursor_pos_callback(win, lambda _w, x, y: self.on_cursor_pos(x, y))
        glfw.set_mouse_button_callback(win, lambda _w, b, a, m: self.on_mouse_button(b, a, m))
        glfw.set_scroll_callback(win, lambda _w, dx, dy: self.on_scroll(dx, dy))
        glfw.set_key_callback(win, lambda _w, k, s, a, m: self.on_key(k, s, a, m))
        glfw.set_char_callback(win, lambda _w, c: imgui.get_io().add_input_character(int(c)))
        glfw.set_window_focus_callback(win, lambda _w, f: self._on_focus(bool(f)))
        # sizes arrive with the events (poll_events), not by a round trip every frame
        glfw.set_framebuffer_size_callback(win, lambda _w, w, h: self.on_framebuffer_size(w, h))
        glfw.set_window_size_callback(win, lambda _w, w, h: self.on_window_size(w, h))

    def _on_focus(self, focused: bool) -> None:
        imgui.get_io().add_focus_event(focused)
        self._ctrl_keys.clear()  # releases while unfocused never arrive
        self._panning = False

    # -- geometry ----------------------------------------------------------------------------
    def _query_sizes(self) -> None:
        """Ask glfw for the window and framebuffer sizes at creation; later changes come
        through :meth:`on_framebuffer_size` and :meth:`on_window_size` (asking every frame
        costs two round trips to the display server: over a millisecond under Xvfb)."""
        self.on_framebuffer_size(*glfw.get_framebuffer_size(self._win))
        self.on_window_size(*glfw.get_window_size(self._win))

    def on_framebuffer_size(self, width: int, height: int) -> None:
        """The framebuffer's new size in pixels (glfw's callback; the layout follows at the
        next frame)."""
        self._fb_size = (max(1, int(width)), max(1, int(height)))

    def on_window_size(self, width: int, height: int) -> None:
        """The window's new size in window units (glfw's callback)."""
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

    def _canvas(self) -> tuple[float, float, float, float]:
        """The canvas left of the panel, framebuffer pixels (x, y, width, height)."""
        fw, fh = self.framebuffer_size
        panel = PANEL_WIDTH * self.pixel_ratio[0] if self.model.show_panel else 0.0
        return (0.0, 0.0, max(1.0, fw - panel), float(fh))

    def _layout(self) -> Letterbox:
        return self.model.view.box(self.image_size, self._canvas())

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
        if not (0 <= x < self.panel.canvas_right(self) and 0 <= y < wh) or self.panel.busy:
            return False
        return not any(x0 <= x < x1 and y0 <= y < y1 for x0, y0, x1, y1 in self.panel.overlay_rects)

    # -- events ------------------------------------------------------------------------------
    def on_cursor_pos(self, x: float, y: float) -> None:
        """The cursor moved to (x, y) window units (glfw's cursor-position callback)."""
        self._last_event = self._clock()
        (px, py), self._cursor = self._cursor, (float(x), float(y))
        imgui.get_io().add_mouse_pos_event(float(x), float(y))
        if self._panning:
            rx, ry = self.pixel_ratio
            self.model.view.pan(self.letterbox, (x - px) * rx, (y - py) * ry)
            self.letterbox = self._layout()
        if self.model.editor.drag is not None:
            self.model.editor.move(*self.window_to_image(x, y))

    def on_mouse_button(self, button: int, action: int, mods: int) -> None:
        """A mouse button changed (glfw's mouse-button callback)."""
        self._last_event = now = self._clock()
        self._set_mods(mods)
        if button < imgui.MouseButton_.count:
            imgui.get_io().add_mouse_button_event(button, action == glfw.PRESS)
        x, y = self._cursor
        if button == glfw.MOUSE_BUTTON_MIDDLE:
            self._panning = action == glfw.PRESS and self._on_canvas(x, y)
        if button != glfw.MOUSE_BUTTON_LEFT:
            return
        if action == glfw.RELEASE:
            if self.model.editor.drag is not None:
                self.model.editor.release()
            return
        if action != glfw.PRESS or not self._on_canvas(x, y):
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

    def on_scroll(self, dx: float, dy: float) -> None:
        """The wheel turned (glfw's scroll callback): over a vector sigma, with Shift d0; with
        Ctrl it zooms about the cursor."""
        self._last_event = self._clock()
        imgui.get_io().add_mouse_wheel_event(float(dx), float(dy))
        x, y = self._cursor
        if dy == 0 or not self._on_canvas(x, y):
            return
        if self._ctrl_held():
            self.zoom(ZOOM_STEP ** float(dy), at=(x, y))
            return
        unit = self.image_per_unit()
        self.model.editor.scroll(
            *self.window_to_image(x, y),
            float(dy),
            d0=bool(self._mods & glfw.MOD_SHIFT),
            tolerance=HIT_RADIUS * unit,
            min_length=MIN_HANDLE * unit,
        )

    def _ctrl_held(self) -> bool:
        """Whether a Ctrl (or Cmd) key is down now: its own press and release events, or
        glfw's key state (scroll events carry no modifiers)."""
        return bool(self._ctrl_keys) or any(
            glfw.get_key(self._win, k) == glfw.PRESS for k in _CTRL_KEYS
        )

    def _set_mods(self, mods: int) -> None:
        self._mods = int(mods)
        io = imgui.get_io()
        io.add_key_event(imgui.Key.mod_ctrl, bool(mods & glfw.MOD_CONTROL))
        io.add_key_event(imgui.Key.mod_shift, bool(mods & glfw.MOD_SHIFT))
        io.add_key_event(imgui.Key.mod_alt, bool(mods & glfw.MOD_ALT))
        io.add_key_event(imgui.Key.mod_super, bool(mods & glfw.MOD_SUPER))

    def on_key(self, key: int, scancode: int, action: int, mods: int) -> None:
        """A key changed (glfw's key callback): ImGui gets it; shortcuts act on press."""
        self._last_event = self._clock()
        if key in _CTRL_KEYS:
            (self._ctrl_keys.discard if action == glfw.RELEASE else self._ctrl_keys.add)(key)
        if key in (glfw.KEY_LEFT_SHIFT, glfw.KEY_RIGHT_SHIFT):
            mods = (mods | glfw.MOD_SHIFT) if action != glfw.RELEASE else (mods & ~glfw.MOD_SHIFT)
        if key in (glfw.KEY_LEFT_CONTROL, glfw.KEY_RIGHT_CONTROL):
            down = action != glfw.RELEASE
            mods = (mods | glfw.MOD_CONTROL) if down else (mods & ~glfw.MOD_CONTROL)
        self._set_mods(mods)
        mapped = _imgui_key(key)
        if mapped is not None:
            imgui.get_io().add_key_event(mapped, action != glfw.RELEASE)
        if action == glfw.RELEASE or imgui.get_io().want_text_input:
            return
        try:
            self._shortcut(key, mods, repeat=action == glfw.REPEAT)
        except (UserError, ValueError, OSError) as exc:
            self.model.error(str(exc))

    def _shortcut(self, key: int, mods: int, *, repeat: bool) -> None:
        model = self.model
        if mods & (glfw.MOD_CONTROL | glfw.MOD_SUPER):
            if (key == glfw.KEY_Z and mods & glfw.MOD_SHIFT) or key == glfw.KEY_Y:
                model.redo()
            elif key == glfw.KEY_Z:
                model.undo()
            elif key == glfw.KEY_S and not repeat:
                model.save()
            elif key == glfw.KEY_Q:
                glfw.set_window_should_close(self._win, True)
            elif key in _ZOOM_KEYS:
                self.zoom(_ZOOM_KEYS[key])
            return
        if key in _ZOOM_KEYS:  # + and - repeat while held
            self.zoom(_ZOOM_KEYS[key])
            return
        if key in (glfw.KEY_DELETE, glfw.KEY_BACKSPACE):
            model.editor.delete()
            return
        actions: dict[int, Callable[[], object]] = {
            glfw.KEY_P: self.screenshot,
            glfw.KEY_R: self.toggle_recording,
            glfw.KEY_H: lambda: setattr(model, "show_help", not model.show_help),
            glfw.KEY_F1: lambda: setattr(model, "show_help", not model.show_help),
            glfw.KEY_SPACE: lambda: model.play(not model.playing),
            glfw.KEY_B: lambda: setattr(model, "show_before", not model.show_before),
            glfw.KEY_O: lambda: setattr(model, "overlay", not model.overlay),
            glfw.KEY_ESCAPE: model.escape,
            glfw.KEY_F: self.fit_face,
            glfw.KEY_0: self.fit_image,
            glfw.KEY_KP_0: self.fit_image,
        }
        if not repeat and key in actions:
            actions[key]()

    # -- files -------------------------------------------------------------------------------
    def poll_files(self) -> None:
        """Reload what changed on disk: the preset or scene (the model), and the shaders."""
        if self.model.poll_files():
            self.reload_shaders()

    def reload_shaders(self) -> bool:
        """Recompile every program; on an error keep the last good ones and show it."""
        try:
            self.pipeline.reload_shaders()
            self.present.reload_shaders()
            self.gui.reload_shaders()
        except ShaderError as exc:
            self.model.shaders_compiled(str(exc))
            return False
        self.model.shaders_compiled(None)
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

        glfw.make_context_current(self._win)
        target = Path(path) if path is not None else self.model.numbered(".png")
        write_image(target, self.current_frame())
        self.model.message(f"saved frame to {target}")
        return target

    def toggle_recording(self, path: str | os.PathLike[str] | None = None) -> Path | None:
        """Start or stop recording the window to an MP4 (R); returns the file when stopped."""
        if self.model.recording:
            return self.model.stop_recording()
        self.model.start_recording(self._clock(), self.framebuffer_size, path)
        return None

    @property
    def recording(self) -> bool:
        """Whether R's recording is running."""
        return self.model.recording

    def capture_window(self) -> np.ndarray:
        """Render one frame and return what the window shows, uint8 (H, W, 3) (reads back)."""
        self._want_capture = True
        self.frame()
        assert self._capture is not None
        image, self._capture = self._capture, None
        return image

    # -- drawing -----------------------------------------------------------------------------
    def _render_pipeline(self) -> bool:
        """Render the model's :meth:`~PreviewModel.frame_request` if it differs from what the
        output shows; True if it rendered. Every per-frame call into the pipeline (detail,
        controls, strength, render) is here."""
        request = self.model.frame_request()
        if request.detail is not None:
            try:  # prepared only for a new spec (the pipeline decides)
                self.pipeline.use_detail(request.detail, self.model.image.shape[:2])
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
                detail=request.detail,
                detail_strength=request.strength if request.detail is not None else None,
            )
        except (ValueError, UserError) as exc:
            self.model.error(str(exc))
            return False
        self.renders += 1
        return True

    @property
    def shown_controls(self) -> tuple[ControlVector, ...] | None:
        """The vectors of the picture on the canvas (None before the first render)."""
        return None if self._rendered is None else self._rendered.controls

    def frame(self) -> None:
        """Process events, reload changed files, render and show one frame."""
        if self.closed:
            raise RuntimeError("this Window is closed")
        start = self._clock()
        glfw.make_context_current(self._win)
        glfw.poll_events()
        now = self._clock()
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
        self._gui(dt)

        fw, fh = self.framebuffer_size
        ctx = self.ctx
        ctx.screen.use()
        ctx.scissor = None
        ctx.viewport = (0, 0, fw, fh)
        ctx.clear(0.11, 0.11, 0.12, 1.0)
        texture = self.pipeline.source if self.model.show_before else self.pipeline.output
        assert texture is not None
        visible = self.letterbox.visible(fh)
        if visible is not None:
            self.present.render(texture, self.letterbox.gl_viewport(fh), visible=visible)
        self.gui.render(imgui.get_draw_data(), (fw, fh))
        if self._want_capture:
            self._want_capture = False
            self._capture = self.present.read_screen((fw, fh))
        due = self.model.frames_due(now, (fw, fh))
        if due:
            self.model.record(self.present.read_screen((fw, fh)), due)
        glfw.swap_buffers(self._win)
        collect_garbage(ctx)
        self.work_ms.append(1000.0 * (self._clock() - start))

    def _gui(self, dt: float) -> None:
        io = imgui.get_io()
        io.display_size = imgui.ImVec2(*self.window_size)
        io.display_framebuffer_scale = imgui.ImVec2(*self.pixel_ratio)
        io.delta_time = max(dt, 1e-4)
        imgui.new_frame()
        self.panel.draw(self)
        self.model.busy = self.panel.busy
        imgui.render()

    def run(self) -> None:
        """Show frames until the window is closed; then :meth:`close`."""
        try:
            while not glfw.window_should_close(self._win):
                idle = (
                    not self.model.playing
                    and not self.model.recording
                    and self.model.editor.drag is None
                    and self._clock() - self._last_event > IDLE_AFTER_S
                )
                if idle:
                    glfw.wait_events_timeout(POLL_FILES_S)
                self.frame()
        finally:
            self.close()

    @property
    def should_close(self) -> bool:
        """Whether the user asked to close the window."""
        return self.closed or bool(glfw.window_should_close(self._win))

    # -- closing -----------------------------------------------------------------------------
    def close(self) -> None:
        """Stop a recording, release every GL object, the context and the window. Idempotent."""
        if self.closed:
            return
        self.model.stop_recording()
        self._teardown()

    def _teardown(self) -> None:
        self.closed = True
        win = getattr(self, "_win", None)
        if win is None:
            return
        glfw.make_context_current(win)
        ctx = getattr(self, "ctx", None)
        if getattr(self, "_imgui", None) is not None:
            imgui.set_current_context(self._imgui)
        for name in ("gui", "present", "pipeline"):
            part = getattr(self, name, None)
            if part is not None:
                part.release()
                setattr(self, name, None)
        if getattr(self, "_imgui", None) is not None:
            imgui.destroy_context(self._imgui)
            self._imgui = None
        if ctx is not None:
            collect_garbage(ctx)
            ctx.release()
        glfw.make_context_current(None)  # type: ignore[arg-type]  # None detaches, as documented
        glfw.destroy_window(win)
        self._win = None

    def __enter__(self) -> Window:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


#: The model's state and methods that are reachable on the window as well.
MODEL_FIELDS = (
    *("image", "image_path", "output_dir", "document", "editor", "detail", "notes"),
    *("messages", "shader_error", "fold_warning", "shader_folder", "moving"),
    *("intensity", "overlay", "show_before", "show_panel", "show_help"),
    *("detail_enabled", "detail_strength", "draft_while_moving"),
    *("playing", "play_time", "play_speed", "easing"),
    *("message", "error", "landmarks", "load_preset", "save", "set_intensity"),
    *("play", "weight", "effective_controls"),
)
for _name in MODEL_FIELDS:
    setattr(Window, _name, _ModelField(_name))

_CTRL_KEYS = (
    glfw.KEY_LEFT_CONTROL,
    glfw.KEY_RIGHT_CONTROL,
    glfw.KEY_LEFT_SUPER,
    glfw.KEY_RIGHT_SUPER,
)
#: Zoom keys and their factors: + (= on US keyboards, so unshifted too) and -.
_ZOOM_KEYS = {
    glfw.KEY_EQUAL: ZOOM_STEP,
    glfw.KEY_KP_ADD: ZOOM_STEP,
    glfw.KEY_MINUS: 1 / ZOOM_STEP,
    glfw.KEY_KP_SUBTRACT: 1 / ZOOM_STEP,
}

_KEYS: dict[int, Any] | None = None


def _imgui_key(key: int) -> Any:
    """glfw key -> ImGui key (the keys ImGui's widgets and navigation use), or None."""
    global _KEYS
    if _KEYS is None:
        k = imgui.Key
        table = {
            glfw.KEY_TAB: k.tab,
            glfw.KEY_LEFT: k.left_arrow,
            glfw.KEY_RIGHT: k.right_arrow,
            glfw.KEY_UP: k.up_arrow,
            glfw.KEY_DOWN: k.down_arrow,
            glfw.KEY_PAGE_UP: k.page_up,
            glfw.KEY_PAGE_DOWN: k.page_down,
            glfw.KEY_HOME: k.home,
            glfw.KEY_END: k.end,
            glfw.KEY_INSERT: k.insert,
            glfw.KEY_DELETE: k.delete,
            glfw.KEY_BACKSPACE: k.backspace,
            glfw.KEY_SPACE: k.space,
            glfw.KEY_ENTER: k.enter,
            glfw.KEY_KP_ENTER: k.keypad_enter,
            glfw.KEY_ESCAPE: k.escape,
            glfw.KEY_LEFT_CONTROL: k.left_ctrl,
            glfw.KEY_RIGHT_CONTROL: k.right_ctrl,
            glfw.KEY_LEFT_SHIFT: k.left_shift,
            glfw.KEY_RIGHT_SHIFT: k.right_shift,
            glfw.KEY_LEFT_ALT: k.left_alt,
            glfw.KEY_RIGHT_ALT: k.right_alt,
        }
        for offset in range(26):
            table[glfw.KEY_A + offset] = getattr(k, chr(ord("a") + offset))
        for offset in range(10):
            table[glfw.KEY_0 + offset] = getattr(k, f"_{offset}")
        _KEYS = table
    return _KEYS.get(key)


def open_preview(
    image_path: str | os.PathLike[str] | None = None,
    *,
    preset: str | os.PathLike[str] | None = None,
    scene: str | os.PathLike[str] | None = None,
    **options: Any,
) -> Window:
    """Open the window for ``elasticgl preview``.

    With neither ``preset`` nor ``scene`` the happy preset is placed on the face (the
    bundled sample when ``image_path`` is None); if the face has no landmarks (no bundled
    file, no detector installed) the window opens with no vectors and says why.
    """
    from elasticgl.io.images import read_image

    path = Path(image_path) if image_path is not None else data_dir() / "hopper.jpg"
    default = preset is None and scene is None
    image = read_image(path)
    if not default:
        return Window(image, image_path=path, preset=preset, scene=scene, **options)
    try:
        return Window(image, image_path=path, preset="happy", **options)
    except UserError as exc:
        if "landmarks" not in str(exc):
            raise
        reason = str(exc)
    window = Window(image, image_path=path, **options)
    window.model.message(f"no preset: {reason}; double-click to add vectors", "warning")
    return window

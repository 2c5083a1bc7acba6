"""The real-time preview window: see and shape the expression live (``elasticgl preview``).

A thin glfw shell. It owns the window, its OpenGL context (``gc_mode = "context_gc"``,
collected by :func:`collect_garbage` once per frame) and the event loop; it hands events to
the GL-free :class:`elasticgl.apps.preview.app.PreviewApp` (view, gestures, the shortcut
table, when to render; its :class:`~elasticgl.apps.preview.model.PreviewModel` holds the
documents, saving, playback, file watching and fold checks) and draws: the
:class:`elasticgl.gpu.pipeline.Pipeline` (the one the headless renderer uses) renders the
face, the present pass puts its output texture straight into the window (no readback),
letterboxed, and the ImGui pass draws the panel (:mod:`elasticgl.apps.preview.panel`) and
the vectors over it.

Coordinates: glfw reports the cursor in window units ("screen coordinates"); the
framebuffer may have more pixels (HiDPI). ImGui works in window units with
``display_framebuffer_scale``; the letterbox
(:class:`elasticgl.apps.preview.editor.Letterbox`) is in framebuffer pixels so the GL
viewport is exact.
"""

from __future__ import annotations

import os
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import glfw  # must come before imgui_bundle
import moderngl
import numpy as np
from imgui_bundle import imgui

from elasticgl.apps.preview.app import KEYMAP, MIN_HANDLE, PANEL_WIDTH, POLL_FILES_S, PreviewApp
from elasticgl.apps.preview.model import PreviewModel
from elasticgl.apps.preview.panel import SHORTCUTS, Panel
from elasticgl.errors import UserError
from elasticgl.gpu import shader_loader
from elasticgl.gpu.context import GL_VERSION
from elasticgl.gpu.shader_loader import ShaderError
from elasticgl.gpu.passes.imgui import ImGuiPass
from elasticgl.gpu.passes.present import PresentPass
from elasticgl.gpu.pipeline import Pipeline
from elasticgl.resources import data_dir

__all__ = ["MIN_HANDLE", "PANEL_WIDTH", "SHORTCUTS", "Window", "display_problem", "open_preview"]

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


#: The window's background (RGBA) around the image and under the panel.
BACKGROUND = (0.11, 0.11, 0.12, 1.0)


def _around(
    inner: tuple[int, int, int, int] | None, width: int, height: int
) -> list[tuple[int, int, int, int]]:
    """The strips (x, y, w, h) of a ``width`` x ``height`` framebuffer outside ``inner`` (a
    viewport; None: the whole framebuffer), so a clear skips what a later opaque draw fills."""
    if inner is None:
        return [(0, 0, width, height)]
    x, y, w, h = inner
    strips = [
        (0, 0, x, height),  # left
        (x + w, 0, width - x - w, height),  # right
        (x, 0, w, y),  # below
        (x, y + h, w, height - y - h),  # above
    ]
    return [s for s in strips if s[2] > 0 and s[3] > 0]


class Window:
    """The preview window: a glfw window, its context and the passes around a
    :class:`~elasticgl.apps.preview.app.PreviewApp` (``window.app``).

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
        protect: np.ndarray | None = None,
        protect_face: bool = True,
        size: tuple[int, int] = (1200, 760),
        visible: bool = True,
        vsync: bool = True,
        title: str = "elasticgl preview",
        output_dir: str | os.PathLike[str] | None = None,
        clock: Callable[[], float] | None = None,
        action_units: Sequence[str] = (),
        mouth: str = "auto",
        creases: float = 1.0,
        detail_mode: str | None = None,
    ) -> None:
        self.closed = True
        # read before any window shows, so a bad file is an error
        model = PreviewModel(
            image,
            image_path=image_path,
            preset=preset,
            scene=scene,
            landmarks=landmarks,
            output_dir=output_dir,
            action_units=action_units,
            mouth=mouth,
            protect=protect,
            protect_face=protect_face,
            creases=creases,
            detail_mode=detail_mode,
        )
        problem = display_problem()
        if problem is not None:
            raise UserError(NO_DISPLAY_HELP.format(reason=problem))
        self._win = self._create_window(size, visible, title)
        self.closed = False
        try:
            glfw.make_context_current(self._win)
            glfw.swap_interval(1 if vsync else 0)
            self.ctx = moderngl.create_context(
                require=GL_VERSION,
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
        model.shader_folder = shader_loader.shader_dir()
        model.reset_watch()
        self.panel = Panel()
        self.app = PreviewApp(
            model, self.pipeline, host=self, clock=clock or time.perf_counter, panel=self.panel
        )
        self._mods = 0
        self._ctrl_keys: set[int] = set()  # the Ctrl / Cmd keys held down
        self._capture: np.ndarray | None = None
        self._want_capture = False
        self._query_sizes()
        self.app.relayout()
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
        self.app.on_focus_lost()

    def _query_sizes(self) -> None:
        """Ask glfw for the window and framebuffer sizes at creation; later changes come
        through :meth:`on_framebuffer_size` and :meth:`on_window_size` (asking every frame
        costs two round trips to the display server: over a millisecond under Xvfb)."""
        self.on_framebuffer_size(*glfw.get_framebuffer_size(self._win))
        self.on_window_size(*glfw.get_window_size(self._win))

    # -- the host the app asks -----------------------------------------------------------------
    def make_current(self) -> None:
        """Make this window's context current on this thread."""
        glfw.make_context_current(self._win)

    def reload_programs(self) -> str | None:
        """Recompile every program; the error's message (the old programs stay) or None."""
        try:
            self.pipeline.reload_shaders()
            self.present.reload_shaders()
            self.gui.reload_shaders()
        except ShaderError as exc:
            return str(exc)
        return None

    def request_close(self) -> None:
        """Close after this frame (Ctrl+Q)."""
        glfw.set_window_should_close(self._win, True)

    # -- glfw's callbacks: ImGui gets every event, the app what is not ImGui's ------------------
    def on_framebuffer_size(self, width: int, height: int) -> None:
        """The framebuffer's new size in pixels (glfw's callback)."""
        self.app.on_framebuffer_size(width, height)

    def on_window_size(self, width: int, height: int) -> None:
        """The window's new size in window units (glfw's callback)."""
        self.app.on_window_size(width, height)

    def on_cursor_pos(self, x: float, y: float) -> None:
        """The cursor moved to (x, y) window units (glfw's cursor-position callback)."""
        imgui.get_io().add_mouse_pos_event(float(x), float(y))
        self.app.on_cursor_pos(x, y)

    def on_mouse_button(self, button: int, action: int, mods: int) -> None:
        """A mouse button changed (glfw's mouse-button callback)."""
        self.app.note_event()
        self._set_mods(mods)
        if button < imgui.MouseButton_.count:
            imgui.get_io().add_mouse_button_event(button, action == glfw.PRESS)
        name = _MOUSE_BUTTONS.get(button)
        if name is not None and action in (glfw.PRESS, glfw.RELEASE):
            self.app.on_mouse_button(name, action == glfw.PRESS)

    def on_scroll(self, dx: float, dy: float) -> None:
        """The wheel turned (glfw's scroll callback)."""
        imgui.get_io().add_mouse_wheel_event(float(dx), float(dy))
        app = self.app
        app.on_scroll(dx, dy, ctrl=self._ctrl_held(), shift=bool(self._mods & glfw.MOD_SHIFT))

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
        """A key changed (glfw's key callback): ImGui gets it; the app's shortcut table acts
        on a press (or repeat) of a key it names."""
        self.app.note_event()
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
        name = _KEY_NAMES.get(key)
        if name is not None:
            self.app.on_key(
                name,
                ctrl=bool(mods & (glfw.MOD_CONTROL | glfw.MOD_SUPER)),
                shift=bool(mods & glfw.MOD_SHIFT),
                repeat=action == glfw.REPEAT,
            )

    # -- frames ------------------------------------------------------------------------------
    def capture_window(self) -> np.ndarray:
        """Render one frame and return what the window shows, uint8 (H, W, 3) (reads back)."""
        self._want_capture = True
        self.frame()
        assert self._capture is not None
        image, self._capture = self._capture, None
        return image

    def frame(self) -> None:
        """Process events, reload changed files, render and show one frame."""
        if self.closed:
            raise RuntimeError("this Window is closed")
        app = self.app
        start = app.clock()
        glfw.make_context_current(self._win)
        glfw.poll_events()
        now, dt = app.begin_frame()
        self._gui(dt)

        fw, fh = app.framebuffer_size
        ctx = self.ctx
        ctx.screen.use()
        ctx.scissor = None
        ctx.viewport = (0, 0, fw, fh)
        texture = self.pipeline.source if app.model.show_before else self.pipeline.output
        assert texture is not None
        visible = app.letterbox.visible(fh)
        for strip in _around(visible, fw, fh):  # the present covers the rest, opaque
            ctx.clear(*BACKGROUND, viewport=strip)
        if visible is not None:
            self.present.render(texture, app.letterbox.gl_viewport(fh), visible=visible)
        self.gui.render(imgui.get_draw_data(), (fw, fh))
        if self._want_capture:
            self._want_capture = False
            self._capture = self.present.read_screen((fw, fh))
        due = app.model.frames_due(now, (fw, fh))
        if due:
            app.model.record(self.present.read_screen((fw, fh)), due)
        glfw.swap_buffers(self._win)
        collect_garbage(ctx)
        app.end_frame(start)

    def _gui(self, dt: float) -> None:
        app = self.app
        io = imgui.get_io()
        io.display_size = imgui.ImVec2(*app.window_size)
        io.display_framebuffer_scale = imgui.ImVec2(*app.pixel_ratio)
        io.delta_time = max(dt, 1e-4)
        imgui.new_frame()
        self.panel.draw(app)
        app.model.busy = self.panel.busy
        imgui.render()

    def run(self) -> None:
        """Show frames until the window is closed; then :meth:`close`."""
        try:
            while not glfw.window_should_close(self._win):
                if self.app.idle:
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
        self.app.model.stop_recording()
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


_CTRL_KEYS = (
    glfw.KEY_LEFT_CONTROL,
    glfw.KEY_RIGHT_CONTROL,
    glfw.KEY_LEFT_SUPER,
    glfw.KEY_RIGHT_SUPER,
)

#: glfw button -> the app's button name.
_MOUSE_BUTTONS = {
    glfw.MOUSE_BUTTON_LEFT: "left",
    glfw.MOUSE_BUTTON_MIDDLE: "middle",
    glfw.MOUSE_BUTTON_RIGHT: "right",
}
#: glfw key -> the name the app's shortcut table (`KEYMAP`) uses for it.
_KEY_NAMES: dict[int, str] = {getattr(glfw, "KEY_" + b.key): b.key for b in KEYMAP}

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
    default = preset is None and scene is None and not options.get("action_units")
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
    window.app.model.message(f"no preset: {reason}; double-click to add vectors", "warning")
    return window

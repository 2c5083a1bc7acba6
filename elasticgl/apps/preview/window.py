"""The real-time preview window: see and shape the expression live (``elasticgl preview``).

The window owns the glfw window, its OpenGL context (``gc_mode = "context_gc"``, collected
by :func:`collect_garbage` once per frame) and the default framebuffer. It hands the context to a
:class:`elasticgl.gpu.pipeline.Pipeline` (the same one the headless renderer uses) and draws the
pipeline's output texture straight into the window through a present pass (no readback),
letterboxed. Dear ImGui (``imgui-bundle``) draws the panel and, on its background draw list,
the controls as in the paper's Figure 1; its draw data is rendered by a small moderngl
backend here (so every GL object belongs to this context and is released by
:meth:`Window.close`).

Editing (selection, drags, undo, hit testing) lives in :mod:`elasticgl.apps.preview.editor`, pure
Python; this module only maps window events to image coordinates and back.

Coordinates: glfw reports the cursor in window units ("screen coordinates"); the
framebuffer may have more pixels (HiDPI). ImGui works in window units with
``display_framebuffer_scale``; the letterbox
(:class:`elasticgl.apps.preview.editor.Letterbox`) is in framebuffer pixels so the GL
viewport is exact.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import glfw  # must come before imgui_bundle
import moderngl
import numpy as np
from imgui_bundle import imgui

from elasticgl.gpu import gl as _gl
from elasticgl.core.controls import ControlVector
from elasticgl.core.folds import find_folds
from elasticgl.apps.preview.editor import Editor, Letterbox, handle_position
from elasticgl.errors import UserError
from elasticgl.gpu.gl import ShaderError, load_program, max_texture_size, release
from elasticgl.io.overlay import GREEN, RED, SIGMA, ellipse_points
from elasticgl.gpu.pipeline import Pipeline
from elasticgl.resources import data_dir, preset_dir

#: The panel's width in window units.
PANEL_WIDTH = 360
#: How near (window units) the cursor must be to a red or green point to grab it.
HIT_RADIUS = 9.0
#: The green direction point is drawn at least this far (window units) from the red one.
MIN_HANDLE = 26.0
#: Radius (window units) of the drawn red and green points.
POINT_RADIUS = 5.0
#: Two presses within this many seconds and window units are a double-click.
DOUBLE_CLICK_S = 0.35
DOUBLE_CLICK_PX = 6.0
#: Files on disk are checked for changes this often (seconds).
POLL_FILES_S = 0.25
#: Frames per second of R's recordings.
RECORD_FPS = 30.0
#: Seconds without events after which an idle window waits for events instead of polling.
IDLE_AFTER_S = 1.0

SHORTCUTS = (
    ("drag a red point", "move the vector"),
    ("drag a green point", "turn the vector (only its direction counts)"),
    ("scroll over a vector", "sigma (and sigma_q with it)"),
    ("Shift + scroll", "d0"),
    ("double-click", "add a vector"),
    ("Delete / Backspace", "remove the selected vector"),
    ("Ctrl+Z / Ctrl+Shift+Z", "undo / redo (also Ctrl+Y)"),
    ("Ctrl+S", "save the vectors (preset or scene)"),
    ("Space", "play / pause neutral -> expression"),
    ("B", "before / after"),
    ("O", "overlay on / off"),
    ("P", "save a PNG of the current frame"),
    ("R", "start / stop recording an MP4 of the window"),
    ("H / F1", "this help"),
    ("Esc", "deselect, close this help"),
    ("Ctrl+Q", "quit"),
)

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


def _rgba(rgb: tuple[int, int, int], alpha: int = 255) -> int:
    return imgui.IM_COL32(rgb[0], rgb[1], rgb[2], alpha)


def _is_inside(path: Path, folder: Path) -> bool:
    try:
        path.resolve().relative_to(folder.resolve())
    except (ValueError, OSError):
        return False
    return True


def _signature(path: Path) -> tuple[int, int] | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_mtime_ns, st.st_size)


def _shown_path(path: Path) -> str:
    """``path`` relative to the working directory when it is inside it."""
    try:
        return os.path.join(".", str(path.resolve().relative_to(Path.cwd().resolve())))
    except (ValueError, OSError):
        return str(path)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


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


# --------------------------------------------------------------------------- GL passes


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


class PresentPass:
    """Draws a texture into the current framebuffer's viewport, flipped (shaders/present.frag)."""

    def __init__(self, ctx: moderngl.Context, *, directory: Path | None = None) -> None:
        self.ctx = ctx
        self.directory = directory
        self.program = load_program(ctx, "fullscreen.vert", "present.frag", directory=directory)
        self.vao = ctx.vertex_array(self.program, [])

    def reload_shaders(self) -> None:
        """Recompile; on a :class:`ShaderError` the old program stays."""
        program = load_program(
            self.ctx, "fullscreen.vert", "present.frag", directory=self.directory
        )
        vao = self.ctx.vertex_array(program, [])
        release(self.ctx, self.vao, self.program)
        self.program, self.vao = program, vao

    def render(self, texture: moderngl.Texture, viewport: tuple[int, int, int, int]) -> None:
        """Draw ``texture`` filling ``viewport`` (GL pixels, origin bottom-left)."""
        self.ctx.viewport = viewport
        texture.use(location=0)
        for name, value in (("image", 0), ("viewport", tuple(float(v) for v in viewport))):
            member = self.program.get(name, None)
            if member is not None:
                member.value = value  # type: ignore[union-attr]
        self.vao.render(moderngl.TRIANGLES, vertices=3)

    def release(self) -> None:
        """Release the program and vertex array."""
        release(self.ctx, self.vao, self.program)


class ImGuiRenderer:
    """Renders Dear ImGui's draw data with moderngl (shaders/imgui.vert, imgui.frag).

    Honours ``ImGuiBackendFlags_RendererHasTextures``: ImGui asks for its font atlas
    textures to be created, updated and destroyed, and they are moderngl textures here.
    """

    def __init__(self, ctx: moderngl.Context, *, directory: Path | None = None) -> None:
        self.ctx = ctx
        self.directory = directory
        self.textures: dict[int, moderngl.Texture] = {}
        self.vbo = ctx.buffer(reserve=1 << 16, dynamic=True)
        self.ibo = ctx.buffer(reserve=1 << 15, dynamic=True)
        self.program = load_program(ctx, "imgui.vert", "imgui.frag", directory=directory)
        self.vao = self._vertex_array(self.program)
        io = imgui.get_io()
        io.backend_flags |= imgui.BackendFlags_.renderer_has_textures
        platform = imgui.get_platform_io()
        platform.renderer_texture_max_width = max_texture_size(ctx)
        platform.renderer_texture_max_height = max_texture_size(ctx)

    def _vertex_array(self, program: moderngl.Program) -> moderngl.VertexArray:
        return self.ctx.vertex_array(
            program,
            [(self.vbo, "2f 2f 4f1", "position", "uv", "colour")],
            index_buffer=self.ibo,
            index_element_size=imgui.INDEX_SIZE,
        )

    def reload_shaders(self) -> None:
        """Recompile; on a :class:`ShaderError` the old program stays."""
        program = load_program(self.ctx, "imgui.vert", "imgui.frag", directory=self.directory)
        vao = self._vertex_array(program)
        release(self.ctx, self.vao, self.program)
        self.program, self.vao = program, vao

    def _update_textures(self) -> None:
        status = imgui.ImTextureStatus
        for tex in imgui.get_platform_io().textures:
            if tex.status in (status.want_create, status.want_updates):
                pixels = np.ascontiguousarray(tex.get_pixels_array())
                if tex.status == status.want_create:
                    texture = self.ctx.texture((tex.width, tex.height), 4, pixels.tobytes())
                    texture.repeat_x = texture.repeat_y = False
                    self.textures[texture.glo] = texture
                    tex.set_tex_id(texture.glo)
                else:
                    self.textures[tex.tex_id].write(pixels.tobytes())
                tex.status = status.ok
            elif tex.status == status.want_destroy and tex.unused_frames > 0:
                self._destroy(tex)

    def _destroy(self, tex: Any) -> None:
        texture = self.textures.pop(tex.tex_id, None)
        release(self.ctx, texture)
        tex.set_tex_id(0)
        tex.status = imgui.ImTextureStatus.destroyed

    def render(self, draw_data: Any, framebuffer_size: tuple[int, int]) -> None:
        """Draw ``draw_data`` into the current framebuffer of ``framebuffer_size`` pixels."""
        self._update_textures()
        fb_w, fb_h = framebuffer_size
        (dx, dy), (dw, dh) = draw_data.display_pos, draw_data.display_size
        if fb_w <= 0 or fb_h <= 0 or dw <= 0 or dh <= 0:
            return
        sx, sy = fb_w / dw, fb_h / dh
        ctx = self.ctx
        ctx.viewport = (0, 0, fb_w, fb_h)
        ctx.enable_only(moderngl.BLEND)
        ctx.blend_func = (
            moderngl.SRC_ALPHA,
            moderngl.ONE_MINUS_SRC_ALPHA,
            moderngl.ONE,
            moderngl.ONE_MINUS_SRC_ALPHA,
        )
        left, right, top, bottom = dx, dx + dw, dy, dy + dh
        projection = np.array(
            [
                [2 / (right - left), 0, 0, 0],
                [0, 2 / (top - bottom), 0, 0],
                [0, 0, -1, 0],
                [(right + left) / (left - right), (top + bottom) / (bottom - top), 0, 1],
            ],
            dtype="f4",
        )
        self.program["projection"].write(projection.tobytes())  # type: ignore[union-attr]
        atlas = self.program.get("atlas", None)
        if atlas is not None:
            atlas.value = 0  # type: ignore[union-attr]
        try:
            for commands in draw_data.cmd_lists:
                vertices = ctypes.string_at(
                    commands.vtx_buffer.data_address(),
                    commands.vtx_buffer.size() * imgui.VERTEX_SIZE,
                )
                indices = ctypes.string_at(
                    commands.idx_buffer.data_address(),
                    commands.idx_buffer.size() * imgui.INDEX_SIZE,
                )
                if len(vertices) > self.vbo.size:
                    self.vbo.orphan(2 * len(vertices))
                if len(indices) > self.ibo.size:
                    self.ibo.orphan(2 * len(indices))
                self.vbo.write(vertices)
                self.ibo.write(indices)
                for command in commands.cmd_buffer:
                    texture = self.textures.get(command.tex_ref.get_tex_id())
                    if texture is None or command.elem_count == 0:
                        continue
                    x0, y0, x1, y1 = command.clip_rect
                    x0, x1 = max(0.0, (x0 - dx) * sx), min(fb_w, (x1 - dx) * sx)
                    y0, y1 = max(0.0, (y0 - dy) * sy), min(fb_h, (y1 - dy) * sy)
                    if x1 <= x0 or y1 <= y0:
                        continue
                    left, bottom = math.floor(x0), math.floor(fb_h - y1)
                    ctx.scissor = (
                        left,
                        bottom,
                        math.ceil(x1) - left,
                        math.ceil(fb_h - y0) - bottom,
                    )
                    texture.use(location=0)
                    self.vao.render(
                        moderngl.TRIANGLES, vertices=command.elem_count, first=command.idx_offset
                    )
        finally:
            ctx.scissor = None
            ctx.disable(moderngl.BLEND)

    def release(self) -> None:
        """Release the textures ImGui asked for, the buffers and the program."""
        for tex in imgui.get_platform_io().textures:
            if tex.status != imgui.ImTextureStatus.destroyed and tex.tex_id:
                self._destroy(tex)
        release(self.ctx, *self.textures.values())
        self.textures.clear()
        release(self.ctx, self.vao, self.program, self.vbo, self.ibo)


# --------------------------------------------------------------------------- documents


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


def _save_target(path: Path, output_dir: Path) -> Path:
    bundled = _is_inside(path, data_dir())
    with contextlib.suppress(RuntimeError):
        bundled = bundled or _is_inside(path, preset_dir())
    return output_dir / path.name if bundled else path


# --------------------------------------------------------------------------- the window


class Window:
    """The preview window.

    Parameters
    ----------
    image
        The neutral photo, uint8 (H, W, 3|4).
    image_path
        Its file (for a scene's ``image`` key, bundled landmarks and output names).
    preset
        A bundled preset name or a preset file: placed on the face's landmarks.
    scene
        A scene file (pixels). At most one of ``preset`` and ``scene``; neither: no vectors
        (double-click adds some; Ctrl+S writes a new scene).
    landmarks
        (68, 2) landmarks of the face; default: bundled or detected when a preset needs them.
    size
        (width, height) of the window in window units.
    visible
        False opens a hidden window (tests, screenshots).
    vsync
        Swap with the display's refresh (True) or as fast as possible (benchmarks).
    output_dir
        Where P, R and saves of bundled files write (default: the working directory).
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
        if preset is not None and scene is not None:
            raise UserError("give a preset or a scene (--controls), not both")
        self.image = image
        self.image_path = Path(image_path) if image_path is not None else None
        self.output_dir = Path(output_dir) if output_dir is not None else Path.cwd()
        self._clock = clock or time.perf_counter
        self._landmarks = None if landmarks is None else np.asarray(landmarks, np.float64)
        self.messages: deque[tuple[str, str]] = deque(maxlen=6)  # (level, text)
        self.shader_error: str | None = None
        self.fold_warning: str | None = None
        self.notes: tuple[str, ...] = ()
        self.closed = True

        # state the panel and the shortcuts change
        self.intensity = 1.0
        self.overlay = True
        self.show_before = False
        self.show_panel = True
        self.show_help = False
        self.detail_enabled = True
        self.detail_strength = 1.0
        self.draft_while_moving = True  # skip the detail pass during drags and playback
        self.playing = False
        self.play_time = 0.0
        self.play_speed = 1.0
        self.easing = "smoothstep"
        self._timeline: Any = None
        self._timeline_key: tuple[float, str] | None = None

        # what the vectors come from; read before any window shows, so a bad file is an error
        self.detail: Any = None  # the DetailSpec of the document, at intensity 1
        self.document = Document("image", None, self._default_save_path())
        self.editor = Editor()
        if preset is not None:
            self._open_preset(preset, record=False)
        elif scene is not None:
            self._open_scene(Path(scene), record=False)

        problem = display_problem()
        if problem is not None:
            raise UserError(NO_DISPLAY_HELP.format(reason=problem))
        self._win = self._create_window(size, visible, title)
        self.closed = False
        try:
            glfw.make_context_current(self._win)
            glfw.swap_interval(1 if vsync else 0)
            self.ctx = moderngl.create_context(
                require=_gl.GL_VERSION, context=_GlfwLoader(self._win)
            )
            self.ctx.gc_mode = "context_gc"
            self._imgui = imgui.create_context()
            io = imgui.get_io()
            io.set_ini_filename("")
            io.config_flags |= imgui.ConfigFlags_.nav_enable_keyboard
            imgui.style_colors_dark()
            self.shader_folder = _gl.shader_dir()
            self.pipeline = Pipeline(self.ctx)
            self.present = PresentPass(self.ctx)
            self.gui = ImGuiRenderer(self.ctx)
            self.pipeline.set_image(image)
        except BaseException:
            self._teardown()
            raise
        self._install_callbacks()
        self._query_sizes()

        # per-frame state
        self._cursor = (0.0, 0.0)  # window units
        self._mods = 0
        self._last_press: tuple[float, float, float] | None = None  # time, x, y
        self._overlay_rects: list[tuple[float, float, float, float]] = []
        self._imgui_busy = False
        self._rendered_key: object = None
        self._shown_controls: tuple[ControlVector, ...] | None = None
        self._detail_loaded: Any = None
        self._fold_key: object = None
        self._changed_at = self._clock()
        self._last_frame: float | None = None
        self._last_event = self._clock()
        self._next_poll = 0.0
        self._watch: dict[Path, tuple[int, int] | None] = {}
        self._reset_watch()
        self.frame_ms: deque[float] = deque(maxlen=120)  # wall time between frames
        self.work_ms: deque[float] = deque(maxlen=120)  # time spent inside frame()
        self.renders = 0  # pipeline renders (a frame with no change renders nothing)
        self._recorder: Any = None
        self._record_start = 0.0
        self._record_size: tuple[int, int] | None = None
        self._capture: np.ndarray | None = None
        self._grab: tuple[moderngl.Texture, moderngl.Framebuffer] | None = None
        self._want_capture = False
        self.letterbox = Letterbox.fit(self.pipeline.size, (0, 0, *self.framebuffer_size))
        for note in self.notes:
            self.message(note)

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
        glfw.set_char_callback(win, lambda _w, c: self.on_char(c))
        glfw.set_window_focus_callback(win, lambda _w, f: imgui.get_io().add_focus_event(bool(f)))

    def _default_save_path(self) -> Path:
        stem = self.image_path.stem if self.image_path is not None else "scene"
        return self.output_dir / f"{stem}.toml"

    # -- geometry ----------------------------------------------------------------------------
    def _query_sizes(self) -> None:
        """Ask glfw for the window and framebuffer sizes (once per frame: each is a round
        trip to the display server)."""
        fw, fh = glfw.get_framebuffer_size(self._win)
        ww, wh = glfw.get_window_size(self._win)
        self._fb_size = (max(1, int(fw)), max(1, int(fh)))
        self._win_size = (max(1, int(ww)), max(1, int(wh)))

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

    def _layout(self) -> Letterbox:
        fw, fh = self.framebuffer_size
        rx, _ry = self.pixel_ratio
        panel = PANEL_WIDTH * rx if self.show_panel else 0.0
        canvas = (0.0, 0.0, max(1.0, fw - panel), float(fh))
        return Letterbox.fit(self.pipeline.size, canvas)

    def window_to_image(self, x: float, y: float) -> tuple[float, float]:
        """A cursor position (window units) -> image pixels."""
        rx, ry = self.pixel_ratio
        return self.letterbox.to_image(x * rx, y * ry)

    def image_to_window(self, x: float, y: float) -> tuple[float, float]:
        """Image pixels -> a cursor position (window units)."""
        rx, ry = self.pixel_ratio
        fx, fy = self.letterbox.to_framebuffer(x, y)
        return (fx / rx, fy / ry)

    def _image_per_unit(self) -> float:
        """Image pixels per window unit (for tolerances)."""
        rx, _ = self.pixel_ratio
        return rx / self.letterbox.scale[0]

    def _on_canvas(self, x: float, y: float) -> bool:
        ww, wh = self.window_size
        if not (0 <= x < ww - (PANEL_WIDTH if self.show_panel else 0) and 0 <= y < wh):
            return False
        if self._imgui_busy:
            return False
        return not any(x0 <= x < x1 and y0 <= y < y1 for x0, y0, x1, y1 in self._overlay_rects)

    # -- messages ----------------------------------------------------------------------------
    def message(self, text: str, level: str = "info") -> None:
        """Show one line in the panel (``level`` ``info``, ``warning`` or ``error``)."""
        self.messages.append((level, _one_line(text)))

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

    def _open_preset(self, name_or_path: str | os.PathLike[str], *, record: bool = True) -> None:
        from elasticgl.face.presets import load_preset

        preset = load_preset(name_or_path)
        controls, detail, notes = self._place(preset)
        path = preset.path
        self.document = Document(
            "preset",
            path,
            _save_target(path, self.output_dir) if path else self._default_save_path(),
            preset=preset,
        )
        self._set_controls(controls, detail, notes, record=record)

    def _place(self, preset: Any) -> tuple[tuple[ControlVector, ...], Any, tuple[str, ...]]:
        landmarks = self.landmarks()
        try:
            placed = preset.place(landmarks, intensity=1.0, image_path=self.image_path)
        except UserError as exc:  # the detail photo is missing or unreadable: warp only
            placed = preset.place(landmarks, intensity=1.0, use_detail=False)
            return placed.controls, None, (*placed.notes, f"detail off: {exc}")
        return placed.controls, placed.detail, placed.notes

    def _open_scene(self, path: Path, *, record: bool = True) -> None:
        from elasticgl.io.scene import load_scene

        scene = load_scene(path)
        notes: tuple[str, ...] = ()
        try:
            detail = scene.detail()
        except UserError as exc:
            detail, notes = None, (f"detail off: {exc}",)
        self.document = Document("scene", path, _save_target(path, self.output_dir), scene=scene)
        self._set_controls(scene.controls, detail, notes, record=record)

    def _set_controls(
        self,
        controls: Sequence[ControlVector],
        detail: Any,
        notes: tuple[str, ...],
        *,
        record: bool,
    ) -> None:
        self.editor.replace_all(controls, record=record)
        self.detail = detail
        self.notes = notes
        if not self.closed:
            for note in notes:
                self.message(note, "warning")

    def load_preset(self, name_or_path: str | os.PathLike[str]) -> bool:
        """Switch to a preset (the panel's picker); False, with the error shown, if it fails."""
        try:
            self._open_preset(name_or_path)
        except (UserError, ValueError, OSError) as exc:
            self.error(str(exc))
            return False
        self._reset_watch()
        self.message(f"loaded {self.document.label}")
        return True

    # -- state API (the panel's widgets call these; so can tests) ----------------------------
    def set_intensity(self, value: float) -> None:
        """The global intensity s >= 0 (docs/method.md E6): every d0 and the detail scale by it."""
        value = float(value)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"intensity must be a finite number >= 0, got {value!r}")
        self.intensity = value

    def play(self, playing: bool = True) -> None:
        """Start (or pause) the neutral -> expression animation."""
        self.playing = bool(playing)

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
        return self.editor.drag is not None or self.playing or self._imgui_busy

    def effective_controls(self) -> tuple[ControlVector, ...]:
        """The vectors the pipeline renders this frame (the editor's, d0 scaled)."""
        w = self.weight()
        if w == 1.0:
            return self.editor.controls
        return tuple(c.scaled(w) for c in self.editor.controls)

    # -- events ------------------------------------------------------------------------------
    def on_cursor_pos(self, x: float, y: float) -> None:
        """The cursor moved to (x, y) window units (glfw's cursor-position callback)."""
        self._last_event = self._clock()
        self._cursor = (float(x), float(y))
        imgui.get_io().add_mouse_pos_event(float(x), float(y))
        if self.editor.drag is not None:
            self.editor.move(*self.window_to_image(x, y))

    def on_mouse_button(self, button: int, action: int, mods: int) -> None:
        """A mouse button changed (glfw's mouse-button callback)."""
        self._last_event = now = self._clock()
        self._set_mods(mods)
        if button < imgui.MouseButton_.count:
            imgui.get_io().add_mouse_button_event(button, action == glfw.PRESS)
        if button != glfw.MOUSE_BUTTON_LEFT:
            return
        x, y = self._cursor
        if action == glfw.RELEASE:
            if self.editor.drag is not None:
                self.editor.release()
            return
        if action != glfw.PRESS or not self._on_canvas(x, y):
            return
        double = (
            self._last_press is not None
            and now - self._last_press[0] <= DOUBLE_CLICK_S
            and math.hypot(x - self._last_press[1], y - self._last_press[2]) <= DOUBLE_CLICK_PX
        )
        self._last_press = None if double else (now, x, y)
        ix, iy = self.window_to_image(x, y)
        unit = self._image_per_unit()
        hit = self.editor.press(ix, iy, tolerance=HIT_RADIUS * unit, min_length=MIN_HANDLE * unit)
        if hit is None and double:
            self.editor.add(ix, iy)

    def on_scroll(self, dx: float, dy: float) -> None:
        """The wheel turned (glfw's scroll callback); Shift (held) scrolls d0."""
        self._last_event = self._clock()
        imgui.get_io().add_mouse_wheel_event(float(dx), float(dy))
        x, y = self._cursor
        if dy == 0 or not self._on_canvas(x, y):
            return
        unit = self._image_per_unit()
        self.editor.scroll(
            *self.window_to_image(x, y),
            float(dy),
            d0=bool(self._mods & glfw.MOD_SHIFT),
            tolerance=HIT_RADIUS * unit,
            min_length=MIN_HANDLE * unit,
        )

    def on_char(self, codepoint: int) -> None:
        """A character was typed (glfw's char callback): for ImGui's text fields."""
        imgui.get_io().add_input_character(int(codepoint))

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
            self.error(str(exc))

    def _shortcut(self, key: int, mods: int, *, repeat: bool) -> None:
        ctrl = bool(mods & (glfw.MOD_CONTROL | glfw.MOD_SUPER))
        shift = bool(mods & glfw.MOD_SHIFT)
        if ctrl:
            if (key == glfw.KEY_Z and shift) or key == glfw.KEY_Y:
                if not self.editor.redo():
                    self.message("nothing to redo")
            elif key == glfw.KEY_Z:
                if not self.editor.undo():
                    self.message("nothing to undo")
            elif key == glfw.KEY_S and not repeat:
                self.save()
            elif key == glfw.KEY_Q:
                glfw.set_window_should_close(self._win, True)
            return
        if repeat and key not in (glfw.KEY_DELETE, glfw.KEY_BACKSPACE):
            return
        if key in (glfw.KEY_DELETE, glfw.KEY_BACKSPACE):
            self.editor.delete()
        elif key == glfw.KEY_P:
            self.screenshot()
        elif key == glfw.KEY_R:
            self.toggle_recording()
        elif key in (glfw.KEY_H, glfw.KEY_F1):
            self.show_help = not self.show_help
        elif key == glfw.KEY_SPACE:
            self.play(not self.playing)
        elif key == glfw.KEY_B:
            self.show_before = not self.show_before
        elif key == glfw.KEY_O:
            self.overlay = not self.overlay
        elif key == glfw.KEY_ESCAPE:
            if self.show_help:
                self.show_help = False
            else:
                self.editor.selected = None

    # -- files -------------------------------------------------------------------------------
    def _watched_files(self) -> list[Path]:
        files = sorted(
            p for p in self.shader_folder.glob("*") if p.suffix in (".frag", ".vert", ".glsl")
        )
        if self.document.path is not None:
            files.append(self.document.path)
        return files

    def _reset_watch(self) -> None:
        self._watch = {p: _signature(p) for p in self._watched_files()}

    def poll_files(self) -> None:
        """Reload what changed on disk: the preset or scene, and the shaders."""
        old = self._watch
        self._reset_watch()
        changed = [p for p, sig in self._watch.items() if old.get(p, sig) != sig]
        if not changed:
            return
        doc = self.document.path
        if doc is not None and doc in changed and self._watch.get(doc) is not None:
            self._reload_document()
        if any(p != doc for p in changed):
            self.reload_shaders()

    def _reload_document(self) -> None:
        doc = self.document
        try:
            if doc.kind == "preset":
                self._open_preset(doc.path)  # type: ignore[arg-type]
            else:
                self._open_scene(doc.path)  # type: ignore[arg-type]
        except (UserError, ValueError) as exc:
            self.error(str(exc))
            return
        self.message(f"reloaded {self.document.label}")

    def reload_shaders(self) -> bool:
        """Recompile every program; on an error keep the last good ones and show it."""
        try:
            reload = getattr(self.pipeline, "reload_shaders", None)
            if reload is not None:
                reload()
            self.present.reload_shaders()
            self.gui.reload_shaders()
        except ShaderError as exc:
            self.shader_error = _one_line(str(exc))
            return False
        if self.shader_error is not None:
            self.message("shaders compile again")
        self.shader_error = None
        self._rendered_key = None  # the new programs may draw differently
        return True

    def save(self, path: str | os.PathLike[str] | None = None) -> Path:
        """Write the current vectors atomically (Ctrl+S): a preset in its landmark-relative
        form, otherwise a scene in pixels that renders as the window shows it: the intensity
        is baked into d0, and intensity times the detail slider into ``[detail] strength``;
        with the detail switched off the scene is written without ``[detail]``."""
        doc = self.document
        target = Path(path) if path is not None else doc.save_path
        if doc.kind == "preset":
            from elasticgl.face.presets import load_preset, save_preset

            # vectors left as placed keep their own form (anchor mix, goal, mirror pair);
            # only edited or added ones are re-anchored to their nearest landmark
            edited = doc.preset.with_pixel_controls(self.editor.controls, self.landmarks())
            save_preset(target, edited)
            saved = load_preset(target)  # what is on disk (it round-trips exactly)
            self.document = Document("preset", target, target, preset=saved)
            # the detail regions sit on the landmarks as the vectors move them: place them
            # again for the saved vectors, so the window shows what 'render --preset' gives
            _controls, self.detail, _notes = self._place(saved)
            self.message(f"saved preset {saved.name!r} (landmark-relative) to {target}")
        else:
            from elasticgl.io.scene import save_scene

            controls = self.editor.controls
            if self.intensity != 1.0:
                controls = tuple(c.scaled(self.intensity) for c in controls)
            image = None
            if self.image_path is not None:
                image = Path(
                    os.path.relpath(self.image_path.resolve(), target.resolve().parent)
                ).as_posix()
            scene = doc.scene
            detail_table = scene.detail_table if scene is not None else None
            # what the window draws: the detail at strength * slider * intensity, or none
            # when it is switched off; the saved table says the same, so it renders alike
            dropped = detail_table is not None and self.detail is not None
            dropped = dropped and not self.detail_enabled
            strength_baked = False
            if dropped:
                detail_table = None
            elif detail_table is not None and self.detail is not None:
                strength = self.detail.strength * self.detail_strength * self.intensity
                if strength != self.detail.strength:
                    detail_table = {**detail_table, "strength": strength}
                    strength_baked = True
            save_scene(
                target,
                controls,
                image=image,
                detail_table=detail_table,
                # the table's relative paths (its detail source) are relative to the scene
                # it came from; a copy written elsewhere (a bundled scene) rebases them
                base_dir=scene.path.parent if scene is not None and scene.path else None,
            )
            from elasticgl.io.scene import load_scene

            baked = self.intensity != 1.0
            if baked:
                self.editor.replace_all(controls)
                self.intensity = 1.0
            saved_scene = load_scene(target)
            self.document = Document("scene", target, target, scene=saved_scene)
            if dropped or strength_baked:
                # show the saved file: its detail (strength baked in) at slider 1, or none
                try:
                    self.detail = saved_scene.detail()
                except UserError as exc:
                    self.detail = None
                    self.error(f"detail off: {exc}")
                self.detail_strength = 1.0
                self.detail_enabled = True
            self.message(
                f"saved scene ({len(controls)} vectors, pixels) to {target}"
                + (" with the intensity baked into d0" if baked else "")
                + (f", [detail] strength {strength:.3g}" if strength_baked else "")
                + (" without the detail (switched off)" if dropped else "")
            )
        self._reset_watch()
        return target

    def _numbered(self, suffix: str) -> Path:
        stem = self.image_path.stem if self.image_path is not None else "elasticgl"
        for n in range(1, 10000):
            candidate = self.output_dir / f"{stem}-preview-{n:03d}{suffix}"
            if not candidate.exists():
                return candidate
        raise UserError(f"{self.output_dir}: too many {stem}-preview-*{suffix} files")

    def current_frame(self) -> np.ndarray:
        """What the canvas shows, without the overlay, at image resolution (reads back)."""
        if self.show_before:
            return self.image.copy()
        self._render_pipeline(force=False)
        return self.pipeline.read()

    def screenshot(self, path: str | os.PathLike[str] | None = None) -> Path:
        """Save the current frame as a PNG (P): the rendered face at image resolution."""
        from elasticgl.io.images import write_image

        glfw.make_context_current(self._win)
        target = Path(path) if path is not None else self._numbered(".png")
        write_image(target, self.current_frame())
        self.message(f"saved frame to {target}")
        return target

    def toggle_recording(self, path: str | os.PathLike[str] | None = None) -> Path | None:
        """Start or stop recording the window to an MP4 (R); returns the file when stopped."""
        if self._recorder is not None:
            return self._stop_recording()
        from elasticgl.io.video import open_video

        target = Path(path) if path is not None else self._numbered(".mp4")
        self._recorder = open_video(target, fps=RECORD_FPS)
        self._record_start = self._clock()
        self._record_size = self.framebuffer_size
        self.message(f"recording to {target} (R stops)")
        return None

    def _stop_recording(self, reason: str = "") -> Path | None:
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

    @property
    def recording(self) -> bool:
        """Whether R's recording is running."""
        return self._recorder is not None

    def _record_frame(self, now: float) -> None:
        if self._recorder is None:
            return
        if self.framebuffer_size != self._record_size:
            self._stop_recording(" (stopped: the window was resized)")
            return
        due = int((now - self._record_start) * RECORD_FPS) + 1 - self._recorder.frames_written
        if due <= 0:
            return
        frame = self._read_screen()
        try:
            for _ in range(min(due, 5)):
                self._recorder.write(frame)
        except (UserError, OSError, ValueError) as exc:
            self._recorder = None  # write() aborted it
            self.error(f"recording failed: {exc}")

    def _read_screen(self) -> np.ndarray:
        """The back buffer as uint8 (H, W, 3), top row first. Blitted into a framebuffer of
        ours first: moderngl's read of the default framebuffer raises GL_INVALID_OPERATION."""
        size = self.framebuffer_size
        if self._grab is None or self._grab[0].size != size:
            self._release_grab()
            texture = self.ctx.texture(size, 4)
            self._grab = (texture, self.ctx.framebuffer(color_attachments=[texture]))
        self.ctx.copy_framebuffer(self._grab[1], self.ctx.screen)
        data = self._grab[1].read(components=3, alignment=1)
        self.ctx.screen.use()
        fw, fh = size
        return np.frombuffer(data, np.uint8).reshape(fh, fw, 3)[::-1].copy()

    def _release_grab(self) -> None:
        if self._grab is not None:
            release(self.ctx, self._grab[1], self._grab[0])
            self._grab = None

    def capture_window(self) -> np.ndarray:
        """Render one frame and return what the window shows, uint8 (H, W, 3) (reads back)."""
        self._want_capture = True
        self.frame()
        assert self._capture is not None
        image, self._capture = self._capture, None
        return image

    # -- rendering ---------------------------------------------------------------------------
    def _render_pipeline(self, *, force: bool) -> bool:
        """Warp (and add detail) if anything it depends on changed; True if it rendered."""
        controls = self.effective_controls()
        w = self.weight()
        has_detail_api = hasattr(self.pipeline, "set_detail")
        use_detail = has_detail_api and self.detail is not None and self.detail_enabled
        if use_detail and self.draft_while_moving and self.moving:
            use_detail = False  # the detail pass costs several warps on software GL
        if use_detail and self._detail_loaded is not self.detail:
            try:
                aligned, mask = self.detail.prepare(self.image.shape[:2], target=self.image)
                self.pipeline.set_detail(
                    aligned,
                    mask,
                    levels=self.detail.levels,
                    mode=self.detail.mode,
                    first_level=self.detail.first_level,
                )
                self._detail_loaded = self.detail
            except (UserError, ValueError) as exc:
                self.error(f"detail off: {exc}")
                self.detail = None
                use_detail = False
        strength = self.detail.strength * self.detail_strength * w if use_detail else 0.0
        key = (controls, use_detail, strength)
        if key == self._rendered_key and not force:
            return False
        try:
            self.pipeline.set_controls(controls)
            kwargs: dict[str, Any] = {}
            if has_detail_api:
                kwargs["detail"] = use_detail
                if use_detail:
                    self.pipeline.detail_strength = strength
            self.pipeline.render(**kwargs)
        except (ValueError, UserError) as exc:
            self.error(str(exc))
            self._rendered_key = key  # do not retry every frame
            return False
        self._rendered_key = key
        self._shown_controls = controls
        self.renders += 1
        return True

    def _check_folds(self, now: float) -> None:
        """Warn when the shown vectors fold the warp (checked once they rest for 0.3 s)."""
        controls = self._shown_controls
        if controls is None or self.editor.drag is not None or self.playing:
            return
        if controls != self._fold_key:
            if self._fold_key != ("pending", controls):
                self._fold_key = ("pending", controls)
                self._changed_at = now
            if now - self._changed_at < 0.3:
                return
            try:
                with np.errstate(under="ignore"):
                    report = find_folds(controls, self.image.shape[:2], step=4.0)
            except (FloatingPointError, ValueError):  # a check, never a reason to stop
                self._fold_key = controls
                return
            self.fold_warning = report.describe(controls) if report.folds else None
            self._fold_key = controls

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
        if self.playing:
            self.play_time += dt
        self._query_sizes()
        self.letterbox = self._layout()
        self._render_pipeline(force=False)
        self._check_folds(now)
        self._gui(dt)

        fw, fh = self.framebuffer_size
        ctx = self.ctx
        ctx.screen.use()
        ctx.scissor = None
        ctx.viewport = (0, 0, fw, fh)
        ctx.clear(0.11, 0.11, 0.12, 1.0)
        texture = self.pipeline.source if self.show_before else self.pipeline.output
        assert texture is not None
        self.present.render(texture, self.letterbox.gl_viewport(fh))
        self.gui.render(imgui.get_draw_data(), (fw, fh))
        if self._want_capture:
            self._want_capture = False
            self._capture = self._read_screen()
        self._record_frame(now)
        glfw.swap_buffers(self._win)
        collect_garbage(ctx)
        self.work_ms.append(1000.0 * (self._clock() - start))

    def run(self) -> None:
        """Show frames until the window is closed; then :meth:`close`."""
        try:
            while not glfw.window_should_close(self._win):
                idle = (
                    not self.playing
                    and self._recorder is None
                    and self.editor.drag is None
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

    # -- the panel and the overlay -----------------------------------------------------------
    def _gui(self, dt: float) -> None:
        io = imgui.get_io()
        ww, wh = self.window_size
        io.display_size = imgui.ImVec2(ww, wh)
        io.display_framebuffer_scale = imgui.ImVec2(*self.pixel_ratio)
        io.delta_time = max(dt, 1e-4)
        imgui.new_frame()
        self._overlay_rects = []
        if self.overlay:
            self._draw_overlay()
        if self.shader_error:
            self._draw_banner(self.shader_error)
        if self.show_panel:
            self._draw_panel(ww, wh)
        if self.show_help:
            self._draw_help(ww, wh)
        self._imgui_busy = imgui.is_any_item_active()
        imgui.render()

    def _draw_overlay(self) -> None:
        draw = imgui.get_background_draw_list()
        ww, wh = self.window_size
        right = ww - (PANEL_WIDTH if self.show_panel else 0)
        draw.push_clip_rect(imgui.ImVec2(0, 0), imgui.ImVec2(right, wh), False)
        unit = self._image_per_unit()
        white = imgui.IM_COL32(255, 255, 255, 220)
        black = imgui.IM_COL32(0, 0, 0, 255)
        box, (rx, ry) = self.letterbox, self.pixel_ratio
        (sx, sy), ox, oy = box.scale, box.x / rx, box.y / ry
        sx, sy = sx / rx, sy / ry
        for k, c in enumerate(self.editor.controls):
            selected = k == self.editor.selected
            ring = [imgui.ImVec2(ox + x * sx, oy + y * sy) for x, y in ellipse_points(c)]
            draw.add_polyline(
                ring,
                white if selected else _rgba(SIGMA, 200),
                2.5 if selected else 1.5,
                imgui.ImDrawFlags_.closed,
            )
            p1 = imgui.ImVec2(*self.image_to_window(c.x, c.y))
            p2 = imgui.ImVec2(*self.image_to_window(*handle_position(c, MIN_HANDLE * unit)))
            draw.add_line(p1, p2, white, 2.0 if selected else 1.5)
            draw.add_circle_filled(p2, POINT_RADIUS, _rgba(GREEN))
            draw.add_circle(p2, POINT_RADIUS, black, 0, 1.0)
            draw.add_circle_filled(p1, POINT_RADIUS, _rgba(RED))
            draw.add_circle(p1, POINT_RADIUS, black, 0, 1.0)
            if selected:
                draw.add_circle(p1, POINT_RADIUS + 3, white, 0, 2.0)
        draw.pop_clip_rect()

    def _draw_banner(self, text: str) -> None:
        draw = imgui.get_foreground_draw_list()
        ww, _ = self.window_size
        right = ww - (PANEL_WIDTH if self.show_panel else 0)
        height = imgui.get_text_line_height() * 2.2
        draw.add_rect_filled(
            imgui.ImVec2(0, 0), imgui.ImVec2(right, height), imgui.IM_COL32(120, 0, 0, 230)
        )
        draw.push_clip_rect(imgui.ImVec2(0, 0), imgui.ImVec2(right, height), True)
        draw.add_text(
            imgui.ImVec2(8, height * 0.25),
            imgui.IM_COL32(255, 255, 255, 255),
            "shader error (the last good program keeps running): " + text,
        )
        draw.pop_clip_rect()

    def _draw_panel(self, ww: int, wh: int) -> None:
        imgui.set_next_window_pos(imgui.ImVec2(ww - PANEL_WIDTH, 0))
        imgui.set_next_window_size(imgui.ImVec2(PANEL_WIDTH, wh))
        flags = (
            imgui.WindowFlags_.no_move
            | imgui.WindowFlags_.no_resize
            | imgui.WindowFlags_.no_collapse
            | imgui.WindowFlags_.no_saved_settings
        )
        imgui.begin("elasticgl", None, flags)
        try:
            self._panel_contents()
        except (UserError, ValueError, OSError) as exc:
            self.error(str(exc))
        imgui.end()

    def _panel_contents(self) -> None:
        name = self.image_path.name if self.image_path is not None else "image"
        width, height = self.pipeline.size
        imgui.text(f"{name}  {width}x{height}")
        imgui.text_disabled(self.document.label)

        # presets
        from elasticgl.face.presets import bundled_preset_names

        names = bundled_preset_names()
        current = -1
        if self.document.kind == "preset" and self.document.preset is not None:
            with contextlib.suppress(ValueError):
                current = names.index(self.document.preset.name)
        items = [*names] if current >= 0 else [*names, "(" + self.document.label + ")"]
        shown = current if current >= 0 else len(items) - 1
        changed, picked = imgui.combo("preset", shown, items)
        if changed and picked < len(names) and picked != current:
            self.load_preset(names[picked])

        changed, value = imgui.slider_float("intensity", self.intensity, 0.0, 2.0, "%.2f")
        if changed:
            self.set_intensity(value)

        # animation
        imgui.separator_text("animation: neutral -> expression")
        if imgui.button("pause" if self.playing else "play"):
            self.play(not self.playing)
        imgui.same_line()
        if imgui.button("stop"):
            self.playing = False
            self.play_time = 0.0
        imgui.same_line()
        imgui.text(f"weight {self.weight():.2f}")
        changed, speed = imgui.slider_float("speed", self.play_speed, 0.1, 4.0, "%.1fx")
        if changed:
            self.play_speed = max(0.1, speed)
        from elasticgl.io.timeline import EASINGS

        easings = list(EASINGS)
        changed, k = imgui.combo("easing", easings.index(self.easing), easings)
        if changed:
            self.easing = easings[k]

        # view and detail
        imgui.separator_text("view")
        _, self.overlay = imgui.checkbox("overlay (O)", self.overlay)
        imgui.same_line()
        _, self.show_before = imgui.checkbox("before (B)", self.show_before)
        if self.detail is not None and hasattr(self.pipeline, "set_detail"):
            _, self.detail_enabled = imgui.checkbox("detail", self.detail_enabled)
            imgui.same_line()
            imgui.set_next_item_width(-60)
            changed, s = imgui.slider_float("strength", self.detail_strength, 0.0, 2.0, "%.2f")
            if changed:
                self.detail_strength = max(0.0, s)
            _, self.draft_while_moving = imgui.checkbox(
                "draft while moving (detail when still)", self.draft_while_moving
            )
        else:
            imgui.text_disabled("detail: none in this preset / scene")

        self._vector_list()

        # files
        imgui.separator_text("file")
        if imgui.button("save (Ctrl+S)"):
            self.save()
        imgui.same_line()
        if imgui.button("undo"):
            self.editor.undo()
        imgui.same_line()
        if imgui.button("redo"):
            self.editor.redo()
        if imgui.button("PNG (P)"):
            self.screenshot()
        imgui.same_line()
        if imgui.button("stop recording (R)" if self.recording else "record MP4 (R)"):
            self.toggle_recording()
        imgui.text_disabled(f"saves to {_shown_path(self.document.save_path)}")

        # status
        imgui.separator_text("status")
        if self.frame_ms:
            frame = float(np.median(self.frame_ms))
            work = float(np.median(self.work_ms)) if self.work_ms else 0.0
            fps = 1000.0 / frame if frame > 0 else 0.0
            imgui.text(f"frame {frame:.1f} ms ({fps:.0f} fps), work {work:.1f} ms")
        if self.shader_error:
            imgui.push_text_wrap_pos(0.0)
            imgui.text_colored(imgui.ImVec4(1, 0.4, 0.4, 1), "shader: " + self.shader_error)
            imgui.pop_text_wrap_pos()
        if self.fold_warning:
            imgui.push_text_wrap_pos(0.0)
            imgui.text_colored(imgui.ImVec4(1, 0.7, 0.2, 1), self.fold_warning)
            imgui.pop_text_wrap_pos()
        imgui.push_text_wrap_pos(0.0)
        colours = {
            "error": (1, 0.4, 0.4, 1),
            "warning": (1, 0.7, 0.2, 1),
            "info": (0.7, 0.8, 0.7, 1),
        }
        for level, text in reversed(self.messages):
            imgui.text_colored(imgui.ImVec4(*colours.get(level, colours["info"])), text)
        imgui.pop_text_wrap_pos()
        imgui.text_disabled("H or F1: shortcuts")

    def _vector_list(self) -> None:
        ed = self.editor
        imgui.separator_text(f"vectors ({len(ed.controls)})")
        rows = min(max(len(ed.controls), 1), 6)
        imgui.begin_child(
            "vectors", imgui.ImVec2(0, rows * imgui.get_text_line_height_with_spacing() + 8)
        )
        for k, c in enumerate(ed.controls):
            label = f"#{k + 1:<3d} ({c.x:6.1f}, {c.y:6.1f})  sigma {c.sigma:4.1f}  d0 {c.d0:4.1f}"
            clicked, _ = imgui.selectable(f"{label}##v{k}", k == ed.selected)
            if clicked:
                ed.selected = k
        if not ed.controls:
            imgui.text_disabled("double-click the face to add a vector")
        imgui.end_child()
        k = ed.selected
        if k is None or k >= len(ed.controls):
            imgui.text_disabled("select a vector to edit it")
            return
        c = ed.controls[k]
        log = imgui.SliderFlags_.logarithmic
        fields = (
            ("sigma", c.sigma, 0.5, 150.0, "%.2f px", log),
            ("sigma_q", c.sigma_q or c.sigma, 0.5, 150.0, "%.2f px", log),
            ("d0", c.d0, 0.0, 80.0, "%.2f px", 0),
            ("angle", c.theta % 360.0, 0.0, 360.0, "%.1f deg", 0),
        )
        for name, value, lo, hi, fmt, flags in fields:
            changed, new = imgui.slider_float(f"{name}##edit", float(value), lo, hi, fmt, flags)
            if changed:
                try:
                    ed.update(k, **{name: float(new)})
                except ValueError as exc:
                    self.error(f"vector #{k + 1}: {exc}")
            if imgui.is_item_deactivated():
                ed.end_gesture()
        if imgui.button("delete vector (Del)"):
            ed.delete(k)

    def _draw_help(self, ww: int, wh: int) -> None:
        right = ww - (PANEL_WIDTH if self.show_panel else 0)
        imgui.set_next_window_pos(imgui.ImVec2(right / 2, wh / 2), 0, imgui.ImVec2(0.5, 0.5))
        flags = imgui.WindowFlags_.always_auto_resize | imgui.WindowFlags_.no_saved_settings
        expanded, still_open = imgui.begin("shortcuts", True, flags)
        if expanded:
            if imgui.begin_table("keys", 2):
                for what, does in SHORTCUTS:
                    imgui.table_next_row()
                    imgui.table_next_column()
                    imgui.text(what)
                    imgui.table_next_column()
                    imgui.text_disabled(does)
                imgui.end_table()
        pos, size = imgui.get_window_pos(), imgui.get_window_size()
        self._overlay_rects.append((pos.x, pos.y, pos.x + size.x, pos.y + size.y))
        imgui.end()
        if still_open is False:
            self.show_help = False

    # -- closing -----------------------------------------------------------------------------
    def close(self) -> None:
        """Stop a recording, release every GL object, the context and the window. Idempotent."""
        if self.closed:
            return
        self._stop_recording()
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
        if ctx is not None and getattr(self, "_grab", None) is not None:
            self._release_grab()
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
        glfw.make_context_current(None)
        glfw.destroy_window(win)
        self._win = None

    def __enter__(self) -> Window:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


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


# --------------------------------------------------------------------------- entry point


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
    window.message(f"no preset: {reason}; double-click to add vectors", "warning")
    return window

"""The preview window with the real glfw (under ``xvfb-run -a`` in CI), driven by its event
handlers with synthetic events.

The editing model's rules (documents, Ctrl+S's baking, file watching, playback, folds) are
tested without a window in tests/test_preview_model.py; here they are checked where the
picture matters, through the real window.

These tests skip only when no display is available AND ``ELASTICGL_REQUIRE_WINDOW`` is
unset; CI sets it, so there a missing display or imgui-bundle fails instead.

Colour tolerance: the window renders through the same pipeline as the headless renderer,
so it is held to tests/test_renderer.py's bound for smooth images: max |gpu - reference|
<= 2 levels (a <= 0.15 px position error on |grad I| < 8 levels/px, plus rounding).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from elasticgl.core import reference
from elasticgl.core.controls import ControlVector
from elasticgl.expression import ExpressionRequest, build_expression
from elasticgl.io.images import read_image, write_image
from elasticgl.io.scene import load_scene, save_scene

W, H = 160, 120  # the test image; the canvas below shows it at 2x


def _problem() -> str | None:
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return "no DISPLAY or WAYLAND_DISPLAY (run under xvfb-run -a)"
    try:
        from elasticgl.apps.preview.window import display_problem
    except ImportError as exc:  # imgui-bundle or glfw missing
        return f"cannot import the window: {exc}"
    return display_problem()


@pytest.fixture(scope="module")
def display() -> None:
    problem = _problem()
    if problem is not None:
        if os.environ.get("ELASTICGL_REQUIRE_WINDOW"):
            pytest.fail(f"ELASTICGL_REQUIRE_WINDOW is set but no window can open: {problem}")
        pytest.skip(problem)


CONTROLS = (
    ControlVector(60.0, 50.0, 12.0, 6.0, angle=30.0),
    ControlVector(110.0, 70.0, 10.0, 5.0, angle=200.0, sigma_q=7.0),
)


@pytest.fixture
def files(tmp_path: Path, smooth_image) -> tuple[Path, Path]:
    image_path = tmp_path / "face.png"
    write_image(image_path, smooth_image(np.random.default_rng(3), (H, W)))
    scene_path = tmp_path / "face.toml"
    save_scene(scene_path, CONTROLS, image="face.png")
    return image_path, scene_path


def open_window(image_path: Path, **options):
    from elasticgl.apps.preview.window import PANEL_WIDTH, Window

    options.setdefault("scene", image_path.with_suffix(".toml"))
    window = Window(
        read_image(image_path),
        image_path=image_path,
        size=(PANEL_WIDTH + 2 * W, 2 * H),
        visible=False,
        vsync=False,
        output_dir=image_path.parent,
        **options,
    )
    window.frame()
    return window


def assert_matches_reference(window, controls) -> None:
    assert window.ctx.error == "GL_NO_ERROR"
    got = window.pipeline.read().astype(np.float64)
    expected = 255 * reference.warp(window.app.model.image, controls)
    assert np.abs(got - expected).max() <= 2.0


def drag(window, start: tuple[float, float], by: tuple[float, float], steps: int = 4) -> None:
    """Press at ``start`` (window units), move by ``by`` in ``steps``, release; one frame."""
    import glfw

    x, y = start
    window.on_cursor_pos(x, y)
    window.on_mouse_button(glfw.MOUSE_BUTTON_LEFT, glfw.PRESS, 0)
    for k in range(1, steps + 1):
        window.on_cursor_pos(x + by[0] * k / steps, y + by[1] * k / steps)
    window.on_mouse_button(glfw.MOUSE_BUTTON_LEFT, glfw.RELEASE, 0)
    window.frame()


def key(window, name: str, mods: int = 0) -> None:
    import glfw

    code = getattr(glfw, f"KEY_{name}")
    window.on_key(code, 0, glfw.PRESS, mods)
    window.on_key(code, 0, glfw.RELEASE, mods)


@pytest.mark.window
def test_drag_moves_the_point_by_the_dragged_amount_and_the_frame_follows(display, files):
    image_path, _ = files
    with open_window(image_path) as window:
        box = window.app.letterbox
        assert (box.width, box.height) == (2 * W, 2 * H)  # the canvas fits the image at 2x
        assert window.app.model.editor.controls == CONTROLS
        assert_matches_reference(window, CONTROLS)
        before = window.pipeline.read()

        c = CONTROLS[0]
        start = window.app.image_to_window(c.x, c.y)
        drag(window, start, (14.0, -9.0))
        ratio = window.app.pixel_ratio[0] / box.scale[0]  # image pixels per window unit
        moved = window.app.model.editor.controls[0]
        assert moved.x == pytest.approx(c.x + 14.0 * ratio)
        assert moved.y == pytest.approx(c.y - 9.0 * ratio)
        assert (moved.sigma, moved.d0, moved.theta) == (c.sigma, c.d0, c.theta)
        assert window.app.model.editor.controls[1] == CONTROLS[1]
        after = window.pipeline.read()
        assert np.abs(after.astype(int) - before).max() > 10
        assert_matches_reference(window, window.app.model.editor.controls)

        # the green point turns the vector: drag it to straight above the red point
        tip = window.app.image_to_window(*_handle(window, moved))
        above = window.app.image_to_window(moved.x, moved.y - 20)
        drag(window, tip, (above[0] - tip[0], above[1] - tip[1]))
        turned = window.app.model.editor.controls[0]
        assert turned.theta == pytest.approx(90.0, abs=1e-6)
        assert (turned.x, turned.y, turned.d0) == (moved.x, moved.y, moved.d0)
        assert_matches_reference(window, window.app.model.editor.controls)


def _handle(window, c):
    from elasticgl.apps.preview.editor import handle_position
    from elasticgl.apps.preview.window import MIN_HANDLE

    return handle_position(
        c, MIN_HANDLE * window.app.pixel_ratio[0] / window.app.letterbox.scale[0]
    )


@pytest.mark.window
def test_intensity_changes_the_frame(display, files):
    image_path, _ = files
    with open_window(image_path) as window:
        full = window.pipeline.read()
        window.app.model.set_intensity(0.5)
        window.frame()
        half = window.pipeline.read()
        assert np.abs(half.astype(int) - full).max() > 5
        assert_matches_reference(window, [c.scaled(0.5) for c in CONTROLS])
        window.app.model.set_intensity(0.0)
        window.frame()
        assert np.abs(window.pipeline.read().astype(int) - window.app.model.image).max() <= 1


@pytest.mark.window
def test_shortcuts_undo_redo_delete_add_scroll_help(display, files):
    import glfw

    image_path, _ = files
    with open_window(image_path) as window:
        ed = window.app.model.editor
        c = CONTROLS[1]
        drag(window, window.app.image_to_window(c.x, c.y), (10, 10))
        assert ed.controls[1] != c and ed.selected == 1
        key(window, "Z", glfw.MOD_CONTROL)
        assert ed.controls == CONTROLS
        key(window, "Z", glfw.MOD_CONTROL | glfw.MOD_SHIFT)
        assert ed.controls[1] != c
        key(window, "Z", glfw.MOD_CONTROL)
        key(window, "DELETE")
        assert len(ed.controls) == 1 and ed.controls[0] == CONTROLS[0]
        key(window, "Z", glfw.MOD_CONTROL)
        assert ed.controls == CONTROLS

        # scroll over the first vector: sigma; with Shift held: d0
        window.on_cursor_pos(*window.app.image_to_window(CONTROLS[0].x + 3, CONTROLS[0].y + 3))
        window.on_scroll(0, 2)
        assert ed.controls[0].sigma == pytest.approx(CONTROLS[0].sigma * 1.1**2)
        window.on_key(glfw.KEY_LEFT_SHIFT, 0, glfw.PRESS, 0)
        window.on_scroll(0, 1)
        window.on_key(glfw.KEY_LEFT_SHIFT, 0, glfw.RELEASE, glfw.MOD_SHIFT)
        assert ed.controls[0].d0 == pytest.approx(CONTROLS[0].d0 + 0.5)
        window.on_scroll(0, 1)  # Shift released: sigma again
        assert ed.controls[0].d0 == pytest.approx(CONTROLS[0].d0 + 0.5)

        # double-click on empty canvas adds a vector there
        spot = window.app.image_to_window(20.0, 100.0)
        window.on_cursor_pos(*spot)
        for _ in range(2):
            window.on_mouse_button(glfw.MOUSE_BUTTON_LEFT, glfw.PRESS, 0)
            window.on_mouse_button(glfw.MOUSE_BUTTON_LEFT, glfw.RELEASE, 0)
        assert len(ed.controls) == 3
        assert (ed.controls[2].x, ed.controls[2].y) == pytest.approx((20.0, 100.0))
        window.frame()
        assert_matches_reference(window, ed.controls)

        # clicks on the panel do not reach the canvas
        window.on_cursor_pos(window.app.window_size[0] - 10, 100)
        for _ in range(2):
            window.on_mouse_button(glfw.MOUSE_BUTTON_LEFT, glfw.PRESS, 0)
            window.on_mouse_button(glfw.MOUSE_BUTTON_LEFT, glfw.RELEASE, 0)
        assert len(ed.controls) == 3

        key(window, "H")
        assert window.app.model.show_help
        window.frame()
        key(window, "F1")
        assert not window.app.model.show_help
        key(window, "O")
        key(window, "B")
        assert not window.app.model.overlay and window.app.model.show_before
        window.frame()
        assert window.app.current_frame().tolist() == window.app.model.image.tolist()


@pytest.mark.window
def test_ctrl_s_writes_a_scene_that_renders_identically(display, files, tmp_path):
    import glfw

    image_path, scene_path = files
    with open_window(image_path) as window:
        c = CONTROLS[0]
        drag(window, window.app.image_to_window(c.x, c.y), (-12.0, 6.0))
        window.app.model.set_intensity(0.8)
        window.frame()
        shown = window.pipeline.read()
        edited = tuple(x.scaled(0.8) for x in window.app.model.editor.controls)
        key(window, "S", glfw.MOD_CONTROL)
        assert load_scene(scene_path).controls == edited  # numbers round-trip exactly
        assert (
            window.app.model.intensity == 1.0 and window.app.model.editor.controls == edited
        )  # baked
        assert sorted(p.name for p in tmp_path.iterdir()) == ["face.png", "face.toml"]
        window.app.poll_files()  # our own write is not taken for an outside edit
        assert not [m for m in window.app.model.messages if "reloaded" in m[1]]

    headless = _render(tmp_path, str(image_path), "--controls", str(scene_path))
    # the same pipeline on the same Mesa (the window's context, a renderer's): the same pixels
    assert np.abs(headless.astype(int) - shown).max() <= 1


def _render(cwd: Path, *args: str) -> np.ndarray:
    """``elasticgl render ARGS -o out.png`` run in ``cwd`` (its own renderer, relative paths
    resolved from there, as a user's command in that folder); the picture."""
    from elasticgl.apps.cli.command import main

    out = cwd / "rendered.png"
    here = os.getcwd()
    os.chdir(cwd)
    try:
        code = main(["render", *args, "-o", str(out)])
    finally:
        os.chdir(here)
    assert code == 0
    return read_image(out).astype(int)


def _open_detail_scene(tmp_path: Path):
    from elasticgl.resources import data_dir
    from elasticgl.apps.preview.window import Window

    image_path = data_dir() / "hopper.jpg"
    window = Window(
        read_image(image_path),
        image_path=image_path,
        scene=data_dir() / "hopper_smile_detail.toml",
        size=(700, 400),
        visible=False,
        vsync=False,
        output_dir=tmp_path,
    )
    window.frame()
    return window


@pytest.mark.window
def test_ctrl_s_of_the_bundled_detail_scene_keeps_its_detail_source(display, tmp_path):
    import glfw

    from elasticgl.resources import data_dir

    bundled = data_dir() / "hopper_smile_detail.toml"
    original = bundled.read_bytes()
    with _open_detail_scene(tmp_path) as window:
        assert window.app.model.detail is not None and window.app.model.document.kind == "scene"
        shown = window.pipeline.read().astype(int)
        key(window, "S", glfw.MOD_CONTROL)
        saved = tmp_path / "hopper_smile_detail.toml"
        assert window.app.model.document.path == saved and bundled.read_bytes() == original
        assert (saved.parent / load_scene(saved).detail_table["source"]).resolve() == (
            data_dir() / "astronaut.png"
        ).resolve()
        assert (
            window.app.model.detail is not None
        )  # the saved copy's detail loads in the window too
    # the saved copy, rendered headless from its own folder, gives the window's picture
    assert np.abs(_render(tmp_path, "--controls", str(saved)) - shown).max() <= 1


@pytest.mark.window
@pytest.mark.parametrize(
    ("slider", "intensity", "detail_on"), [(0.3, 0.5, True), (1.0, 0.5, True), (0.3, 1.0, False)]
)
def test_a_saved_detail_scene_renders_as_the_window_shows_it(
    display, tmp_path, slider, intensity, detail_on
):
    import glfw

    with _open_detail_scene(tmp_path) as window:
        full = window.app.model.detail.strength
        window.app.model.detail_strength = slider
        window.app.model.set_intensity(intensity)
        window.app.model.detail_enabled = detail_on
        window.frame()
        shown = window.pipeline.read().astype(int)
        key(window, "S", glfw.MOD_CONTROL)
        saved = tmp_path / "hopper_smile_detail.toml"
        table = load_scene(saved).detail_table
        if detail_on:
            assert table["strength"] == full * slider * intensity
        else:
            assert table is None
        # the window now shows the saved file as it is: intensity and slider at 1
        assert window.app.model.intensity == 1.0 and window.app.model.detail_strength == 1.0
        assert (window.app.model.detail is not None) == detail_on
        window.frame()
        assert np.abs(window.pipeline.read().astype(int) - shown).max() <= 1
    assert np.abs(_render(tmp_path, "--controls", str(saved)) - shown).max() <= 1


@pytest.mark.window
def test_preset_saves_landmark_relative_and_never_over_the_bundled_file(display, tmp_path):
    import glfw

    from elasticgl.face.landmarks import sample_landmarks
    from elasticgl.face.presets import load_preset
    from elasticgl.resources import data_dir, preset_dir
    from elasticgl.apps.preview.window import Window

    bundled = (preset_dir() / "happy.toml").read_bytes()
    image_path = data_dir() / "hopper.jpg"
    with Window(
        read_image(image_path),
        image_path=image_path,
        preset="happy",
        size=(700, 400),
        visible=False,
        vsync=False,
        output_dir=tmp_path,
    ) as window:
        window.frame()
        assert window.app.model.detail is not None and window.app.model.detail_enabled
        assert (
            window.app.model.document.kind == "preset" and len(window.app.model.editor.controls) > 4
        )
        c = window.app.model.editor.controls[0]
        drag(window, window.app.image_to_window(c.x, c.y), (3.0, -4.0))
        assert window.app.model.editor.controls[0] != c
        key(window, "S", glfw.MOD_CONTROL)
        saved = tmp_path / "happy.toml"
        assert saved.is_file() and window.app.model.document.path == saved
        assert (preset_dir() / "happy.toml").read_bytes() == bundled
        # what 'render --preset saved' gives (its mouth opens: the vectors moving both sides)
        built = build_expression(
            ExpressionRequest(
                presets=((load_preset(saved), 1.0),), faces=(sample_landmarks("hopper"),)
            ),
            shape=window.app.model.image.shape,
        )
        for got, want in zip(built.controls, window.app.model.editor.controls, strict=True):
            assert (got.x, got.y, got.sigma, got.d0) == pytest.approx(
                (want.x, want.y, want.sigma, want.d0), abs=1e-6
            )
            assert got.theta % 360 == pytest.approx(want.theta % 360, abs=1e-6)
        window.frame()  # still: with the detail placed for the saved vectors
        shown = window.pipeline.read()
        window.app.model.detail_enabled = False
        window.frame()
        shown_warp = window.pipeline.read()

    def render(*flags: str) -> np.ndarray:
        return _render(tmp_path, "--preset", str(saved), *flags)

    assert np.abs(render("--no-detail") - shown_warp).max() == 0
    # with the detail pass too: the window rebuilt its detail pyramids for the saved
    # preset's regions, in new level textures that DetailPass clears when it makes them
    assert np.abs(render().astype(int) - shown).max() == 0


@pytest.mark.window
def test_broken_shader_and_bad_scene_edits_show_errors_and_the_window_keeps_running(
    display, files, tmp_path, monkeypatch
):
    import elasticgl.gpu.shader_loader
    from elasticgl.resources import shader_dir

    shaders = tmp_path / "shaders"
    shutil.copytree(shader_dir(), shaders)
    monkeypatch.setattr(elasticgl.gpu.shader_loader, "shader_dir", lambda: shaders)
    image_path, scene_path = files
    with open_window(image_path) as window:
        assert window.app.model.shader_folder == shaders
        good = (shaders / "warp.frag").read_text()
        lines = good.splitlines()
        lines.insert(3, "this is not GLSL;")
        _write_later(shaders / "warp.frag", "\n".join(lines) + "\n")
        window.app.poll_files()
        assert window.app.model.shader_error is not None
        assert (
            "warp.frag:" in window.app.model.shader_error
            and "\n" not in window.app.model.shader_error
        )
        c = CONTROLS[0]
        drag(window, window.app.image_to_window(c.x, c.y), (8.0, 8.0))  # still renders
        window.frame()
        assert_matches_reference(window, window.app.model.editor.controls)  # the last good program
        _write_later(shaders / "warp.frag", good)
        window.app.poll_files()
        assert window.app.model.shader_error is None
        window.frame()
        assert_matches_reference(window, window.app.model.editor.controls)

        # a scene edited on disk into nonsense: the error is shown, the vectors stay
        controls = window.app.model.editor.controls
        _write_later(scene_path, "[[control]]\nx = 'left'\n")
        window.app.poll_files()
        level, text = window.app.model.messages[-1]
        assert level == "error" and "face.toml" in text and "control #1" in text
        assert window.app.model.editor.controls == controls
        window.frame()
        # a good edit is reloaded live
        moved = (CONTROLS[0].replace(x=30.0), CONTROLS[1])
        save_scene(scene_path, moved)
        _bump(scene_path)
        window.app.poll_files()
        assert window.app.model.editor.controls == moved
        window.frame()
        assert_matches_reference(window, moved)


def _bump(path: Path) -> None:
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 2_000_000_000))


def _write_later(path: Path, text: str) -> None:
    """Write ``text`` with an mtime surely newer than the last one (coarse file systems)."""
    path.write_text(text)
    _bump(path)


@pytest.mark.window
def test_png_and_recording(display, files, tmp_path, monkeypatch):
    import elasticgl.io.video

    image_path, _ = files
    with open_window(image_path) as window:
        key(window, "P")
        png = tmp_path / "face-preview-001.png"
        assert read_image(png).tolist() == window.pipeline.read().tolist()
        key(window, "R")
        assert window.app.recording
        for _ in range(3):
            window.frame()
        key(window, "R")
        assert not window.app.recording
        mp4 = tmp_path / "face-preview-001.mp4"
        assert mp4.is_file() and mp4.stat().st_size > 0

        def no_pyav(*args, **kwargs):
            raise elasticgl.errors.UserError("MP4 needs PyAV: pip install 'elasticgl[video]'")

        import elasticgl.errors

        monkeypatch.setattr(elasticgl.io.video, "open_video", no_pyav)
        key(window, "R")
        assert not window.app.recording
        assert window.app.model.messages[-1] == (
            "error",
            "MP4 needs PyAV: pip install 'elasticgl[video]'",
        )
        window.frame()


@pytest.mark.window
def test_close_releases_every_gl_object(display, files, gl_objects_made):
    made = gl_objects_made
    image_path, _ = files
    window = open_window(image_path)
    c = CONTROLS[0]
    drag(window, window.app.image_to_window(c.x, c.y), (5.0, 5.0))
    window.app.model.set_intensity(1.5)
    window.app.model.show_help = True
    window.frame()
    assert window.app.reload_shaders()
    window.frame()
    window.app.screenshot()
    assert len(made) >= 12
    window.close()
    alive = [obj for obj in made if type(obj.mglo).__name__ != "InvalidObject"]
    assert not alive, alive
    window.close()  # twice is fine
    with pytest.raises(RuntimeError, match="closed"):
        window.frame()


def test_preview_without_a_display_is_a_one_line_error(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    run = subprocess.run(
        [sys.executable, "-m", "elasticgl", "preview"],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=60,
    )
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, run.stderr
    assert lines[0].startswith("elasticgl: error: elasticgl preview needs a display")
    assert "elasticgl render" in lines[0] and "elasticgl animate" in lines[0]
    assert run.stdout == ""


@pytest.mark.window
def test_open_preview_defaults(display, files, tmp_path):
    from elasticgl.apps.preview.window import open_preview

    with open_preview(visible=False, vsync=False, size=(700, 400), output_dir=tmp_path) as w:
        assert w.app.model.document.kind == "preset" and w.app.model.document.preset.name == "happy"
        assert w.app.model.image_path.name == "hopper.jpg" and len(w.app.model.editor.controls) > 4
        assert w.app.model.document.save_path == tmp_path / "happy.toml"
        w.app.model.detail_enabled = False
        w.frame()
    image_path, _ = files  # a face-less image: no landmarks, so no preset
    with open_preview(image_path, visible=False, vsync=False, size=(700, 400)) as w:
        assert w.app.model.editor.controls == () and w.app.model.document.kind == "image"
        assert (
            w.app.model.messages[-1][0] == "warning" and "landmarks" in w.app.model.messages[-1][1]
        )
        w.frame()


@pytest.mark.window
def test_hidpi_framebuffer_maps_the_cursor_through_the_pixel_ratio(display, files):
    import glfw

    image_path, _ = files
    with open_window(image_path) as window:
        at_1x = window.app.image_to_window(CONTROLS[0].x, CONTROLS[0].y)
        # as on a display with 2 framebuffer pixels per window unit: the size callback
        # (glfw calls it from poll_events when the framebuffer's size changes)
        width, height = glfw.get_framebuffer_size(window._win)
        window.on_framebuffer_size(2 * width, 2 * height)
        window.frame()
        assert window.app.pixel_ratio == (2.0, 2.0)
        box = window.app.letterbox
        assert (box.width, box.height) == (4 * W, 4 * H)  # in framebuffer pixels
        assert window.app.image_to_window(CONTROLS[0].x, CONTROLS[0].y) == pytest.approx(at_1x)
        drag(window, at_1x, (10.0, -6.0))
        moved = window.app.model.editor.controls[0]
        # 10 window units = 20 framebuffer pixels = 5 image pixels at 4 framebuffer px per px
        assert (moved.x, moved.y) == pytest.approx((CONTROLS[0].x + 5.0, CONTROLS[0].y - 3.0))
        assert_matches_reference(window, window.app.model.editor.controls)


@pytest.mark.window
def test_a_resized_window_lays_out_anew_from_the_size_callbacks(display, files):
    import glfw

    image_path, _ = files
    with open_window(image_path) as window:
        before = window.app.framebuffer_size
        glfw.set_window_size(window._win, before[0] + 60, before[1] + 40)
        for _ in range(50):  # the display server answers within a few polls
            window.frame()
            if window.app.framebuffer_size != before:
                break
        assert window.app.framebuffer_size == (before[0] + 60, before[1] + 40)
        assert window.app.window_size == window.app.framebuffer_size  # no HiDPI under Xvfb
        assert window.app.letterbox.canvas is not None
        assert window.app.letterbox.canvas[3] == before[1] + 40  # the canvas follows


@pytest.mark.window
def test_window_and_headless_renderer_share_a_process(display, files):
    # CI runs every test in one process: EGL contexts of the renderer tests live on while
    # the window opens (a GLX window context would then die with BadAccess)
    from elasticgl.gpu.renderer import Renderer

    image_path, _ = files
    with Renderer() as headless:
        expected = headless.warp(read_image(image_path), CONTROLS)
        with open_window(image_path) as window:
            assert window.pipeline.read().tolist() == expected.tolist()
            headless.warp(read_image(image_path), CONTROLS[:1])  # switches contexts
            shot = window.capture_window()
            assert window.ctx.error == "GL_NO_ERROR"
            assert shot.shape == (*window.app.framebuffer_size[::-1], 3)
            box = window.app.letterbox
            inside = shot[box.y + 5 : box.y + box.height - 5, box.x + 5 : box.x + box.width - 5]
            assert inside.std() > 5  # the face is drawn, not the clear colour


@pytest.mark.window
def test_a_folding_edit_is_reported_once_the_vectors_rest(display, files):
    now = [0.0]
    image_path, _ = files
    with open_window(image_path, clock=lambda: now[0]) as window:
        for _ in range(3):
            now[0] += 0.5
            window.frame()
        assert window.app.model.fold_warning is None
        window.app.model.editor.update(0, d0=3 * CONTROLS[0].sigma)  # d0 > 1.65 sigma folds (E2)
        window.frame()
        assert window.app.model.fold_warning is None  # not while the edit may go on
        now[0] += 0.5
        window.frame()
        assert window.app.model.fold_warning is not None and "#0" in window.app.model.fold_warning
        window.app.model.editor.undo()
        for _ in range(2):
            now[0] += 0.5
            window.frame()
        assert window.app.model.fold_warning is None


def _bilinear(image: np.ndarray, x: float, y: float) -> np.ndarray:
    """``image`` sampled at (x, y) pixels as GL's linear filter does (texel centres at +0.5)."""
    x, y = x - 0.5, y - 0.5
    i, j = int(np.floor(x)), int(np.floor(y))
    fx, fy = x - i, y - j
    top = (1 - fx) * image[j, i] + fx * image[j, i + 1]
    bottom = (1 - fx) * image[j + 1, i] + fx * image[j + 1, i + 1]
    return (1 - fy) * top + fy * bottom


def _units(window) -> tuple[float, float]:
    """Image pixels per window unit, horizontally and vertically."""
    (rx, ry), (sx, sy) = window.app.pixel_ratio, window.app.letterbox.scale
    return (rx / sx, ry / sy)


@pytest.mark.window
def test_zoomed_and_panned_the_handles_still_grab_and_the_canvas_shows_the_zoomed_frame(
    display, files
):
    import glfw

    from elasticgl.apps.preview.editor import ZOOM_STEP

    image_path, _ = files
    with open_window(image_path) as window:
        ed = window.app.model.editor
        c = CONTROLS[0]
        at = window.app.image_to_window(c.x, c.y)
        window.on_cursor_pos(*at)
        window.on_key(glfw.KEY_LEFT_CONTROL, 0, glfw.PRESS, 0)
        window.on_scroll(0, 3)  # Ctrl+wheel: zoom about the cursor, no sigma change
        window.on_key(glfw.KEY_LEFT_CONTROL, 0, glfw.RELEASE, glfw.MOD_CONTROL)
        zoom = ZOOM_STEP**3
        assert window.app.model.view.zoom == pytest.approx(zoom)
        assert ed.controls == CONTROLS
        assert window.app.image_to_window(c.x, c.y) == pytest.approx(at, abs=1.0)
        window.frame()
        assert window.app.letterbox.width == round(2 * W * zoom)  # larger than the canvas
        ux, uy = _units(window)
        assert (ux, uy) == pytest.approx((1 / (2 * zoom), 1 / (2 * zoom)), rel=1e-2)

        # the red point moves by the dragged amount in image pixels at this zoom
        drag(window, window.app.image_to_window(c.x, c.y), (14.0, -9.0))
        moved = ed.controls[0]
        assert (moved.x, moved.y) == pytest.approx((c.x + 14.0 * ux, c.y - 9.0 * uy))
        assert ed.controls[1] == CONTROLS[1]
        # the green point still turns it
        tip = window.app.image_to_window(*_handle(window, moved))
        above = window.app.image_to_window(moved.x, moved.y - 8)
        drag(window, tip, (above[0] - tip[0], above[1] - tip[1]))
        assert ed.controls[0].theta == pytest.approx(90.0, abs=1e-6)
        moved = ed.controls[0]
        # a miss at this zoom: a press 12 window units off (6 image px at 1x would hit)
        spot = window.app.image_to_window(moved.x, moved.y)
        window.on_cursor_pos(spot[0] - 12, spot[1] + 12)
        window.on_mouse_button(glfw.MOUSE_BUTTON_LEFT, glfw.PRESS, 0)
        assert ed.drag is None
        window.on_mouse_button(glfw.MOUSE_BUTTON_LEFT, glfw.RELEASE, 0)

        # middle drag pans: the image follows the cursor
        before = window.app.image_to_window(moved.x, moved.y)
        window.on_cursor_pos(100, 100)
        window.on_mouse_button(glfw.MOUSE_BUTTON_MIDDLE, glfw.PRESS, 0)
        window.on_cursor_pos(115, 90)
        window.on_cursor_pos(130, 80)
        window.on_mouse_button(glfw.MOUSE_BUTTON_MIDDLE, glfw.RELEASE, 0)
        window.on_cursor_pos(160, 60)  # released: no more panning
        after = window.app.image_to_window(moved.x, moved.y)
        assert (after[0] - before[0], after[1] - before[1]) == pytest.approx((30, -20), abs=1)
        assert ed.controls[0] == moved  # panning moves no vector
        # and the vectors are still grabbed where they are drawn
        drag(window, after, (4.0, 4.0))
        assert (ed.controls[0].x, ed.controls[0].y) == pytest.approx(
            (moved.x + 4 * ux, moved.y + 4 * uy)
        )

        # the canvas shows the pipeline's frame magnified where the mapping says
        key(window, "O")  # no overlay over the face
        window.frame()
        assert_matches_reference(window, ed.controls)  # zoom does not touch the render
        frame = window.pipeline.read().astype(int)
        shot = window.capture_window().astype(int)
        box = window.app.letterbox
        right = int(window.app.canvas_right())
        errors = []
        for fy in range(5, 2 * H - 5, 17):
            for fx in range(5, right - 5, 19):
                ix, iy = box.to_image(fx + 0.5, fy + 0.5)
                if 1 <= ix < W - 1 and 1 <= iy < H - 1:
                    errors.append(np.abs(shot[fy, fx] - _bilinear(frame, ix, iy)).max())
        assert len(errors) > 50
        # the texture's bilinear filter, up to its 8-bit weights and rounding
        assert max(errors) <= 2

        # + and - zoom about the canvas centre, 0 shows the whole image again
        key(window, "EQUAL")
        assert window.app.model.view.zoom == pytest.approx(zoom * ZOOM_STEP)
        key(window, "MINUS")
        key(window, "MINUS")
        assert window.app.model.view.zoom == pytest.approx(zoom / ZOOM_STEP)
        key(window, "0")
        window.frame()
        box = window.app.letterbox
        assert (box.width, box.height, box.x, box.y) == (2 * W, 2 * H, 0, 0)


@pytest.mark.window
def test_f_frames_the_face_and_its_vectors_stay_grabbable(display, tmp_path):
    from elasticgl.apps.preview.window import Window
    from elasticgl.face.landmarks import sample_landmarks
    from elasticgl.resources import data_dir

    image_path = data_dir() / "hopper.jpg"
    with Window(
        read_image(image_path),
        image_path=image_path,
        preset="happy",
        size=(700, 400),
        visible=False,
        vsync=False,
        output_dir=tmp_path,
    ) as window:
        window.frame()
        key(window, "F")
        window.frame()
        assert window.app.model.view.zoom > 1.5
        points = np.array([window.app.image_to_window(x, y) for x, y in sample_landmarks("hopper")])
        right = window.app.canvas_right()
        assert points.min() > 0 and points[:, 0].max() < right
        assert points[:, 1].max() < window.app.window_size[1]
        span = points.max(axis=0) - points.min(axis=0)
        assert max(span[0] / right, span[1] / window.app.window_size[1]) > 0.6  # it fills the view
        c = window.app.model.editor.controls[0]
        ux, uy = _units(window)
        drag(window, window.app.image_to_window(c.x, c.y), (6.0, -4.0))
        moved = window.app.model.editor.controls[0]
        assert (moved.x, moved.y) == pytest.approx((c.x + 6 * ux, c.y - 4 * uy))


@pytest.mark.parametrize(
    "inner", [None, (51, 0, 922, 1024), (0, 0, 200, 100), (10, 20, 30, 40), (0, 5, 200, 90)]
)
def test_the_clear_strips_cover_what_the_image_does_not(inner):
    """The window clears only around the image it then presents (opaque): the strips and
    the image tile the framebuffer, without overlap."""
    from elasticgl.apps.preview.window import _around

    width, height = (1384, 1024) if inner == (51, 0, 922, 1024) else (200, 100)
    cover = np.zeros((height, width), int)
    rects = _around(inner, width, height) + ([] if inner is None else [inner])
    for x, y, w, h in rects:
        assert w > 0 and h > 0
        cover[y : y + h, x : x + w] += 1
    assert np.all(cover == 1)

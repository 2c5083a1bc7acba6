"""Benchmark of the preview window: median frame time while idle, dragging and playing.

    python bench/preview.py [--size 512] [--frames 60] [--scene] [--image PATH] [--passes]

Drives :class:`elasticgl.apps.preview.window.Window` (real glfw, vsync off) with
synthetic events, the way a user would: a canvas of SIZE x SIZE window units beside the
panel, showing the bundled portrait cropped to SIZE x SIZE with the happy preset
(``--scene``: the bundled smile scene, which has no detail section). ``--image PATH``
shows that photo whole instead (fitted to the canvas), with the happy preset on its
landmarks (bundled, or detected: needs ``elasticgl[landmarks]``). Without a display it
re-runs itself under ``xvfb-run -a``.

Scenarios, each after a warm-up, median over ``--frames`` frames of the wall time of one
``Window.frame()`` (events, panel, overlay, the pipeline when something changed, present,
swap):
  - idle      nothing changes: no pipeline work, only the panel and present
  - drag      a mouth-corner vector dragged every frame: warp re-rendered every frame
              (the detail pass waits until the drag ends: "draft while moving")
  - play      the neutral -> expression animation: warp every frame (draft)
  - play+detail  the same with the detail pass every frame (draft off)
``--passes`` then runs them again with every pass bracketed by glFinish (the warp's field
grid and the mouth's side-field grid, its one-sided and two-sided (mouth) tiles, the
detail, the creases and their CPU tile choice, the panel's CPU side, the present, the
ImGui draw and the swap) and prints the
median ms per frame of each: where a frame's time goes. Bracketed frames are slower (the
passes no longer overlap), so read the split, not the sum, against the fps above.
The crease layer (docs/method.md E7) is drawn in every scenario at ``--creases S``
(default 1, as the window's; 0: without it). Beside the wall time, ``CPU ms`` is the median
CPU time of this process per frame (every thread: llvmpipe renders on the CPU), steadier
than the wall time when other programs share the cores; the X server's share of a swap is
not in it.
The target on the 2-core llvmpipe machine is >= 15 fps for drag and play at 512 px; on a
~900x1100 portrait (``--image``, ``--size 1024``) >= 30 fps for drag and play and >= 25 fps
for play+detail.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import subprocess
import sys
import time


def _reexec_under_xvfb() -> None:
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return
    if os.environ.get("_ELASTICGL_BENCH_XVFB") or shutil.which("xvfb-run") is None:
        sys.exit("bench/preview.py needs a display: run it under xvfb-run -a")
    env = dict(os.environ, _ELASTICGL_BENCH_XVFB="1")
    cmd = ["xvfb-run", "-a", "-s", "-screen 0 1920x1080x24", sys.executable, *sys.argv]
    sys.exit(subprocess.call(cmd, env=env))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=512, help="canvas and image side (px)")
    parser.add_argument("--frames", type=int, default=60, help="frames per scenario")
    parser.add_argument("--scene", action="store_true", help="the bundled smile scene")
    parser.add_argument("--image", help="a photo to show whole (default: the bundled portrait)")
    parser.add_argument(
        "--creases", type=float, default=1.0, help="crease strength (0: no crease layer)"
    )
    parser.add_argument(
        "--passes",
        action="store_true",
        help="then run the scenarios again with each pass bracketed by glFinish and print "
        "where a frame's time goes (slower frames: the passes no longer overlap)",
    )
    args = parser.parse_args()
    if args.image and args.scene:
        parser.error("--scene is the bundled portrait's: give --image or --scene")
    _reexec_under_xvfb()

    from elasticgl.apps.preview.window import PANEL_WIDTH, Window
    from elasticgl.face.landmarks import landmarks_for_image, sample_landmarks
    from elasticgl.gpu.gl import renderer_string
    from elasticgl.io.images import read_image
    from elasticgl.resources import data_dir

    side = args.size
    if args.image:
        image = read_image(args.image)
        landmarks = landmarks_for_image(args.image, image)
    else:
        image = read_image(data_dir() / "hopper.jpg")  # 512x600
        landmarks = sample_landmarks("hopper")
    if not args.image and side <= min(image.shape[:2]):
        top = (image.shape[0] - side) // 2 - 20  # keep the whole face
        left = (image.shape[1] - side) // 2
        image = image[top : top + side, left : left + side].copy()
        landmarks = landmarks - (left, top)
    options = {"scene": data_dir() / "hopper_smile.toml"} if args.scene else {"preset": "happy"}
    window = Window(
        image,
        image_path=args.image,
        landmarks=landmarks,
        size=(side + PANEL_WIDTH, side),
        visible=True,
        vsync=False,
        creases=args.creases,
        **options,
    )
    try:
        print(f"GL: {renderer_string(window.ctx)}")
        h, w = image.shape[:2]
        print(
            f"image {w}x{h}, {len(window.app.model.editor.controls)} vectors "
            f"({'scene' if args.scene else 'happy preset'}), detail "
            f"{'yes' if window.app.model.detail is not None else 'no'}, creases "
            f"{args.creases:g}; window "
            f"{window.app.window_size[0]}x{window.app.window_size[1]}, letterbox "
            f"{window.app.letterbox.width}x{window.app.letterbox.height}"
        )

        def measure(step) -> list[tuple[float, float]]:  # type: ignore[no-untyped-def]
            for k in range(8):
                step(k)
                window.frame()
            times = []
            for k in range(args.frames):
                step(k)
                t0, c0 = time.perf_counter(), time.process_time()
                window.frame()
                times.append(
                    (1000.0 * (time.perf_counter() - t0), 1000.0 * (time.process_time() - c0))
                )
            return times

        results = run_scenarios(window, measure)
        print(f"{'scenario':>12} {'median ms':>10} {'fps':>6} {'p90 ms':>8} {'CPU ms':>7}")
        for name, pairs in results.items():
            times = [wall for wall, _ in pairs]
            med = statistics.median(times)
            p90 = sorted(times)[int(0.9 * (len(times) - 1))]
            cpu = statistics.median(cpu for _, cpu in pairs)
            print(f"{name:>12} {med:10.1f} {1000.0 / med:6.1f} {p90:8.1f} {cpu:7.1f}")
        if args.passes:
            print_passes(window, args.frames)
    finally:
        window.close()
    return 0


def run_scenarios(window, measure) -> dict[str, list]:  # type: ignore[no-untyped-def]
    """idle, drag, play and play+detail (see the module docstring): ``measure(step)`` of each."""
    import glfw

    results = {"idle": measure(lambda k: None)}
    c = window.app.model.editor.controls[0]
    x0, y0 = window.app.image_to_window(c.x, c.y)
    window.on_cursor_pos(x0, y0)
    window.on_mouse_button(glfw.MOUSE_BUTTON_LEFT, glfw.PRESS, 0)
    assert window.app.model.editor.drag is not None, "the bench could not grab a vector"
    results["drag"] = measure(
        lambda k: window.on_cursor_pos(x0 + 6 * math.sin(k / 3), y0 + 4 * math.cos(k / 3))
    )
    window.on_mouse_button(glfw.MOUSE_BUTTON_LEFT, glfw.RELEASE, 0)
    window.frame()

    def ramp(k: int) -> None:  # a new weight every frame, on the way up (0 .. 2 s)
        window.app.model.play_time = 0.05 + (k % 48) * 0.04

    window.app.model.play()
    results["play"] = measure(ramp)
    if window.app.model.detail is not None:
        window.app.model.draft_while_moving = False
        results["play+detail"] = measure(ramp)
    window.app.model.play(False)
    window.app.model.draft_while_moving = True
    window.frame()
    renders = window.app.renders
    for _ in range(5):
        window.frame()
    assert window.app.renders == renders, "a frame with no change must not render"
    return results


def print_passes(window, frames: int) -> None:  # type: ignore[no-untyped-def]
    """The scenarios again with each pass bracketed by glFinish: the median ms per frame
    of each pass, and of the whole (slower) frame."""
    import glfw

    ctx = window.ctx
    spent: dict[str, float] = {}

    def timed(label, fn):  # type: ignore[no-untyped-def]
        def run(*args, **kwargs):  # type: ignore[no-untyped-def]
            ctx.finish()
            start = time.perf_counter()
            out = fn(*args, **kwargs)
            ctx.finish()
            spent[label] = spent.get(label, 0.0) + 1000.0 * (time.perf_counter() - start)
            return out

        return run

    pipe = window.pipeline
    warp = pipe.warp_pass
    draw_rects = warp._draw_rects

    def rects(vao, first, count, size):  # type: ignore[no-untyped-def]
        moving, mouth, _ = warp._rect_counts
        # the two-sided tiles are drawn by class: general, upper sheet alone, lower alone
        two_sided = mouth > 0 and moving <= first < moving + mouth
        label = "warp: two-sided (mouth) tiles" if two_sided else "warp: one-sided tiles"
        return timed(label, draw_rects)(vao, first, count, size)

    patches = [
        (warp, "_evaluate_field", timed("warp: field grid", warp._evaluate_field)),
        (warp, "_ensure_sheets", timed("warp: mouth side-field grid", warp._ensure_sheets)),
        (warp, "_draw_rects", rects),
        (window, "_gui", timed("panel (CPU)", window._gui)),
        (window.present, "render", timed("present", window.present.render)),
        (window.gui, "render", timed("ImGui draw", window.gui.render)),
        (glfw, "swap_buffers", timed("swap", glfw.swap_buffers)),
    ]
    for detail in (pipe.detail_pass, getattr(pipe, "ratio_pass", None)):
        if detail is not None:
            patches.append((detail, "render", timed("detail", detail.render)))
    if pipe.crease_pass is not None:
        crease = pipe.crease_pass
        patches.append((crease, "render", timed("creases (tiles included)", crease.render)))
        patches.append(
            (crease, "_ensure_tiles", timed("creases: tiles (CPU)", crease._ensure_tiles))
        )
    saved = [(obj, name, getattr(obj, name)) for obj, name, _ in patches]

    def measure(step):  # type: ignore[no-untyped-def]
        for k in range(4):
            step(k)
            window.frame()
        out = []
        for k in range(frames):
            step(k)
            spent.clear()
            start = time.perf_counter()
            window.frame()
            out.append(dict(spent, frame=1000.0 * (time.perf_counter() - start)))
        return out

    try:
        for obj, name, fn in patches:
            setattr(obj, name, fn)
        results = run_scenarios(window, measure)
    finally:
        for obj, name, fn in saved:
            setattr(obj, name, fn)
    seen = {k for rows in results.values() for r in rows for k in r} - {"frame"}
    labels = ["frame", *sorted(seen)]
    print("each pass bracketed by glFinish: median ms per frame")
    print(f"{'':>30}" + "".join(f"{name:>12}" for name in results))
    for label in labels:
        cells = [statistics.median(r.get(label, 0.0) for r in rows) for rows in results.values()]
        print(f"{label:>30}" + "".join(f"{v:12.2f}" for v in cells))


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark of the warp: GPU (render, readback) against the copy floor and a CPU baseline.

    python bench/warp.py [--sizes 512x512,1024x1024,1920x1080] [--vectors 8,32,128]
                         [--repeats 15] [--image PHOTO] [--quick]

For each size and vector count it prints the median ms per frame of
  - render    Renderer's warp pass with its defaults (auto field grid, damped Newton to
              1e-3 px), a new field each frame (as when the vectors move), glFinish
              included, no readback
  - readback  reading the RGBA8 result back to NumPy
  - exact     the per-pixel force-sum path (field_step="exact"), render only
  - copy      a plain textured copy pass of the same size: the memory floor
  - field     the field pass's share of render: render less the same frame with the
              field kept from the frame before (the per-pixel pass alone)
  - 1-fetch   the per-pixel pass as a first-order map (iterations=0, the field kept): one
              fetch of the field and one sample of the image per pixel, what a pass that
              reads an inverse map stored on the grid costs at least
  - floor/c   (field + 1-fetch) / copy: the least a warp that inverts on the grid could
              take here relative to the copy, before its own node solve
  - moving    the share of 32-px tiles the Newton solve ran on (the rest are a copy)
  - numpy+cv2 the baseline a user would write: NumPy field summed by a loop over
              vectors, first-order backward map x - d(x), cv2.remap (bilinear)
and the ratios render / copy and numpy+cv2 / (render + readback). The scene is random
face-scale vectors spread over the middle of the image (sigma 2-8 % of the short side,
reach 5 sigma): most tiles move, the worst case for the tiles.

Then the realistic case, a portrait (``--image``, default the bundled sample hopper.jpg with
its landmark file) with the bundled happy preset (landmarks detected for any other photo,
which needs the ``elasticgl[landmarks]`` extra; skipped with a note otherwise): warp
alone, warp + detail, the detail pass alone, warp + detail + creases, the crease pass alone
(docs/method.md E7) reading the warp's field textures and, beside it, evaluating the force
sum per pixel from the Controls block instead (``creases/exact``), and the copy round trip
of the same image (upload, copy pass, readback) with the warp's and warp + detail's round trips
(upload, render, readback) beside it, as ratios. Beside the warp and the crease pass, their
NumPy baselines in the same run: the numpy+cv2 warp above, and the crease layer's NumPy
reference (``elasticgl.core.creases.crease_layer``) on the same warped frame, with
NumPy / GPU.

Last, the mouth layer (docs/mouth.md) on the same portrait: happy's and surprise's closed
variant (the one-sided warp) against their two-sided render (``+mouth``), a new field each
frame, the layer's own cost (the difference), the share of the image its two-sided tiles
cover, the interior's preparation on the CPU (once per image and source), and the NumPy
baseline: both sheets' inverse (``elasticgl.core.mouth.sheet``, the damped Newton solve of
``elasticgl.core.reference.newton_inverse``) at the pixels of the two-sided tiles, with
NumPy / layer. The NumPy baselines take seconds: the layers' are timed once, the numpy+cv2
warp of the portrait up to three times.

Columns run interleaved, frame by frame, so drift on this noisy machine hits them alike;
medians over --repeats after warm-up. Trust the same-run ratios over absolute numbers.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import elasticgl
from elasticgl import ControlVector
from elasticgl.gpu.passes import CopyPass
from elasticgl.core.controls import resolve_field_step
from elasticgl.resources import data_dir
import timing
from timing import median_ms

#: The default photo of the portrait row: the bundled sample (its landmarks ship beside it).
PORTRAIT = data_dir() / "hopper.jpg"


def frame_steps(pipe, copy) -> dict[str, Callable[[], None]]:  # type: ignore[no-untyped-def]
    """The timed frames of one pipeline, each waited for: the copy floor, the warp, the warp
    plus detail and the detail alone. The warp re-evaluates its field every frame (as when
    the vectors move: the worst case)."""
    ctx = pipe.ctx

    def run(*, new_field: bool = True, **options: object) -> Callable[[], None]:
        def step() -> None:
            if new_field and options.get("warp", True):
                pipe.warp_pass._grid_controls = None
            pipe.render(**options)
            ctx.finish()

        return step

    def copy_frame() -> None:
        copy.render(pipe.source, pipe.output_fbo)
        ctx.finish()

    return {
        "copy": copy_frame,
        "warp": run(detail=False),
        "warp+detail": run(detail=True),
        "detail": run(warp=False, detail=True),
        "exact": run(field_step="exact", detail=False),
        # the field kept from the frame before: the per-pixel pass alone (Newton + sample),
        # and its first-order map (one fetch of the field, one sample of the image): the
        # least any per-pixel pass that reads a map off the grid can cost
        "per-pixel": run(new_field=False, detail=False),
        "one-fetch": run(new_field=False, detail=False, iterations=0),
    }


def crease_steps(pipe, shading) -> dict[str, Callable[[], None]]:  # type: ignore[no-untyped-def]
    """The crease pass's frames (a crease map must be set): the whole frame with creases,
    and the pass alone on the last warped frame, reading the field textures (as the
    pipeline does) or summing the force per pixel."""
    ctx = pipe.ctx

    def full() -> None:
        pipe.warp_pass._grid_controls = None
        pipe.render(detail=True, creases=shading)
        ctx.finish()

    def alone(field_step: float | None) -> Callable[[], None]:
        def step() -> None:
            pipe.crease_pass.render(pipe._creased, pipe.output_fbo, shading, field_step=field_step)
            ctx.finish()

        return step

    grid = pipe.warp_pass.grid
    return {
        "warp+detail+creases": full,
        "creases": alone(grid.step if grid is not None else 2.0),
        "creases/exact": alone(None),
    }


def interleaved_ms(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Median ms of each function, run in turn ``repeats`` times after two warm-ups."""
    for fn in fns.values():
        fn()
        fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for key, fn in fns.items():
            start = timing.CLOCK()
            fn()
            times[key].append((timing.CLOCK() - start) * 1000)
    return {k: statistics.median(v) for k, v in times.items()}


def scene(rng: np.random.Generator, count: int, width: int, height: int) -> list[ControlVector]:
    """Random face-scale vectors: sigma 2-8% of the short side, d0 up to sigma/2."""
    short = min(width, height)
    out = []
    for _ in range(count):
        sigma = rng.uniform(0.02, 0.08) * short
        out.append(
            ControlVector(
                rng.uniform(0.2, 0.8) * width,
                rng.uniform(0.2, 0.8) * height,
                sigma,
                rng.uniform(0.1, 0.5) * sigma,
                angle=rng.uniform(0, 360),
            )
        )
    return out


def numpy_cv2_baseline(image: np.ndarray, controls: list[ControlVector]) -> np.ndarray:
    import cv2

    height, width = image.shape[:2]
    xs, ys = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
    dx = np.zeros_like(xs)
    dy = np.zeros_like(ys)
    for c in controls:
        ux, uy = c.direction
        g = np.exp(-((xs + 0.5 - c.x) ** 2 + (ys + 0.5 - c.y) ** 2) / (2 * c.sigma**2))
        dx += c.d0 * g * ux
        dy += c.d0 * g * uy
    return cv2.remap(image, xs - dx, ys - dy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def moving_share(pipe: object) -> float:
    """The share of tiles the last warp ran Newton on (1.0 before the tiles existed)."""
    moving = getattr(pipe.warp_pass, "moving", None)  # type: ignore[attr-defined]
    return 1.0 if moving is None else float(moving.mean())


def synthetic_table(renderer, sizes, counts, repeats, rng, with_baseline=True) -> None:
    """The random-vector table (see the module docstring)."""
    ctx = renderer.ctx
    pipe = renderer.pipeline
    copy = CopyPass(ctx)
    print(
        f"{'size':>10} {'N':>4} {'step':>5} {'render':>8} {'readback':>8} {'exact':>8} "
        f"{'copy':>7} {'r/copy':>6} {'field':>7} {'1-fetch':>7} {'floor/c':>7} {'moving':>6} "
        f"{'numpy+cv2':>10} {'speedup':>7}  (median ms per frame)"
    )
    for width, height in sizes:
        image = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        pipe.set_image(image)
        for count in counts:
            controls = scene(rng, count, width, height)
            pipe.set_controls(controls)
            step = resolve_field_step("auto", controls)

            steps = frame_steps(pipe, copy)
            med = interleaved_ms(
                {
                    "render": steps["warp"],
                    "copy": steps["copy"],
                    "per-pixel": steps["per-pixel"],
                    "one-fetch": steps["one-fetch"],
                },
                repeats,
            )
            t_render, t_copy = med["render"], med["copy"]
            # a new field each frame, then one fetch per pixel: the floor of inverting on
            # the grid (its node solve not even counted)
            floor = (t_render - med["per-pixel"]) + med["one-fetch"]
            share = moving_share(pipe)
            t_read = median_ms(pipe.read, repeats)
            t_exact = median_ms(steps["exact"], max(3, repeats // 3))
            base = "-"
            speedup = "-"
            if with_baseline:
                t_base = median_ms(
                    lambda image=image, controls=controls: numpy_cv2_baseline(image, controls),
                    max(3, repeats // 3),
                    1,
                )
                base = f"{t_base:.2f}"
                speedup = f"{t_base / (t_render + t_read):.2f}x"
            print(
                f"{width:>5}x{height:<4} {count:>4} {step:5.2f} {t_render:8.2f} "
                f"{t_read:8.2f} {t_exact:8.2f} {t_copy:7.2f} {t_render / t_copy:5.2f}x "
                f"{t_render - med['per-pixel']:7.2f} {med['one-fetch']:7.2f} "
                f"{floor / t_copy:6.2f}x {share:6.2f} {base:>10} {speedup:>7}"
            )
    copy.release()


def portrait_table(renderer, photo: Path, repeats: int, detail_levels: int | None = None) -> None:
    """The happy preset on a portrait: warp, warp + detail, against the copy round trip."""
    from elasticgl import load_preset
    from elasticgl.face.creases import crease_map, crease_shading
    from elasticgl.face.landmarks import landmarks_for_image
    from elasticgl.io.images import read_image

    image = read_image(photo)
    try:
        points = landmarks_for_image(photo, image)
    except Exception as exc:  # no detector: the extra is missing
        print(f"portrait: skipped ({exc})")
        return
    placed = load_preset("happy").place(points, image_path=photo)
    detail = placed.detail
    if detail is not None and detail_levels is not None:
        from dataclasses import replace

        detail = replace(detail, levels=detail_levels, first_level=0)
    ctx = renderer.ctx
    pipe = renderer.pipeline
    copy = CopyPass(ctx)
    height, width = image.shape[:2]
    if detail is None:
        pipe.render_frame(image, placed.controls)
    else:
        pipe.render_frame(
            image, placed.controls, detail=detail.prepared(image), detail_strength=detail.strength
        )
    ctx.finish()
    shading = crease_shading(image, points)
    pipe.set_creases(crease_map(points, image.shape[:2], image=image))
    pipe.render(detail=True, creases=shading)
    ctx.finish()

    steps = frame_steps(pipe, copy) | crease_steps(pipe, shading)
    other = image.copy()
    other[-1, -1] ^= 1  # a changed image: set_image uploads it (change test included)
    pair = [image, other]

    def upload() -> None:
        pair.reverse()
        pipe.set_image(pair[0])
        ctx.finish()

    med = interleaved_ms(
        {
            "copy": steps["copy"],
            "warp": steps["warp"],
            "warp+detail": steps["warp+detail"],
            "detail": steps["detail"],
            "warp+detail+creases": steps["warp+detail+creases"],
            "creases": steps["creases"],
            "creases/exact": steps["creases/exact"],
            "upload": upload,
            "readback": pipe.read,
        },
        repeats,
    )
    share = moving_share(pipe)
    trip = med["upload"] + med["copy"] + med["readback"]
    levels = detail.levels if detail is not None else 0
    # the NumPy baselines of the same frame (seconds each, so timed once to three times): the warp a
    # user would write (numpy_cv2_baseline) and the crease layer's NumPy reference on the
    # warped frame (elasticgl.core.creases.crease_layer)
    from elasticgl.core.creases import crease_layer

    assert pipe._creased is not None  # the frame the crease pass shades
    warped = np.frombuffer(pipe._creased.read(), np.uint8).reshape(height, width, 4)
    warped = warped.astype(np.float64)
    crease_data = crease_map(points, image.shape[:2], image=image)
    slow = max(1, min(3, repeats // 5))
    numpy_ms = {
        "warp": median_ms(lambda: numpy_cv2_baseline(image, list(placed.controls)), slow, 1),
        "creases": median_ms(
            lambda: crease_layer(warped, placed.controls, crease_data, shading), 1, 0
        ),
    }
    print(
        f"portrait {photo.name} {width}x{height}, happy preset: {len(placed.controls)} vectors, "
        f"detail {levels} levels; warp Newton on {share:.0%} of the tiles"
    )
    print(
        f"{'':>12} {'ms':>8} {'/copy':>7} {'round trip ms':>14} {'/copy trip':>10}"
        f" {'NumPy ms':>9} {'NumPy/GPU':>9}"
        "  (round trip = upload + pass + readback; NumPy: warp = numpy+cv2, creases ="
        " core.creases.crease_layer)"
    )
    rows = [
        ("copy", med["copy"]),
        ("warp", med["warp"]),
        ("warp+detail", med["warp+detail"]),
        ("detail", med["detail"]),
        ("warp+detail+creases", med["warp+detail+creases"]),
        ("creases", med["creases"]),
        ("creases/exact", med["creases/exact"]),
    ]
    for name, ms in rows:
        round_trip = med["upload"] + ms + med["readback"]
        base = numpy_ms.get(name)
        versus = "" if base is None else f" {base:9.1f} {base / ms:8.1f}x"
        print(
            f"{name:>19} {ms:8.2f} {ms / med['copy']:6.2f}x {round_trip:14.2f} "
            f"{round_trip / trip:9.2f}x{versus}"
        )
    print(f"{'upload':>12} {med['upload']:8.2f}   {'readback':>10} {med['readback']:6.2f}")
    pipe.set_creases(None)
    pipe.set_image(image)
    copy.release()


def mouth_table(renderer, photo: Path, repeats: int) -> None:  # type: ignore[no-untyped-def]
    """The cost of the mouth layer (docs/mouth.md) beside the warp's, on a portrait: each
    opening preset's closed variant (the one-sided warp) against its two-sided render, a
    new field every frame, and the interior's preparation (CPU, once per image)."""
    from elasticgl import load_preset
    from elasticgl.core import mouth as face_mouth_core
    from elasticgl.core import reference
    from elasticgl.core.controls import DEFAULT_NEWTON_STEPS
    from elasticgl.core.mouth import mouth_tiles
    from elasticgl.face import mouth as face_mouth
    from elasticgl.face.landmarks import landmarks_for_image
    from elasticgl.io.images import read_image

    image = read_image(photo)
    try:
        points = landmarks_for_image(photo, image)
    except Exception as exc:  # no detector: the extra is missing
        print(f"mouth: skipped ({exc})")
        return
    pipe = renderer.pipeline
    ctx = renderer.ctx
    height, width = image.shape[:2]
    print(f"mouth layer on {photo.name} {width}x{height} (warp: closed variant; +mouth: two-sided)")
    print(
        f"{'preset':>10} {'warp ms':>8} {'+mouth ms':>10} {'layer ms':>9} {'x warp':>7}"
        f" {'mouth tiles':>12} {'interior ms':>12} {'NumPy ms':>9} {'NumPy/layer':>11}"
        "  (NumPy: both sheets' inverse, core.mouth.sheet, on the two-sided tiles' pixels)"
    )
    for name in ("happy", "surprise"):
        preset = load_preset(name)
        closed = preset.place(points, use_detail=False)
        opened = preset.place(points, use_detail=False, mouth=True)
        both, layer = face_mouth.mouth_geometry(points, opened.controls, opened.sides, opened.jaw)
        assert layer is not None and layer.source is not None
        start = timing.CLOCK()
        interior = layer.source.prepare(image)
        prep = 1000.0 * (timing.CLOCK() - start)
        layer = layer.with_interior(interior)

        def frame(controls, mouth):  # type: ignore[no-untyped-def]
            def step() -> None:
                pipe.set_controls(controls, mouth)
                pipe.warp_pass._grid_controls = None  # a new field every frame
                pipe.render(detail=False)
                ctx.finish()

            return step

        pipe.set_image(image)
        med = interleaved_ms(
            {"warp": frame(closed.controls, None), "mouth": frame(both, layer)}, repeats
        )
        mask = pipe.warp_pass.moving
        tiles = mouth_tiles(layer, width, height, margin=2.0, tile=pipe.warp_pass.tile)
        share = float(tiles.mean()) if mask is not None else 0.0
        extra = med["mouth"] - med["warp"]
        pixels = _tile_pixels(tiles, width, height, pipe.warp_pass.tile)

        def sheets(pixels=pixels, both=both, layer=layer) -> None:  # type: ignore[no-untyped-def]
            for side in ("upper", "lower"):
                reference.newton_inverse(
                    pixels,
                    lambda y, side=side: face_mouth_core.sheet(y, both, layer, side),
                    iterations=DEFAULT_NEWTON_STEPS,
                )

        numpy = median_ms(sheets, 1, 0)
        print(
            f"{name:>10} {med['warp']:8.2f} {med['mouth']:10.2f} {extra:9.2f} "
            f"{med['mouth'] / med['warp']:6.2f}x {share:11.0%} {prep:12.1f} {numpy:9.1f}"
            f" {numpy / max(extra, 1e-3):10.1f}x"
        )


def _tile_pixels(tiles: np.ndarray, width: int, height: int, tile: int) -> np.ndarray:
    """float64 (N, 2): the centres of the pixels of the True ``tile``-pixel tiles."""
    from elasticgl.core.grid import pixel_centres

    mask = np.repeat(np.repeat(tiles, tile, axis=0), tile, axis=1)[:height, :width]
    centres: np.ndarray = pixel_centres((height, width))[mask]
    return centres


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="512x512,1024x1024,1920x1080")
    parser.add_argument("--vectors", default="8,32,128")
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument(
        "--image",
        "--portrait",
        dest="image",
        type=Path,
        default=PORTRAIT,
        help="the photo of the portrait row (default: the bundled sample)",
    )
    parser.add_argument("--quick", action="store_true", help="sizes 512,1024; vectors 32")
    parser.add_argument(
        "--cpu-time",
        action="store_true",
        help="time CPU seconds of the process (all threads) instead of wall time: steadier "
        "on a shared machine, and the same thing on llvmpipe, which renders on the CPU",
    )
    args = parser.parse_args()
    if args.cpu_time:
        timing.CLOCK = time.process_time
    if args.quick:
        args.sizes, args.vectors, args.repeats = "512x512,1024x1024", "32", 7
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    counts = [int(v) for v in args.vectors.split(",")]
    rng = np.random.default_rng(7)

    with elasticgl.Renderer() as renderer, renderer.current():  # ctx is used directly
        print(f"GL: {renderer.gl_renderer}; clock: {timing.CLOCK.__name__}")
        synthetic_table(renderer, sizes, counts, args.repeats, rng)
        if args.image.exists():
            portrait_table(renderer, args.image, args.repeats)
            mouth_table(renderer, args.image, args.repeats)
        else:
            print(f"portrait: skipped ({args.image} not found)")


if __name__ == "__main__":
    main()

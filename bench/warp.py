"""Benchmark of the warp: GPU (render, readback) against CPU baselines, same run.

    python bench/warp.py [--sizes 512x512,1024x1024,1920x1080] [--vectors 8,32,128]
                         [--repeats 15] [--quick]

For each size and vector count it prints the median ms per frame of
  - gpu render    Renderer's warp pass with its defaults (coarse field + 3 Newton steps),
                  glFinish included, no readback
  - gpu readback  reading the RGBA8 result back to NumPy
  - gpu exact     the per-pixel force-sum path (field_step="exact"), render only
  - copy          a plain textured copy pass (the memory floor), render only
  - numpy+cv2     the baseline a user would write: NumPy field summed by a loop over
                  vectors, first-order backward map x - d(x), cv2.remap (bilinear)
and the ratio baseline / (gpu render + readback). Medians over --repeats after warm-up;
this machine is noisy, so trust ratios over absolute numbers.
"""

from __future__ import annotations

import argparse

import numpy as np

import elasticgl
from elasticgl import ControlVector
from elasticgl.gpu.passes import CopyPass
from elasticgl.core.controls import resolve_field_step
from timing import median_ms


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="512x512,1024x1024,1920x1080")
    parser.add_argument("--vectors", default="8,32,128")
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--quick", action="store_true", help="sizes 512,1024; vectors 32")
    args = parser.parse_args()
    if args.quick:
        args.sizes, args.vectors, args.repeats = "512x512,1024x1024", "32", 7
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    counts = [int(v) for v in args.vectors.split(",")]
    rng = np.random.default_rng(7)

    with elasticgl.Renderer() as renderer, renderer.current():  # ctx is used directly
        ctx = renderer.ctx
        pipe = renderer.pipeline
        copy = CopyPass(ctx)
        print(f"GL: {renderer.gl_renderer}")
        print(
            f"{'size':>10} {'N':>4} {'step':>5} {'render':>8} {'readback':>8} {'exact':>8} "
            f"{'copy':>7} {'numpy+cv2':>10} {'ratio':>6}  (median ms per frame)"
        )
        for width, height in sizes:
            image = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
            pipe.set_image(image)
            for count in counts:
                controls = scene(rng, count, width, height)
                pipe.set_controls(controls)
                step = resolve_field_step("auto", controls)

                def render(field_step: object = "auto") -> None:
                    # a new field each frame, as when the vectors move (worst case)
                    pipe.warp_pass._grid_controls = None
                    pipe.render(field_step=field_step)  # type: ignore[arg-type]
                    ctx.finish()

                t_render = median_ms(render, args.repeats)
                t_read = median_ms(pipe.read, args.repeats)
                t_exact = median_ms(lambda: render("exact"), max(3, args.repeats // 3))

                def copy_frame() -> None:
                    copy.render(pipe.source, pipe.output_fbo)
                    ctx.finish()

                t_copy = median_ms(copy_frame, args.repeats)
                t_base = median_ms(
                    lambda image=image, controls=controls: numpy_cv2_baseline(image, controls),
                    max(3, args.repeats // 3),
                    1,
                )
                ratio = t_base / (t_render + t_read)
                print(
                    f"{width:>5}x{height:<4} {count:>4} {step:5.2f} {t_render:8.2f} "
                    f"{t_read:8.2f} {t_exact:8.2f} {t_copy:7.2f} {t_base:10.2f} {ratio:6.2f}x"
                )
        copy.release()


if __name__ == "__main__":
    main()

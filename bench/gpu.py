"""The bench/warp.py tables on a real GPU (any GL 4.3+ device), plus a 4K row with detail.

    python bench/gpu.py [--sizes 1024x1024,1920x1080,3840x2160] [--vectors 8,32,128]
                        [--repeats 15] [--portrait PHOTO] [--cpu-time]

Prints the device, then the same synthetic and portrait tables as bench/warp.py (copy pass
as the floor; the NumPy+cv2 baseline only at 512x512, where it is cheap enough), and one
row for 3840x2160 with 128 vectors: the warp, then the warp + a 3-level detail pass (a
random source and a disc mask covering a third of the short side), against the copy.
GPU timings include glFinish; on a discrete GPU they are dominated by launch and sync
overheads below about 1 ms, so compare ratios between rows of one run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import elasticgl
from elasticgl.gpu.passes import CopyPass

sys.path.insert(0, str(Path(__file__).parent))
import timing
from warp import PORTRAIT, frame_steps, interleaved_ms, portrait_table, scene, synthetic_table


def detail_row(renderer, repeats: int, rng: np.random.Generator) -> None:
    """3840x2160, 128 vectors: warp, warp + 3-level detail, copy."""
    width, height = 3840, 2160
    ctx = renderer.ctx
    pipe = renderer.pipeline
    image = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    source = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    ys, xs = np.mgrid[0:height, 0:width]
    radius = min(width, height) / 6
    mask = np.clip(1.0 - np.hypot(xs - width / 2, ys - height / 2) / radius, 0.0, 1.0)
    pipe.set_image(image)
    pipe.set_controls(scene(rng, 128, width, height))
    pipe.set_detail(source, mask.astype(np.float64), levels=3)
    copy = CopyPass(ctx)

    steps = frame_steps(pipe, copy)
    med = interleaved_ms({name: steps[name] for name in ("copy", "warp", "warp+detail")}, repeats)
    print(f"3840x2160, 128 vectors, 3-level detail (median ms; clock {timing.CLOCK.__name__}):")
    for name, ms in med.items():
        print(f"{name:>12} {ms:8.2f} {ms / med['copy']:6.2f}x copy")
    pipe.set_detail(None, None)
    copy.release()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="1024x1024,1920x1080,3840x2160")
    parser.add_argument("--vectors", default="8,32,128")
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--portrait", type=Path, default=PORTRAIT, help="default: %(default)s")
    parser.add_argument("--cpu-time", action="store_true", help="as in bench/warp.py")
    args = parser.parse_args()
    if args.cpu_time:
        timing.CLOCK = time.process_time
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    counts = [int(v) for v in args.vectors.split(",")]
    rng = np.random.default_rng(7)
    with elasticgl.Renderer() as renderer, renderer.current():
        version = renderer.ctx.version_code
        print(f"GL: {renderer.gl_renderer} (version code {version})")
        if version < 430:
            print("note: this device is below GL 4.3; the tables still run (elasticgl needs 3.3)")
        synthetic_table(renderer, [(512, 512)], [128], args.repeats, rng)
        synthetic_table(renderer, sizes, counts, args.repeats, rng, with_baseline=False)
        if args.portrait.exists():
            portrait_table(renderer, args.portrait, args.repeats)
        detail_row(renderer, max(3, args.repeats // 3), rng)


if __name__ == "__main__":
    main()

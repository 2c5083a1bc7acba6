"""Soak: many frames through one Renderer must not grow memory, GL objects, files or threads.

    python bench/soak.py [--frames 10000] [--every 500] [--size 160]

Renders ``--frames`` frames of the bundled sample (reduced to ``--size`` px wide) through one
:class:`~elasticgl.gpu.renderer.Renderer` with :meth:`~elasticgl.gpu.renderer.Renderer.render`:
the ``happy`` preset with its detail (a :class:`~elasticgl.face.detail.DetailSpec` from the
placed preset), its intensity, detail strength and every vector's position changing every
frame (so each frame uploads new controls and is fold-checked afresh). Every ``--every``
frames it samples the process's RSS (``/proc/self/statm``), the live GL objects (every
texture, buffer, framebuffer, renderbuffer, program and vertex array made, less those
released), the open files (``/proc/self/fd``) and the OS threads (``/proc/self/status``),
and prints them as a table. The first sample is taken after ``--every`` frames of warm-up;
every later one must be within 5 % of it (the exit status is 1 otherwise).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def threads() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("Threads:"):
                return int(line.split()[1])
    return -1


def open_files() -> int:
    return len(os.listdir("/proc/self/fd"))


class GLObjects:
    """Counts the GL objects a moderngl context makes and has not released."""

    KINDS = ("texture", "buffer", "framebuffer", "renderbuffer", "program", "vertex_array")

    def __init__(self) -> None:
        import moderngl

        self.made: list[object] = []
        for name in self.KINDS:
            original = getattr(moderngl.Context, name)

            def recording(ctx, *args, _original=original, **kwargs):
                obj = _original(ctx, *args, **kwargs)
                self.made.append(obj)
                return obj

            setattr(moderngl.Context, name, recording)

    def live(self) -> int:
        self.made = [o for o in self.made if type(o.mglo).__name__ != "InvalidObject"]
        return len(self.made)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=10_000)
    p.add_argument("--every", type=int, default=500)
    p.add_argument("--size", type=int, default=160, help="image width in pixels")
    args = p.parse_args()

    counter = GLObjects()  # before the renderer makes anything
    from PIL import Image

    from elasticgl import Renderer, load_preset
    from elasticgl.face.landmarks import sample_landmarks
    from elasticgl.io.images import read_image
    from elasticgl.resources import data_dir

    full = read_image(data_dir() / "hopper.jpg")
    scale = args.size / full.shape[1]
    size = (args.size, round(full.shape[0] * scale))
    image = np.asarray(Image.fromarray(full).resize(size, Image.Resampling.LANCZOS))
    points = sample_landmarks("hopper") * scale
    placed = load_preset("happy").place(points)
    assert placed.detail is not None, "the happy preset has a detail pass"
    base = placed.controls
    rng = np.random.default_rng(20261213)

    rows = []
    start = time.perf_counter()
    with Renderer() as renderer:
        for frame in range(1, args.frames + 1):
            phase = 2 * math.pi * frame / 97
            intensity = 0.5 + 0.5 * math.sin(phase)  # 0 .. 1: fold-free
            jiggle = rng.normal(0, 0.3, (len(base), 2))
            controls = [
                c.replace(x=c.x + dx, y=c.y + dy) for c, (dx, dy) in zip(base, jiggle, strict=True)
            ]
            out = renderer.render(
                image,
                controls,
                detail=placed.detail,
                intensity=intensity,
                detail_strength=0.8 * intensity,
            )
            assert out.shape == image.shape
            if frame % args.every == 0:
                rows.append(
                    (frame, rss_mb(), counter.live(), open_files(), threads(),
                     time.perf_counter() - start)
                )  # fmt: skip
                f, rss, gl, fds, th, el = rows[-1]
                print(f"{f:>7} {rss:>9.1f} {gl:>6} {fds:>6} {th:>8} {el:>8.1f}", flush=True)
    print()
    print(f"{args.frames} frames of {size[0]}x{size[1]} (happy + detail, changing every frame)")
    print("| frames | RSS MB | GL objects | open files | threads |")
    print("| ---: | ---: | ---: | ---: | ---: |")
    for f, rss, gl, fds, th, _ in rows:
        print(f"| {f} | {rss:.1f} | {gl} | {fds} | {th} |")
    first = rows[0]
    worst = {}
    for k, name in ((1, "RSS"), (2, "GL objects"), (3, "open files"), (4, "threads")):
        worst[name] = max(abs(r[k] - first[k]) / max(first[k], 1e-9) for r in rows)
    print(
        "largest change from the first sample: "
        + ", ".join(f"{name} {100 * v:.1f} %" for name, v in worst.items())
    )
    print(f"{(rows[-1][5]) / args.frames * 1e3:.1f} ms per frame")
    return 0 if all(v <= 0.05 for v in worst.values()) else 1


if __name__ == "__main__":
    sys.exit(main())

"""Memory per Renderer: RSS growth over opening and closing many, against a bare context.

    python bench/renderers.py [--count 200] [--warmup 20] [--dropped]

Each row opens ``--count`` of something and closes it again, one after the other, after
``--warmup`` of the same (the driver loads and its caches fill on the first ones), and
prints the resident set size growth in KB per object:

  - bare context   ``moderngl.create_standalone_context(backend="egl")`` and ``release()``:
                   the floor set by moderngl, glcontext and the EGL driver
  - renderer       ``elasticgl.Renderer()``, one small ``render`` (warp + detail pass:
                   every program and texture kind), ``close()``
  - dropped        (with ``--dropped``) the same renderer never closed, only dropped: its
                   finaliser releases it (and warns, ``ResourceWarning``, silenced here)

RSS is read from /proc/self/statm after a ``gc.collect()``. A flat line is 0 KB per
object; the allocator keeps some freed pages, so a few KB either way are noise. The
ratio ``renderer / bare`` says how much of the growth is ours.
"""

from __future__ import annotations

import argparse
import gc
import os
import resource
import warnings

import numpy as np


def rss_kb() -> float:
    """Resident set size of this process in KB."""
    gc.collect()
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * resource.getpagesize() / 1024


def bare_context() -> None:
    import moderngl

    ctx = moderngl.create_standalone_context(require=330, backend="egl")
    ctx.release()


def _scene():  # type: ignore[no-untyped-def]
    from elasticgl import ControlVector
    from elasticgl.core.reference import transfer_detail  # noqa: F401  (import cost outside)
    from elasticgl.face.detail import DetailSpec, Region

    rng = np.random.default_rng(7)
    image = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    controls = [ControlVector(32, 24, 8, 3, angle=30)]
    points = np.array([[10.0, 10.0], [50.0, 12.0], [30.0, 40.0]])
    region = Region(np.array([[20.0, 16.0], [44.0, 16.0], [44.0, 34.0], [20.0, 34.0]]))
    spec = DetailSpec(image[::-1].copy(), points, points, (region,), levels=2)
    return image, controls, spec


def renderer(dropped: bool = False) -> None:
    from elasticgl import Renderer

    image, controls, spec = SCENE
    r = Renderer()
    r.render(image, controls, detail=spec)
    if not dropped:
        r.close()
    del r


def measure(make: object, count: int, warmup: int) -> float:
    """KB of RSS growth per call of ``make()`` over ``count`` calls after ``warmup``."""
    for _ in range(warmup):
        make()  # type: ignore[operator]
    before = rss_kb()
    for _ in range(count):
        make()  # type: ignore[operator]
    return (rss_kb() - before) / count


def main() -> None:
    global SCENE
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--count", type=int, default=200)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--dropped", action="store_true", help="also drop renderers unclosed")
    args = parser.parse_args()
    SCENE = _scene()
    bare = measure(bare_context, args.count, args.warmup)
    ours = measure(renderer, args.count, args.warmup)
    print(f"{args.count} of each after {args.warmup} warm-up, pid {os.getpid()}")
    print(f"{'bare context':<16}{bare:8.1f} KB each")
    print(f"{'renderer':<16}{ours:8.1f} KB each   ({ours - bare:+.1f} KB over bare)")
    if args.dropped:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ResourceWarning)
            dropped = measure(lambda: renderer(dropped=True), args.count, args.warmup)
        print(f"{'dropped':<16}{dropped:8.1f} KB each   ({dropped - bare:+.1f} KB over bare)")


SCENE: tuple = ()  # type: ignore[type-arg]

if __name__ == "__main__":
    main()

"""The cost of opening several mouths in one render (docs/mouth.md, "Several faces").

    python bench/mouths.py [--repeats N] [--cpu-time] [--out DIR]

One photo of two people: the two bundled faces (the astronaut and Hopper) side by side at
their own size, each with its bundled landmarks. For each preset that opens it renders the
pair as ``elasticgl render PAIR --face all`` does (no detail, no creases) four ways: every
mouth closed (``--mouth closed``), only face 0's mouth open, only face 1's, and both; and
prints the median milliseconds of each, the cost of each opened mouth over the closed
render, and whether both mouths cost about what the two single ones add up to. ``--out
DIR`` writes the renders for looking at.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import timing
from elasticgl.expression import ExpressionRequest, build_expression
from elasticgl.face.landmarks import bundled_faces, load_landmarks
from elasticgl.gpu.renderer import Renderer
from elasticgl.io.images import read_image, write_image

PRESETS = ("happy", "surprise", "fear", "disgust")


def pair() -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """The two bundled faces side by side (their heights padded to the taller), and each
    face's landmarks in the pair's pixels."""
    faces = bundled_faces()
    left_path, left_marks = faces["astronaut"]
    right_path, right_marks = faces["hopper"]
    left, right = read_image(left_path)[..., :3], read_image(right_path)[..., :3]
    height = max(left.shape[0], right.shape[0])
    canvas = np.zeros((height, left.shape[1] + right.shape[1], 3), np.uint8)
    canvas[: left.shape[0], : left.shape[1]] = left
    canvas[: right.shape[0], left.shape[1] :] = right
    shift = np.array([left.shape[1], 0.0])
    return canvas, (load_landmarks(left_marks), load_landmarks(right_marks) + shift)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--cpu-time", action="store_true", help="CPU seconds (steadier)")
    parser.add_argument("--out", type=Path, help="write the renders here")
    args = parser.parse_args()
    if args.cpu_time:
        timing.CLOCK = time.process_time
    image, faces = pair()
    clock = "CPU ms" if args.cpu_time else "ms"
    print(
        f"two faces in one {image.shape[1]}x{image.shape[0]} photo ({clock}, median of "
        f"{args.repeats})"
    )
    print(
        f"{'preset':>9} {'closed':>8} {'face 0':>8} {'face 1':>8} {'both':>8} "
        f"{'+0':>7} {'+1':>7} {'+both':>7} {'both/sum':>9}"
    )
    with Renderer() as renderer:
        for name in PRESETS:
            request = ExpressionRequest(presets=((name, 1.0),), faces=faces, use_detail=False)
            built = build_expression(request, shape=image.shape)
            closed = build_expression(
                ExpressionRequest(
                    presets=((name, 1.0),), faces=faces, use_detail=False, mouth="closed"
                ),
                shape=image.shape,
            )
            if len(built.mouths) < 2:
                print(f"{name:>9} opens {len(built.mouths)} mouth(s): skipped")
                continue
            cases = {
                "closed": (closed, ()),
                "face 0": (built, built.mouths[:1]),
                "face 1": (built, built.mouths[1:]),
                "both": (built, built.mouths),
            }
            ms = {}
            for case, (expr, mouths) in cases.items():

                def run(expr=expr, mouths=mouths):  # type: ignore[no-untyped-def]
                    return renderer.render(
                        image, expr.controls, mouth=mouths, mobility=expr.mobility
                    )

                ms[case] = timing.median_ms(run, args.repeats)
                if args.out is not None:
                    args.out.mkdir(parents=True, exist_ok=True)
                    write_image(args.out / f"{name}_{case.replace(' ', '')}.png", run())
            add0, add1 = ms["face 0"] - ms["closed"], ms["face 1"] - ms["closed"]
            both = ms["both"] - ms["closed"]
            ratio = both / (add0 + add1) if add0 + add1 > 0 else float("nan")
            print(
                f"{name:>9} {ms['closed']:8.1f} {ms['face 0']:8.1f} {ms['face 1']:8.1f} "
                f"{ms['both']:8.1f} {add0:7.1f} {add1:7.1f} {both:7.1f} {ratio:9.2f}"
            )


if __name__ == "__main__":
    main()

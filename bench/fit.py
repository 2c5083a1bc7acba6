"""Benchmark of `elasticgl.face.fit`: time to fit 68 landmarks, with the residuals.

    python bench/fit.py [--repeats 9] [--blas-threads N] [--write-pair DIR]

Cases (all on the bundled hopper landmarks, 68 points, IOD 81.7 px):
  - smile scene     the bundled hopper_smile.toml (8 hand-placed vectors, not on landmarks,
                    sigmas 9-18 px) moves the landmarks; fitted with the automatic count
  - smile, N=12     the same, --vectors 12
  - smile, s=0.15   the same, one sigma of 0.15 IOD
  - random preset   6 random vectors on landmarks (sigmas from the candidate set)
  - random + noise  the same with Gaussian landmark noise of RMS 1% IOD
  - other person    hopper -> astronaut: a *different* person smiling, so identity shape
                    and expression are mixed (not a use the method is meant for)
For each: the median fit time over --repeats after one warm-up run, and the landmark
residual RMS before (no warp) and after, in pixels and in percent of the IOD.

--blas-threads N sets OMP/OpenBLAS/MKL threads before NumPy is imported: the fit does many
small products, which thread badly on a busy machine. --write-pair DIR writes the synthetic
smile pair (hopper_smile.png, hopper_smile.landmarks.json, with a head motion added) that
docs/fit.md uses.
"""

from __future__ import annotations

import argparse
import os
import sys


def _early_threads(argv: list[str]) -> None:
    if "--blas-threads" in argv:
        value = argv[argv.index("--blas-threads") + 1]
        for key in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ[key] = value


_early_threads(sys.argv)

import math  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from elasticgl.face.frame import Similarity  # noqa: E402
from elasticgl.face.fit import FitResult, fit  # noqa: E402
from elasticgl.face.landmarks import sample_landmarks, save_landmarks  # noqa: E402
from elasticgl.face.presets import Anchor, Preset, PresetVector  # noqa: E402
from elasticgl.core.reference import displacement  # noqa: E402
from elasticgl.resources import data_dir  # noqa: E402
from elasticgl.io.scene import load_scene  # noqa: E402


def smile_pair() -> tuple[np.ndarray, np.ndarray]:
    """Hopper's landmarks and where the bundled smile scene moves them (pixels)."""
    neutral = sample_landmarks("hopper")
    scene = load_scene(data_dir() / "hopper_smile.toml")
    return neutral, neutral + displacement(neutral, scene.controls)


def random_pair(seed: int, noise_pct: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Hopper's landmarks moved by 6 random vectors on the lips, jaw and brows."""
    neutral = sample_landmarks("hopper")
    rng = np.random.default_rng(seed)
    sites = [*range(48, 60), *range(5, 12), *range(17, 27)]
    vectors = []
    for site in rng.choice(sites, 6, replace=False):
        sigma = float(rng.choice((0.08, 0.12)))
        vectors.append(
            PresetVector(
                anchor=Anchor.of(int(site)),
                sigma=sigma,
                d0=float(rng.uniform(0.2, 0.6) * sigma),
                angle=float(rng.uniform(-180.0, 180.0)),
            )
        )
    controls = Preset("random", "bench", tuple(vectors)).place(neutral, use_detail=False).controls
    expressive = neutral + displacement(neutral, controls)
    if noise_pct:
        iod = 81.728  # hopper's IOD, px
        expressive += rng.normal(0.0, noise_pct / 100 * iod / np.sqrt(2), expressive.shape)
    return neutral, expressive


def run(
    name: str, neutral: np.ndarray, expressive: np.ndarray, repeats: int, **options: object
) -> FitResult:
    result = fit(neutral, expressive, **options)  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = fit(neutral, expressive, **options)
        times.append(time.perf_counter() - start)
    median = 1000 * statistics.median(times)
    print(
        f"{name:<15} {median:7.1f} ms   before {result.rms_before_px:5.2f} px "
        f"({result.rms_before_pct:5.2f}%)   after {result.rms_after_px:5.2f} px "
        f"({result.rms_after_pct:5.2f}%)   {result.vector_count:2d} vectors "
        f"({len(result.preset.vectors)} tables)   lambda {result.lam:g}   "
        f"held-out {100 * result.cv_rms:.2f}%"
    )
    return result


#: The head motion of the synthetic pair's expressive photo: zoom 4%, turn 3 degrees
#: (clockwise on screen), shift (-12, 8) px, so that the fit has head motion to remove.
HEAD_MOTION = Similarity(1.04, math.radians(3.0), (-12.0, 8.0))


def write_pair(folder: Path) -> None:
    """The synthetic smile pair for docs/fit.md: a rendered photo and its landmarks.

    The bundled smile scene warps hopper.jpg (the GPU renderer), then the photo and the
    moved landmarks get :data:`HEAD_MOTION`, as if the head had moved between the shots.
    """
    from elasticgl import Renderer
    from elasticgl.face.fit import _warp_affine
    from elasticgl.io.images import read_image, write_image

    folder.mkdir(parents=True, exist_ok=True)
    _neutral, expressive = smile_pair()
    scene = load_scene(data_dir() / "hopper_smile.toml")
    neutral_photo = read_image(data_dir() / "hopper.jpg")
    with Renderer() as renderer:
        photo = renderer.warp(neutral_photo, scene.controls)
    size = (photo.shape[1], photo.shape[0])
    write_image(folder / "hopper_smile.png", _warp_affine(photo, HEAD_MOTION, size))
    save_landmarks(
        folder / "hopper_smile.landmarks.json",
        HEAD_MOTION.apply(expressive),
        image="hopper_smile.png",
        source="hopper.landmarks.json moved by hopper_smile.toml, then zoomed 4%, "
        "turned 3 deg, shifted (-12, 8) px (synthetic)",
    )
    print(f"wrote {folder / 'hopper_smile.png'} and {folder / 'hopper_smile.landmarks.json'}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--blas-threads", type=int, default=None, help="see the docstring")
    parser.add_argument("--write-pair", type=Path, default=None, metavar="DIR")
    args = parser.parse_args(argv)
    if args.write_pair is not None:
        write_pair(args.write_pair)
        return 0
    threads = os.environ.get("OMP_NUM_THREADS", "default")
    print(f"elasticgl.face.fit, 68 landmarks, median of {args.repeats} (BLAS threads: {threads})")
    neutral, smile = smile_pair()
    run("smile scene", neutral, smile, args.repeats)
    run("smile, N=12", neutral, smile, args.repeats, vectors=12)
    run("smile, s=0.15", neutral, smile, args.repeats, sigma=0.15)
    run("random preset", *random_pair(0), args.repeats)
    run("random + noise", *random_pair(0, 1.0), args.repeats)
    run("other person", neutral, sample_landmarks("astronaut"), args.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())

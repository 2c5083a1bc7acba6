"""Benchmark of `elasticgl.face.fit`: held-out expressions, a real pair, fit times.

    python bench/fit.py [--pairs 20] [--repeats 9] [--blas-threads N] [--write-pair DIR]
                        [--only held-out|real|timing] [--real-out DIR] [--faces DIR]
                        [--transfer NAME ...] [--fit KEY=VALUE ...]

Held-out expressions (--only held-out; needs EGL for the renders): --pairs synthetic pairs on
hopper.jpg whose hidden vectors are NOT from the fit's dictionary: 4-8 vectors at random
points inside the landmarks' hull, sigma 0.08-0.35 IOD, any direction, d0 0.15-0.45 sigma
(drawn again until det(I + grad d) > 0.3), rendered on the GPU; every other pair also gets a
random head motion (zoom +-3 %, turn +-3 deg, shift +-8 px) on the photo and its landmarks.
`fit_photos` (the dense fit) then fits each, and the fitted preset is rendered on the neutral
photo. "pixels" is the share of the mean absolute pixel change in the face box (landmarks'
box + 0.1 IOD) that the fit explains, ``1 - mean|fit - truth| / mean|neutral - truth|``,
against the render of the hidden vectors without head motion; "landmarks" is
``1 - RMS(fitted - true) / RMS(true motion)`` over the 68 landmarks. The issue's bar: median
pixels >= 80 %, worst >= 60 %, landmarks >= 90 %.

Real pair (--only real): obama3_neutral.jpg -> obama_smiling.jpg in --faces DIR (default
tests/data, the 384 px test copies; give a folder of larger copies for the figures of
docs/fit.md), and the two-person pair obama3_neutral.jpg -> biden_turned_smiling.jpg (face
distance); with --real-out DIR also the report, the fitted preset rendered on the neutral
photo (the inner lips' gap and the share of the way the re-detected landmarks moved, with
what part of that way is head pose per region: `pose_analysis`) and on the --transfer faces
(default king_neutral). --fit KEY=VALUE passes an option to the real pair's
`fit_photos` (``--fit symmetric=off``, ``--fit vectors=20``, ``--fit dense=false``).

Timing (--only timing):
Cases (all on the bundled hopper landmarks, 68 points, IOD 81.7 px):
  - smile scene     the bundled hopper_smile.toml (8 hand-placed vectors, not on landmarks,
                    sigmas 9-18 px) moves the landmarks; fitted with the automatic count
  - smile, N=12     the same, --vectors 12
  - smile, s=0.15   the same, one sigma of 0.15 IOD
  - random preset   6 random vectors on landmarks (sigmas from the candidate set)
  - random + noise  the same with Gaussian landmark noise of RMS 1% IOD
  - other person    hopper -> astronaut: a *different* person smiling, so identity shape
                    and expression are mixed (not a use the method is meant for)
For each: the median landmark-only fit time over --repeats after one warm-up run, and the
landmark residual RMS before (no warp) and after, in pixels and in percent of the IOD.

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
    from elasticgl.face.fit_dense import _warp_affine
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


def hidden_controls(rng: np.random.Generator, points: np.ndarray, shape: tuple[int, int]):
    """4-8 random vectors (pixels) off the fit's dictionary, fold-free (det > 0.3)."""
    from elasticgl.core.controls import ControlVector
    from elasticgl.core.reference import jacobian
    from elasticgl.face.flow import inside_region
    from elasticgl.face.frame import canonical_to_image, interocular_distance

    frame = canonical_to_image(points)
    q = frame.inverse().apply(points)
    iod = interocular_distance(points)
    ys, xs = np.mgrid[0 : shape[0] : 2, 0 : shape[1] : 2]
    grid = np.stack([xs + 0.5, ys + 0.5], -1).reshape(-1, 2).astype(np.float64)
    while True:
        controls = []
        for _ in range(int(rng.integers(4, 9))):
            while True:
                p = rng.uniform(q.min(axis=0), q.max(axis=0))
                if inside_region(p[None], q, 0.0)[0]:
                    break
            sigma = rng.uniform(0.08, 0.35)
            d0 = rng.uniform(0.15, 0.45) * sigma
            angle = rng.uniform(-180.0, 180.0) - math.degrees(frame.angle)
            x, y = frame.apply(p)
            controls.append(ControlVector(float(x), float(y), sigma * iod, d0 * iod, angle=angle))
        with np.errstate(under="ignore"):
            jac = jacobian(grid, controls)
        det = (1 + jac[:, 0, 0]) * (1 + jac[:, 1, 1]) - jac[:, 0, 1] * jac[:, 1, 0]
        if det.min() > 0.3:
            return controls


def held_out(pairs: int, seed: int = 0) -> bool:
    """The held-out table; True when the issue's bar is met."""
    from elasticgl import Renderer
    from elasticgl.face.fit import fit_photos
    from elasticgl.face.fit_dense import _warp_affine
    from elasticgl.face.frame import interocular_distance
    from elasticgl.io.images import read_image

    photo = read_image(data_dir() / "hopper.jpg")
    points = sample_landmarks("hopper")
    iod = interocular_distance(points)
    x0, y0 = np.floor(points.min(axis=0) - 0.1 * iod).astype(int)
    x1, y1 = np.ceil(points.max(axis=0) + 0.1 * iod).astype(int)
    box = (slice(y0, y1), slice(x0, x1))
    rng = np.random.default_rng(seed)
    size = (photo.shape[1], photo.shape[0])
    print(f"held-out expressions: {pairs} pairs on hopper.jpg (IOD {iod:.1f} px), dense fit")
    print(
        " pair  vectors  head motion               pixels  landmarks  fitted  "
        "dense EPE % IOD   landmark RMS % IOD   time"
    )
    pixels, marks = [], []
    with Renderer() as renderer:
        for k in range(pairs):
            controls = hidden_controls(rng, points, photo.shape[:2])
            truth = renderer.warp(photo, controls)
            with np.errstate(under="ignore"):
                moved = points + displacement(points, controls)
            head = Similarity()
            if k % 2:
                head = Similarity(
                    1 + rng.uniform(-0.03, 0.03),
                    math.radians(rng.uniform(-3.0, 3.0)),
                    tuple(rng.uniform(-8.0, 8.0, 2)),
                )
            photo_e = truth if k % 2 == 0 else _warp_affine(truth, head, size)
            start = time.perf_counter()
            result = fit_photos(photo, photo_e, points, head.apply(moved), dense=True)
            seconds = time.perf_counter() - start
            out = renderer.warp(photo, result.controls)
            base = np.abs(photo[box].astype(float) - truth[box]).mean()
            err = np.abs(out[box].astype(float) - truth[box]).mean()
            true_rms = np.sqrt(np.mean(np.sum((moved - points) ** 2, axis=1)))
            fit_rms = np.sqrt(np.mean(np.sum((result.fitted - moved) ** 2, axis=1)))
            pixels.append(1 - err / base)
            marks.append(1 - fit_rms / true_rms)
            motion = (
                "none"
                if k % 2 == 0
                else f"x{head.s:.3f} {math.degrees(head.angle):+.1f}deg "
                f"({head.t[0]:+.1f},{head.t[1]:+.1f})"
            )
            print(
                f"{k:5d}  {len(controls):7d}  {motion:<24}  {100 * pixels[-1]:5.1f}%  "
                f"{100 * marks[-1]:8.1f}%  {result.vector_count:6d}  "
                f"{result.dense_before_pct:5.2f} -> {result.dense_after_pct:4.2f}    "
                f"{result.rms_before_pct:5.2f} -> {result.rms_after_pct:4.2f}      "
                f"{seconds:4.1f} s",
                flush=True,
            )
    med_p, worst_p = statistics.median(pixels), min(pixels)
    med_l, worst_l = statistics.median(marks), min(marks)
    print(
        f"pixel change explained: median {100 * med_p:.1f}%, worst {100 * worst_p:.1f}% "
        f"(bar 80 / 60); landmark motion explained: median {100 * med_l:.1f}%, worst "
        f"{100 * worst_l:.1f}% (bar 90)"
    )
    return med_p >= 0.8 and worst_p >= 0.6 and worst_l >= 0.9


def _share(moved: np.ndarray, start: np.ndarray, goal: np.ndarray) -> float:
    """How much of the way from ``start`` to ``goal`` the landmarks ``moved`` went:
    ``1 - RMS(moved - goal) / RMS(start - goal)`` over the 68 landmarks."""

    def rms(v: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.sum(v * v, axis=1))))

    return 1.0 - rms(moved - goal) / rms(start - goal)


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(v * v, axis=1))))


def detector_noise(image: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(4, 68, 2) how far dlib's landmarks move (pixels) when ``image`` is only resampled:
    shifted by half a pixel across, down, (0.3, 0.3) px with a 1% zoom, a 1% zoom out;
    the re-detection's own noise on a render."""
    from PIL import Image

    from elasticgl.face.landmarks import detect_landmarks

    photo = Image.fromarray(np.ascontiguousarray(image[..., :3]))
    out = []
    for dx, dy, s in ((0.5, 0.0, 1.0), (0.0, 0.5, 1.0), (0.3, 0.3, 1.01), (0.0, 0.0, 0.99)):
        inverse = (1 / s, 0.0, -dx / s, 0.0, 1 / s, -dy / s)
        moved = photo.transform(
            photo.size, Image.Transform.AFFINE, inverse, resample=Image.Resampling.BILINEAR
        )
        out.append(detect_landmarks(np.asarray(moved)) - (points * s + (dx, dy)))
    return np.array(out)


def pose_analysis(
    result: FitResult,
    photo: np.ndarray,
    again: np.ndarray,
    similar: np.ndarray,
    posed: np.ndarray,
) -> None:
    """What part of the way from the neutral to the example is head pose, per region.

    ``similar``: the example aligned onto the neutral by the robust similarity (the
    issue's measure); ``posed``: with the rigid head pose removed instead; ``again``: the
    landmarks re-detected on the fit's render. Per landmark group (RMS, IOD):

    * ``sim``: the motion after the similarity; ``pose``: ``|similar - posed|``, the part a
      warp that keeps the head still does not reproduce; ``expr``: ``|posed - neutral|``;
    * ``still``: the share of the way (similarity-aligned) that a render reaching the
      pose-removed example *exactly* would score: the best any head-still warp can do;
    * the re-detected shares: similarity-aligned, against the pose-removed example, and
      against it with the sideways shift and roll that the pose left (what the symmetric
      fit treats as head motion and does not fit) removed too; the fitted model's share
      against the pose-removed example.

    Then the lower face's sideways sway (canonical x, mean per region) in the pose-removed
    example, the fit and the re-detection, and the detector's own noise.
    """
    from elasticgl.face.frame import canonical_to_image
    from elasticgl.face.landmark_schema import GROUPS

    neutral, iod = result.neutral, result.iod_px
    frame = canonical_to_image(neutral)
    rest = posed
    if result.symmetry is not None:
        rest = posed - frame.apply_vectors(result.symmetry.rigid(frame.inverse().apply(neutral)))
    print(
        "  what part of the way is head pose (RMS IOD; shares: 1 - RMS(x - goal) / "
        "RMS(neutral - goal)):"
    )
    print(
        "    group          sim   pose   expr | head-still | re-detected: sim-aligned  "
        "pose removed  +shift/roll | fit model, pose removed"
    )
    groups = {"all 68": range(68), **GROUPS}
    for name, idx in groups.items():
        k = list(idx)
        n, s, p, r, a = neutral[k], similar[k], posed[k], rest[k], again[k]
        print(
            f"    {name:<12} {_rms(s - n) / iod:5.3f}  {_rms(s - p) / iod:5.3f}  "
            f"{_rms(p - n) / iod:5.3f} | {100 * _share(p, n, s):8.1f}%  | "
            f"{100 * _share(_similar_onto(neutral, again)[k], n, s):20.1f}%  "
            f"{100 * _share(a, n, p):11.1f}%  {100 * _share(a, n, r):10.1f}% | "
            f"{100 * _share(result.fitted[k], n, p):10.1f}%"
        )
    jaw = list(GROUPS["jaw"])
    keep = similar.copy()
    keep[jaw] = neutral[jaw]
    print(
        f"  a render at the similarity-aligned example everywhere but on a still jaw line "
        f"would score {100 * _share(keep, neutral, similar):.1f}% (the jaw line holds "
        f"{100 * np.sum((similar - neutral)[jaw] ** 2) / np.sum((similar - neutral) ** 2):.0f}"
        "% of the similarity-aligned motion's square)"
    )
    inv = frame.inverse()
    parts = []
    for label, idx in (
        ("lower jaw 4-12", range(4, 13)),
        ("mouth", range(48, 68)),
        ("nose", range(27, 36)),
        ("eyes", range(36, 48)),
        ("brows", range(17, 27)),
    ):
        k = list(idx)
        dx = [
            float(inv.apply_vectors(v[k] - neutral[k])[:, 0].mean())
            for v in (posed, result.fitted, again)
        ]
        parts.append(f"{label} {dx[0]:+.3f} / {dx[1]:+.3f} / {dx[2]:+.3f}")
    print(
        "  sideways motion (canonical x, mean, IOD) pose-removed example / fit / re-detected: "
        + "; ".join(parts)
    )
    noise = detector_noise(photo, neutral) / iod
    floor = float(np.sqrt(np.mean(np.sum(noise**2, axis=2))))
    print(
        f"  the detector's own noise (the neutral resampled by sub-pixel shifts and 1% zooms): "
        f"RMS {floor:.3f} IOD over the 68 (jaw "
        f"{float(np.sqrt(np.mean(np.sum(noise[:, jaw] ** 2, axis=2)))):.3f}); a render at "
        f"the pose-removed example exactly would score about "
        f"{100 * (1 - floor / (_rms(posed - neutral) / iod)):.0f}% against it"
    )


def _similar_onto(neutral: np.ndarray, points: np.ndarray) -> np.ndarray:
    from elasticgl.face.head_motion import estimate_head_motion

    return estimate_head_motion(neutral, points).similarity.apply(points)


def _fit_option(text: str) -> tuple[str, object]:
    """``--fit KEY=VALUE``: VALUE read as JSON (numbers, true/false, lists), else a string."""
    import json

    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"--fit takes KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def real_pair(
    faces: Path, out: Path | None, transfer: list[str], options: dict[str, object] | None = None
) -> None:
    """The real same-person pair and the two-person pair of the photos in ``faces``.

    Fits obama3_neutral -> obama_smiling (``fit_photos``, as ``elasticgl fit`` does; the
    preset takes the example as its mouth's source) and renders the preset on the neutral
    photo with ``elasticgl render``. On that render dlib re-detects the landmarks:

    * the inner lips' gap (IOD, :func:`elasticgl.face.fit_mouth.inner_gap`) of the example
      and of the render;
    * the re-detection criterion: how much of the way from the neutral's landmarks to the
      example's the render's went, ``1 - RMS(render - example) / RMS(neutral - example)``
      over the 68 landmarks, with the example (and the render) aligned onto the neutral by
      the robust similarity (:func:`~elasticgl.face.head_motion.estimate_head_motion`);
      also against the example with the rigid head pose removed (what the fit aims at);
    * per landmark group, what the fit left unexplained.

    With ``out`` the report, the renders and the preset rendered on each ``transfer`` face
    (names in ``faces``) are written there.
    """
    import subprocess

    from elasticgl.apps.cli.fit import _open_mouth
    from elasticgl.face.fit import draw_report, fit_photos
    from elasticgl.face.fit_dense import remove_head_motion
    from elasticgl.face.fit_mouth import inner_gap
    from elasticgl.face.head_motion import estimate_head_motion
    from elasticgl.face.identity import face_distance
    from elasticgl.face.landmarks import detect_landmarks
    from elasticgl.face.presets import save_preset
    from elasticgl.io.images import read_image, write_image

    images = {n: read_image(faces / f"{n}.jpg") for n in ("obama3_neutral", "obama_smiling")}
    images["biden_turned_smiling"] = read_image(faces / "biden_turned_smiling.jpg")
    marks = {n: detect_landmarks(image) for n, image in images.items()}
    for other in ("obama_smiling", "biden_turned_smiling"):
        distance = face_distance(
            images["obama3_neutral"], marks["obama3_neutral"], images[other], marks[other]
        )
        print(f"obama3_neutral -> {other}: face distance {distance:.3f} (two people above 0.6)")
    neutral, example = marks["obama3_neutral"], marks["obama_smiling"]
    start = time.perf_counter()
    result = fit_photos(
        images["obama3_neutral"],
        images["obama_smiling"],
        neutral,
        example,
        name="obama_smile",
        **(options or {}),
    )
    print(f"obama3_neutral -> obama_smiling, dense fit in {time.perf_counter() - start:.1f} s:")
    for line in result.summary():
        print("  " + line)
    for v in result.preset.vectors:
        print(
            f"    {v.label:<28} sigma {v.sigma:.3f}  d0 {v.d0:.3f}  angle {v.angle:7.1f}"
            + ("  mirror" if v.mirror else "")
            + (f"  side {v.side}" if v.side else "")
        )
    if out is None:
        return
    out.mkdir(parents=True, exist_ok=True)
    preset_path = out / "obama_smile.toml"
    preset = _open_mouth(result.preset, neutral, faces / "obama_smiling.jpg", preset_path)
    save_preset(preset_path, preset)

    def render(face: str, target: Path) -> np.ndarray:
        command = [sys.executable, "-m", "elasticgl", "render", str(faces / f"{face}.jpg")]
        command += ["--preset", str(preset_path), "-q", "-o", str(target)]
        subprocess.run(command, check=True)
        return read_image(target)

    warped = render("obama3_neutral", out / "obama_fit_render.png")
    again = detect_landmarks(warped)
    gap_example, gap_render = inner_gap(example), inner_gap(again)
    print(
        f"inner lips (IOD): neutral {inner_gap(neutral):.3f}, example {gap_example:.3f}, "
        f"the fit's render {gap_render:.3f} (re-detected; the fit's model "
        f"{inner_gap(result.fitted):.3f})"
    )
    similar = estimate_head_motion(neutral, example).similarity.apply(example)
    rendered = estimate_head_motion(neutral, again).similarity.apply(again)
    posed = remove_head_motion(result.head, example) if result.head else similar
    print(
        "re-detected landmarks moved "
        f"{100 * _share(rendered, neutral, similar):.1f}% of the way from the neutral to "
        "the example (similarity-aligned; the issue's bar 65%), "
        f"{100 * _share(again, neutral, posed):.1f}% against the example with the rigid "
        "head pose removed"
    )
    pose_analysis(result, images["obama3_neutral"], again, similar, posed)
    report = draw_report(
        result,
        images["obama3_neutral"],
        images["obama_smiling"],
        warped,
        title="elasticgl fit obama3_neutral.jpg -> obama_smiling.jpg",
    )
    write_image(out / "obama_fit_report.png", report)
    wrote = [out / "obama_fit_report.png", out / "obama_fit_render.png"]
    for face in transfer:
        target = out / f"{face}_obama_smile.png"
        render(face, target)
        wrote.append(target)
    print("wrote " + ", ".join(str(p) for p in wrote))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--pairs", type=int, default=20)
    parser.add_argument("--blas-threads", type=int, default=None, help="see the docstring")
    parser.add_argument("--write-pair", type=Path, default=None, metavar="DIR")
    parser.add_argument("--only", choices=("held-out", "real", "timing"), default=None)
    parser.add_argument("--real-out", type=Path, default=None, metavar="DIR")
    parser.add_argument(
        "--faces",
        type=Path,
        default=Path(__file__).resolve().parents[1] / "tests" / "data",
        metavar="DIR",
        help="the folder of the real pair's photos (default: tests/data)",
    )
    parser.add_argument(
        "--transfer",
        nargs="*",
        default=["king_neutral"],
        metavar="NAME",
        help="with --real-out: faces in --faces (file stems) to render the fitted preset on",
    )
    parser.add_argument(
        "--fit",
        type=_fit_option,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="with --only real: a fit_photos option (symmetric=off, vectors=20, dense=false)",
    )
    args = parser.parse_args(argv)
    if args.write_pair is not None:
        write_pair(args.write_pair)
        return 0
    status = 0
    if args.only in (None, "held-out"):
        status = 0 if held_out(args.pairs) else 1
    if args.only in (None, "real"):
        real_pair(args.faces, args.real_out, args.transfer, dict(args.fit))
    if args.only not in (None, "timing"):
        return status
    threads = os.environ.get("OMP_NUM_THREADS", "default")
    print(f"elasticgl.face.fit, 68 landmarks, median of {args.repeats} (BLAS threads: {threads})")
    neutral, smile = smile_pair()
    run("smile scene", neutral, smile, args.repeats)
    run("smile, N=12", neutral, smile, args.repeats, vectors=12)
    run("smile, s=0.15", neutral, smile, args.repeats, sigma=0.15)
    run("random preset", *random_pair(0), args.repeats)
    run("random + noise", *random_pair(0, 1.0), args.repeats)
    run("other person", neutral, sample_landmarks("astronaut"), args.repeats)
    return status


if __name__ == "__main__":
    sys.exit(main())

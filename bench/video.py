"""Benchmark of ``elasticgl video``: frames per second at 480p, 720p and 1080p, and the ratio
to a plain PyAV decode and re-encode of the same clip, measured in one run.

    python bench/video.py [--sizes 480,720,1080] [--frames 96] [--preset happy] [--repeats 1]

For each height a clip is made first (not timed): the bundled hopper portrait scaled to the
frame's height on a 16:9 frame, its face moving by a slow shift, roll and zoom, 24 fps,
H.264 (crf 18) with an AAC tone. Then, in turn (interleaved over ``--repeats``):

  plain      decode every frame with PyAV and encode it again with the same encoder and
             settings (H.264 crf 18, preset medium), audio copied: the floor any
             re-encoding tool pays
  video      the whole command, ``elasticgl video IN -o OUT --preset P`` with its defaults
             (the detail, mouth and crease layers; ``--no-detail``: without the detail),
             its start-up included: the landmark model's load (about half a second here)
             and the GL context
  pass       the command's one pass alone (the model loaded and the context made before):
             decode once, track and plan, render, encode, on four threads
  serial     that pass with the stages one after another on one thread (what the threads
             gain; ``--no-serial`` skips it, for long clips)
  ratio      video / plain; pass/plain the same without the start-up (seconds per frame);
             cpu the pass's CPU time over plain's (all threads of the process: what a busy
             machine's neighbours do not change much)
  stages     seconds each stage of the pass spent, on its own thread

``--live S`` measures the preview instead: ``elasticgl preview --source`` on a 640x480 clip
made the same way at ``--live-rate`` fps (default 30, a camera's; the preview shows at most
that), the happy preset applied, for S seconds in a hidden window (run it under
``xvfb-run -a``), twice: with the defaults (the detail, mouth and crease layers) and with
the warp alone (``--mouth closed --creases 0 --no-detail``). It prints the frames per second
the window showed over its last 2 s, the process's CPU ms per shown frame and that CPU
split by stage (the decode, the tracking, each layer for the frame, the fade, the render:
the detail and crease map are moved inside the render, on the GPU).

The figures are medians over the repeats. This machine has 2 cores shared by llvmpipe's
threads, libx264's and Python: compare the columns of one run.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def make_clip(path: Path, height: int, frames: int, rate: int = 24) -> None:
    """The test clip of ``frames`` frames at ``height`` (16:9)."""
    from PIL import Image

    from elasticgl.io.clip import write_clip
    from elasticgl.resources import data_dir

    width = round(height * 16 / 9 / 2) * 2
    photo = Image.open(data_dir() / "hopper.jpg").convert("RGB")
    scale = height / photo.height
    face = photo.resize((round(photo.width * scale), height), Image.Resampling.LANCZOS)
    canvas = Image.new("RGB", (width, height), tuple(int(v) for v in np.asarray(face)[0, 0]))
    canvas.paste(face, ((width - face.width) // 2, 0))
    cx, cy = width / 2, height * 0.45

    def frame(k: int) -> np.ndarray:
        t = k / 24.0
        angle = 4.0 * np.sin(2 * np.pi * t / 2.0)
        shift = (0.03 * height * np.sin(2 * np.pi * t / 3.0), 0.01 * height * np.sin(t))
        zoom = 1 + 0.03 * np.sin(2 * np.pi * t / 4.0)
        a = np.radians(angle)
        # output -> input: inverse of p -> c + zoom R (p - c) + shift
        ca, sa = np.cos(a) / zoom, np.sin(a) / zoom
        ox, oy = cx + shift[0], cy + shift[1]
        coeffs = (ca, sa, cx - ca * ox - sa * oy, -sa, ca, cy + sa * ox - ca * oy)
        moved = canvas.transform(canvas.size, Image.Transform.AFFINE, coeffs, Image.BILINEAR)
        return np.asarray(moved)

    write_clip(path, (frame(k) for k in range(frames)), rate=rate, tone=440.0)


def plain(src: Path, out: Path) -> tuple[float, float]:
    """Seconds to decode and re-encode ``src`` into ``out`` (audio copied): wall clock, and
    the CPU time of this process's threads (a busy machine's neighbours left out)."""
    from elasticgl.io.clip import AudioPacket, ClipReader, ClipWriter

    start, cpu = time.perf_counter(), time.process_time()
    with ClipReader(src) as reader, ClipWriter(out, reader) as writer:
        for item in reader:
            if isinstance(item, AudioPacket):
                writer.copy(item)
            else:
                writer.write(item)
    return time.perf_counter() - start, time.process_time() - cpu


def command(src: Path, out: Path, preset: str, extra: list[str]) -> float:
    """Seconds of the whole command, ``elasticgl video SRC -o OUT --preset P`` (in this
    process: its start-up, the landmark model's load and its GL context included)."""
    from elasticgl.apps.cli.command import main

    start = time.perf_counter()
    status = main(["video", str(src), "-o", str(out), "--preset", preset, "-q", *extra])
    if status != 0:
        raise SystemExit(f"elasticgl video exited {status}")
    return time.perf_counter() - start


def one_pass(
    src: Path, out: Path, preset: str, extra: list[str], renderer, detector, *, threads: bool
) -> tuple[float, dict[str, float], float]:
    """Seconds of the pass alone (the model loaded and the context made before), the
    seconds each stage spent (on its own thread, so they overlap when ``threads``) and the
    pass's CPU seconds (all its threads, llvmpipe's and libx264's included)."""
    from elasticgl.apps.cli.command import build_parser
    from elasticgl.apps.cli.video import _expression
    from elasticgl.face.track import FaceTracker
    from elasticgl.io.clip import probe_clip
    from elasticgl.jobs.clip import video_clip

    args = build_parser().parse_args(
        ["video", str(src), "-o", str(out), "--preset", preset, *extra]
    )
    info = probe_clip(src)
    expression, _files = _expression(args, (info.height, info.width), [], None)
    start, cpu = time.perf_counter(), time.process_time()
    report = video_clip(
        src, out, expression, FaceTracker(detector), renderer=renderer, threads=threads
    )
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    if report.rendered != report.frames:
        print(f"  note: {report.frames - report.rendered} frames not rendered", file=sys.stderr)
    return wall, report.stages, cpu


#: The live preview's stages timed by ``--live`` (the method wrapped: where it is).
LIVE_STAGES = (
    ("read", "the clip frame's decode and RGB (ClipSource.read)"),
    ("track", "the shape predictor and the filter (LiveFace.update)"),
    ("detail", "the detail layer and its map to the frame (LiveLayers._moved_detail)"),
    ("mouth", "the mouth layer moved, its interior resampled (LiveLayers._moved_mouth)"),
    ("creases", "the crease layer and its map to the frame (LiveLayers._moved_creases)"),
    ("mobility", "the face's fade moved (LiveFeed.mobility)"),
    ("render", "uploads and the GPU passes, the layers' moves (Pipeline.render_frame)"),
)

#: ``--live``'s two runs: the defaults, and the warp alone.
LIVE_RUNS = (
    ("defaults", {}),
    ("warp alone", {"mouth": "closed", "creases": 0.0, "no_detail": True}),
)


def _timed(owner: object, name: str, spent: dict[str, float], key: str) -> None:
    """Wrap ``owner.name`` to add the process's CPU seconds (every thread's: llvmpipe's
    work counts where it is done) each call takes to ``spent[key]``."""
    inner = getattr(owner, name)

    def wrapper(*args: object, **kwargs: object) -> object:
        start = time.process_time()
        try:
            return inner(*args, **kwargs)
        finally:
            spent[key] = spent.get(key, 0.0) + time.process_time() - start

    setattr(owner, name, wrapper)


def live(
    seconds: float, rate: int = 30, options: dict[str, object] | None = None, *, still: bool = False
) -> dict:
    """``preview --source`` on a 640x480 clip at ``rate`` fps (a camera's) with the happy
    preset and the window's ``options`` (``mouth``, ``creases``; ``no_detail``) for
    ``seconds`` (``still``: the clip's first frame held, with a camera's sensor noise,
    Gaussian of 2 levels): the fps shown over the last 2 s, the frames shown, the CPU ms per shown
    frame and the CPU ms per shown frame of each of :data:`LIVE_STAGES`."""
    from elasticgl.apps.preview.live import ClipSource, LiveFace, LiveFeed
    from elasticgl.apps.preview.window import Window
    from elasticgl.face.track import DlibDetector, FaceTracker

    options = dict(options or {})
    no_detail = bool(options.pop("no_detail", False))
    with tempfile.TemporaryDirectory() as tmp:
        clip = Path(tmp) / "live.mp4"
        make_clip(clip, 480, 4 * rate, rate=rate)  # 854x480: cropped to 640x480 below
        from elasticgl.io.clip import ClipReader, write_clip

        with ClipReader(clip) as reader:
            frames = [f.rgb()[:, 107:747] for f in reader.frames()]
        if still:
            rng = np.random.default_rng(0)
            held = frames[0].astype(np.float32)
            frames = [
                np.clip(held + rng.normal(0.0, 2.0, held.shape), 0, 255).astype(np.uint8)
                for _ in frames
            ]
        write_clip(clip.with_suffix(".mkv"), frames, rate=rate)
        source = ClipSource(clip.with_suffix(".mkv"))
        face = LiveFace(FaceTracker(DlibDetector(), fps=float(rate)), fps=float(rate))
        while face.reference is None:
            frame = source.read()
            if frame is not None:
                face.update(frame)
        assert face.reference_frame is not None
        window = Window(
            face.reference_frame,
            preset="happy",
            landmarks=face.reference,
            visible=False,
            vsync=False,
            **options,  # type: ignore[arg-type]
        )
        window.app.model.detail_enabled = not no_detail
        feed = LiveFeed(source, face, first=face.reference_frame)
        spent: dict[str, float] = {}
        _timed(source, "read", spent, "read")
        _timed(face, "update", spent, "track")
        for key in ("detail", "mouth", "creases"):
            _timed(feed.layers, f"_moved_{key}", spent, key)
        _timed(feed, "mobility", spent, "mobility")
        _timed(window.pipeline, "render_frame", spent, "render")
        window.app.live = feed
        first = time.process_time()
        window.frame()  # the reference: the layers are made on it (timed apart)
        first = time.process_time() - first
        spent.clear()
        before = feed.shown
        start, cpu = time.perf_counter(), time.process_time()
        end = start + seconds
        try:
            while time.perf_counter() < end:
                window.frame()
        finally:
            cpu = time.process_time() - cpu
            window.close()
            feed.close()
        shown = max(feed.shown - before, 1)
        return {
            "fps": feed.meter.fps,
            "shown": feed.shown - before,
            "first_ms": 1000 * first,
            "summary": feed.summary(),
            "cpu_ms": 1000 * cpu / shown,
            "stages": {k: 1000 * spent.get(k, 0.0) / shown for k, _ in LIVE_STAGES},
            "made": dict(feed.layers.made),
            "moves": dict(feed.layers.moves),
        }


def _print_live(seconds: float, rate: int, *, still: bool = False) -> None:
    """``--live``: both :data:`LIVE_RUNS`, one after the other, and their stages."""
    what = "the face held still, sensor noise" if still else "the face moving"
    print(f"preview --source, 640x480 clip at {rate} fps ({what}), happy, {seconds:g} s a run")
    keys = [k for k, _ in LIVE_STAGES]
    print(
        f"{'run':>11} {'fps':>5} {'shown':>5} {'cpu ms':>7} {'first':>6}   per shown frame: "
        + " ".join(f"{k:>7}" for k in keys)
        + f" {'other':>7}"
    )
    for name, options in LIVE_RUNS:
        got = live(seconds, rate, options, still=still)
        stages = got["stages"]
        other = got["cpu_ms"] - sum(stages.values())
        print(
            f"{name:>11} {got['fps']:5.1f} {got['shown']:5d} {got['cpu_ms']:7.1f} "
            f"{got['first_ms']:6.0f}   "
            + " " * 17
            + " ".join(f"{stages[k]:7.1f}" for k in keys)
            + f" {other:7.1f}",
            flush=True,
        )
        if any(got["moves"].values()):
            print(f"{'':>11} times each layer was moved (else held): {got['moves']}")
    print(
        "  cpu ms: the process's CPU (every thread) per shown frame after the first; first: "
        "the first frame's (the layers made on it), ms"
    )
    print("  other: the panel, the present pass, the swap and Python's frame loop")
    for key, what in LIVE_STAGES:
        print(f"  {key}: {what}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", default="480,720,1080", help="frame heights")
    parser.add_argument("--frames", type=int, default=96)
    parser.add_argument("--preset", default="happy")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--live", type=float, default=None, metavar="S")
    parser.add_argument("--live-rate", type=int, default=30, metavar="FPS", help="the clip's rate")
    parser.add_argument(
        "--live-still",
        action="store_true",
        help="with --live: the clip's first frame held, with sensor noise (a still head)",
    )
    parser.add_argument("--no-detail", action="store_true", help="without the detail layer")
    parser.add_argument(
        "--no-serial", action="store_true", help="skip the serial pass (its column shows -)"
    )
    parser.add_argument(
        "--warp-alone",
        action="store_true",
        help="the warp alone: --no-detail --mouth closed --creases 0",
    )
    args = parser.parse_args(argv)
    if args.live is not None:
        _print_live(args.live, args.live_rate, still=args.live_still)
        return 0

    from elasticgl.face.track import DlibDetector
    from elasticgl.gpu.renderer import Renderer

    extra = ["--no-detail"] if args.no_detail or args.warp_alone else []
    if args.warp_alone:
        extra += ["--mouth", "closed", "--creases", "0"]
    heights = [int(s) for s in args.sizes.split(",")]
    layers = " ".join(extra) or "the defaults: the detail, mouth and crease layers"
    print(
        f"{args.frames} frames a clip, preset {args.preset} ({layers}), medians of {args.repeats}"
    )
    header = (
        f"{'size':>10} {'plain':>7} {'video':>7} {'pass':>7} {'serial':>7} {'ratio':>6}"
        f" {'pass/plain':>10} {'cpu':>5}   stages (s: decode track prepare render encode)"
    )
    print(header)
    with tempfile.TemporaryDirectory() as tmp, Renderer() as renderer:
        detector = DlibDetector()
        folder = Path(tmp)
        for height in heights:
            src = folder / f"in{height}.mp4"
            make_clip(src, height, args.frames)
            times: dict[str, list[float]] = {}
            stages: dict[str, float] = {}
            for _ in range(args.repeats):
                wall, cpu = plain(src, folder / "plain.mp4")
                times.setdefault("plain", []).append(wall)
                times.setdefault("plain cpu", []).append(cpu)
                times.setdefault("video", []).append(
                    command(src, folder / "ours.mp4", args.preset, extra)
                )
                wall, stages, cpu = one_pass(
                    src, folder / "pass.mp4", args.preset, extra, renderer, detector, threads=True
                )
                times.setdefault("pass", []).append(wall)
                times.setdefault("pass cpu", []).append(cpu)
                if not args.no_serial:
                    wall, _, _ = one_pass(
                        src, folder / "serial.mp4", args.preset, extra, renderer, detector,
                        threads=False,
                    )  # fmt: skip
                    times.setdefault("serial", []).append(wall)
            med = {k: statistics.median(v) for k, v in times.items()}
            fps = {k: args.frames / v for k, v in med.items()}
            width = round(height * 16 / 9 / 2) * 2
            spent = " ".join(
                f"{stages.get(k, 0.0):.2f}"
                for k in ("decode", "track", "prepare", "render", "encode")
            )
            cpu_ratio = med["pass cpu"] / med["plain cpu"]
            serial = "-" if args.no_serial else f"{fps['serial']:.1f}"
            print(
                f"{width:>5}x{height:<4} {fps['plain']:7.1f} {fps['video']:7.1f} "
                f"{fps['pass']:7.1f} {serial:>7} {med['video'] / med['plain']:6.2f} "
                f"{med['pass'] / med['plain']:10.2f} {cpu_ratio:5.2f}   {spent}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())

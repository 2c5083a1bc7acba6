"""``elasticgl animate``: a video of the face moving into expressions."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from elasticgl.apps.cli.common import (
    SAMPLE_IMAGE,
    Subparsers,
    face_index,
    open_renderer,
    warn,
)
from elasticgl.errors import UserError
from elasticgl.face.presets import preset_input_files
from elasticgl.resources import data_dir

_ANIMATE_SHAPE_FLAGS = ("duration", "ease", "loop", "hold", "intensity")


def add_parser(sub: Subparsers) -> None:
    """Add the ``animate`` subcommand to ``sub``."""
    from elasticgl.io.timeline import EASINGS, LOOP_MODES

    p = sub.add_parser(
        "animate",
        help="render a video of the face moving into one or more expressions",
        description=(
            "Render a video of IMAGE going from neutral into the expression of each --preset "
            "in turn (or along a --timeline file): every frame scales each preset's d0 and "
            "detail strength by its weight at that instant and renders their union "
            "(docs/method.md E6). With no IMAGE: the bundled sample portrait. OUT's extension "
            "picks the format. OUT is written to a temporary file beside it and renamed when "
            "complete: an error or an interruption (Ctrl-C, SIGTERM) leaves neither a partial "
            "output nor a temporary file, and an existing OUT is replaced only by a complete "
            "new one."
        ),
    )
    p.add_argument("image", nargs="?", type=Path, help="input photo (PNG, JPEG, WebP, TIFF)")
    p.add_argument(
        "--preset",
        dest="presets",
        action="append",
        metavar="NAME|FILE",
        help="an expression preset (a bundled name such as 'happy', or a .toml file); "
        "repeat for a sequence: neutral -> first -> second ...",
    )
    p.add_argument(
        "--timeline",
        type=Path,
        metavar="FILE",
        help="a timeline TOML file ([[key]] tables with t, preset, intensity, ease) "
        "instead of --preset and the options that shape it",
    )
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="seconds from neutral to the last preset, hold included "
        "(ping-pong: the whole round trip; default 2)",
    )
    p.add_argument(
        "--fps", type=float, metavar="N", help="frames per second (default: the timeline's, or 24)"
    )
    p.add_argument(
        "--ease",
        metavar="E",
        help=f"easing curve into each preset: {', '.join(EASINGS)} (default smoothstep)",
    )
    p.add_argument(
        "--loop",
        metavar="MODE",
        help=f"{', '.join(LOOP_MODES)} (default once); GIF, WebP and APNG outputs "
        "play forever unless it is once",
    )
    p.add_argument(
        "--hold", type=float, metavar="S", help="seconds held on the last preset (default 0)"
    )
    p.add_argument(
        "--intensity", type=float, metavar="S", help="intensity of every preset (default 1)"
    )
    p.add_argument(
        "--landmarks",
        type=Path,
        metavar="FILE",
        help="the face's 68 landmarks (JSON or CK+ text); default: bundled for the sample, "
        "else detected (needs the elasticgl[landmarks] extra)",
    )
    p.add_argument(
        "--face", type=face_index, default=0, metavar="N", help="which detected face (default 0)"
    )
    p.add_argument("--no-detail", action="store_true", help="skip the presets' detail pass")
    p.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="OUT",
        help="output: .mp4 (H.264) or .webm (VP9), which need pip install 'elasticgl[video]'; "
        ".gif; .webp; .apng or .png (animated); or a folder (a path ending in /) for "
        "numbered PNG frames",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``elasticgl animate``; returns the exit status (SIGTERM: see ``cli.main``)."""
    return _animate(args)


def _animate_timeline(args: argparse.Namespace):  # -> Timeline (imported lazily)
    from elasticgl.face.presets import bundled_preset_names
    from elasticgl.io.timeline import MAX_SECONDS, Timeline, load_timeline

    if args.timeline is not None:
        if args.presets:
            raise UserError("give --preset or --timeline, not both")
        given = [f"--{n}" for n in _ANIMATE_SHAPE_FLAGS if getattr(args, n) is not None]
        if given:
            raise UserError(
                f"{' and '.join(given)} shape the timeline --preset builds; "
                f"{args.timeline} sets its own"
            )
        return load_timeline(args.timeline)
    if not args.presets:
        raise UserError(
            f"give --preset NAME (bundled: {', '.join(bundled_preset_names())}) or --timeline FILE"
        )
    duration = 2.0 if args.duration is None else args.duration
    if not (math.isfinite(duration) and 0 < duration <= 2 * MAX_SECONDS):
        raise UserError(
            f"--duration must be a finite number of seconds > 0 and <= {2 * MAX_SECONDS:g}, "
            f"got {duration:g}"
        )
    return Timeline.from_presets(
        args.presets,
        duration=duration,
        ease=args.ease or "smoothstep",
        loop=args.loop or "once",
        hold=0.0 if args.hold is None else args.hold,
        intensity=1.0 if args.intensity is None else args.intensity,
    )


def _animate(args: argparse.Namespace) -> int:
    from elasticgl.animate import DEFAULT_FPS, frames, key_folds, place_presets, write_frames
    from elasticgl.face.landmarks import landmarks_for_image
    from elasticgl.io.images import check_not_input, read_image
    from elasticgl.io.timeline import NEUTRAL, check_fps
    from elasticgl.io.video import open_video

    timeline = _animate_timeline(args)
    fps = args.fps if args.fps is not None else (timeline.fps or DEFAULT_FPS)
    check_fps(fps, name="--fps")
    count = timeline.frame_count(fps)
    image_path: Path = args.image or data_dir() / SAMPLE_IMAGE
    check_not_input(
        args.output,
        image_path,
        args.timeline,
        args.landmarks,
        *preset_input_files(*(p for p in timeline.presets if p != NEUTRAL)),
    )
    # The output is checked (extension, folder, PyAV) and its temporary made first; leaving
    # this block by an error or an interruption removes the temporary.
    with open_video(args.output, fps=fps, loop=timeline.loop != "once") as writer:
        image = read_image(image_path)
        points = landmarks_for_image(image_path, image, landmarks=args.landmarks, face=args.face)
        placed = place_presets(
            timeline.presets, points, detail=not args.no_detail, image_path=image_path
        )
        for note in dict.fromkeys(n for p in placed.values() for n in p.notes):
            warn(note)
        with open_renderer() as renderer:
            # the cheap limit first: a frame renders the vectors of at most two keys' presets
            counts = {name: len(p.controls) for name, p in placed.items()}
            keys = timeline.keys
            most = max(
                counts.get(a.preset, 0) + (counts.get(b.preset, 0) if b.preset != a.preset else 0)
                for a, b in zip(keys, keys[1:] + keys[-1:], strict=True)
            )
            if most > renderer.capacity:
                raise UserError(
                    f"{image_path}: a frame needs {most} control vectors; they do not fit this "
                    f"GPU's uniform block ({renderer.capacity} at most, from "
                    "GL_MAX_UNIFORM_BLOCK_SIZE)"
                )
            for t, preset, report, controls in key_folds(timeline, placed, image.shape[:2]):
                warn(f"at t = {t:g} s ({preset}): {report.describe(controls)}")
            try:
                stream = frames(
                    image,
                    timeline,
                    fps=fps,
                    presets=placed,
                    renderer=renderer,
                    image_path=image_path,
                )
                write_frames(writer, stream, total=count, label=Path(args.output).name)
            except UserError as exc:
                raise UserError(f"{image_path}: {exc}") from None
    return 0

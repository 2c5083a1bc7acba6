"""``elasticgl animate``: a video of the face moving into expressions."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from elasticgl.apps.cli.common import (
    add_detail_mode_option,
    add_protect_options,
    protect_picture,
    CREASES_HELP,
    SAMPLE_IMAGE,
    Subparsers,
    add_au_option,
    add_mouth_options,
    add_quiet,
    crease_strength,
    face_index,
    note,
    open_renderer,
    warn,
    wrote,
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
    add_au_option(p)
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
    add_detail_mode_option(p)
    p.add_argument("--creases", type=crease_strength, default=1.0, metavar="S", help=CREASES_HELP)
    add_mouth_options(p, landmarks=False)
    p.add_argument(
        "--quality",
        type=_quality,
        default=None,
        metavar="Q",
        help="0-100: WebP is lossy at quality Q (default 80); MP4 / WebM get the crf Q maps "
        "to (default 80: crf 18 / 24); GIF: the palette size (default 255 colours); APNG "
        "and PNG frames stay lossless",
    )
    p.add_argument(
        "--scale",
        type=_scale,
        default=None,
        metavar="S",
        help="scale the frames by S (e.g. 0.5); the photo is resampled before rendering",
    )
    p.add_argument(
        "--size",
        type=_size,
        default=None,
        metavar="WxH",
        help="frame size in pixels: WxH (cut to that aspect around the face, then scaled), "
        "W or xH (the other side keeps the aspect)",
    )
    p.add_argument(
        "--crop",
        choices=("face",),
        default=None,
        help="face: frame a square around the face (its landmarks, with a margin), before "
        "--scale / --size",
    )
    p.add_argument(
        "--dither",
        choices=("none", "ordered", "fs"),
        default=None,
        help="GIF dithering over the clip's one palette: ordered (default; a still "
        "background stays byte-identical, so small files), fs (Floyd-Steinberg: finer, "
        "larger, shimmers), none (bands on smooth skin)",
    )
    p.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="OUT",
        help="output: .mp4 (H.264) or .webm (VP9), which need pip install 'elasticgl[video]'; "
        ".gif; .webp; .apng or .png (animated); or a folder (a path ending in /) for "
        "numbered PNG frames",
    )
    add_protect_options(p)
    add_quiet(p)
    p.set_defaults(func=run)


def _quality(text: str) -> int:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number from 0 to 100, got {text!r}") from None
    if not (math.isfinite(value) and 0 <= value <= 100):
        raise argparse.ArgumentTypeError(f"must be from 0 to 100, got {text!r}")
    return round(value)


def _scale(text: str) -> float:
    from elasticgl.face.framing import MAX_SCALE

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (math.isfinite(value) and 0 < value <= MAX_SCALE):
        raise argparse.ArgumentTypeError(f"must be > 0 and <= {MAX_SCALE:g}, got {text!r}")
    return value


def _size(text: str) -> tuple[int | None, int | None]:
    from elasticgl.face.framing import parse_size

    try:
        return parse_size(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    """Run ``elasticgl animate``; returns the exit status (SIGTERM: see ``command.main``)."""
    return _animate(args)


def _unit_presets(args: argparse.Namespace) -> dict[str, Any]:
    """``--au`` on animate: name -> Preset of each step, the units on top of each --preset
    (or alone, one step); empty without --au. A timeline keys units by name instead
    (``preset = "AU12"``)."""
    if not args.au:
        return {}
    from elasticgl.face.action_units import format_units, parse_units
    from elasticgl.face.presets import load_preset
    from elasticgl.face.unit_expressions import with_units

    codes = format_units(parse_units(args.au))
    if not args.presets:
        return {f"AU{codes}": with_units(None, args.au)}
    return {f"{p}+AU{codes}": with_units(load_preset(p), args.au) for p in args.presets}


def _animate_timeline(args: argparse.Namespace, steps: Sequence[str]):  # -> Timeline
    from elasticgl.face.presets import bundled_preset_names
    from elasticgl.io.timeline import MAX_SECONDS, Timeline, load_timeline

    if args.timeline is not None:
        if args.presets or args.au:
            raise UserError(
                "give --preset/--au or --timeline, not both (a timeline keys units by name: "
                'preset = "AU12")'
            )
        given = [f"--{n}" for n in _ANIMATE_SHAPE_FLAGS if getattr(args, n) is not None]
        if given:
            verb = "shapes" if len(given) == 1 else "shape"
            raise UserError(
                f"{' and '.join(given)} {verb} the timeline that --preset builds; "
                f"--timeline {args.timeline} sets its own"
            )
        return load_timeline(args.timeline)
    if not steps:
        raise UserError(
            f"give --preset NAME (bundled: {', '.join(bundled_preset_names())}), --au UNIT "
            "or --timeline FILE"
        )
    duration = 2.0 if args.duration is None else args.duration
    if not (math.isfinite(duration) and 0 < duration <= 2 * MAX_SECONDS):
        raise UserError(
            f"--duration must be a finite number of seconds > 0 and <= {2 * MAX_SECONDS:g}, "
            f"got {duration:g}"
        )
    return Timeline.from_presets(
        list(steps),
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

    units = _unit_presets(args)
    timeline = _animate_timeline(args, list(units) or args.presets or [])
    fps = args.fps if args.fps is not None else (timeline.fps or DEFAULT_FPS)
    check_fps(fps, name="--fps")
    count = timeline.frame_count(fps)
    image_path: Path = args.image or data_dir() / SAMPLE_IMAGE
    check_not_input(
        args.output,
        image_path,
        args.timeline,
        args.landmarks,
        *preset_input_files(
            *(p for p in (args.presets or timeline.presets) if p != NEUTRAL and p not in units)
        ),
    )
    # The output is checked (extension, folder, PyAV) and its temporary made first; leaving
    # this block by an error or an interruption removes the temporary.
    if args.scale is not None and args.size is not None:
        raise UserError("give --scale S or --size WxH, not both")
    quality = args.quality
    if quality is None and Path(args.output).suffix.lower() == ".webp":
        from elasticgl.io.video import DEFAULT_QUALITY

        quality = DEFAULT_QUALITY  # lossy: a lossless WebP of a portrait is tens of MB
    with open_video(
        args.output,
        fps=fps,
        loop=timeline.loop != "once",
        quality=quality,
        dither=args.dither,
    ) as writer:
        if args.dither is not None and writer.format != "gif":
            raise UserError(f"--dither is for .gif outputs, not {args.output}")
        image = read_image(image_path)
        protect = protect_picture(args.protect, image.shape)
        notes: list[str] = []
        points = landmarks_for_image(
            image_path, image, landmarks=args.landmarks, face=args.face, notes=notes
        )
        for text in notes:
            note(f"{image_path}: {text}")
        if args.crop is not None or args.scale is not None or args.size is not None:
            from elasticgl.face.framing import framing

            frame = framing(
                image.shape, faces=[points], crop=args.crop, scale=args.scale, size=args.size
            )
            if not frame.identity:
                image = frame.image(image)
                points = frame.points(points)
                if protect is not None:  # cut and scaled as the photo is
                    protect = frame.image(protect)
        from elasticgl.expression import mouth_mode

        mouth = mouth_mode(args.mouth)
        if mouth == "photo":
            raise UserError(
                "animate --mouth takes auto, closed, procedural or donor:NAME (a photo's "
                "interior is for render and batch)"
            )
        placed = place_presets(
            timeline.presets,
            points,
            presets=units,
            detail=not args.no_detail,
            detail_mode=args.detail_mode,
            image_path=image_path,
            shape=image.shape,
            mouth=mouth,
        )
        for message in dict.fromkeys(n for p in placed.values() for n in p.notes):
            warn(message)
        mobility = _animation_mobility(args, timeline, placed, points, image, protect)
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
            for t, preset, report, controls in key_folds(
                timeline, placed, image.shape[:2], mobility=mobility
            ):
                what = f"at t = {t:g} s ({preset}): {report.describe(controls)}"
                if not args.allow_folds:
                    raise UserError(
                        f"{image_path}: {what}; the frames would smear there: weaken it, or "
                        "give --allow-folds to render it anyway"
                    )
                warn(what)
            try:
                if writer.format == "gif":  # one palette for the clip: a first, sampled pass
                    from elasticgl.animate import sample_frames
                    from elasticgl.io.video import clip_palette

                    samples = sample_frames(
                        image,
                        timeline,
                        fps=fps,
                        landmarks=points,
                        presets=placed,
                        renderer=renderer,
                        mouth=mouth,
                        mobility=mobility,
                        creases=args.creases,
                    )
                    colors = min(255, writer.colors)  # type: ignore[attr-defined]
                    writer.set_palette(clip_palette(samples, colors=colors))  # type: ignore[attr-defined]
                    del samples
                stream = frames(
                    image,
                    timeline,
                    fps=fps,
                    landmarks=points,
                    presets=placed,
                    renderer=renderer,
                    image_path=image_path,
                    mouth=mouth,
                    mobility=mobility,
                    creases=args.creases,
                )
                written = write_frames(
                    writer,
                    stream,
                    total=count,
                    label=Path(args.output).name,
                    progress=False if args.quiet else None,
                )
            except UserError as exc:
                raise UserError(f"{image_path}: {exc}") from None
    wrote(args, Path(args.output), shape=image.shape, frames=written)
    return 0


def _animation_mobility(
    args: argparse.Namespace,
    timeline: Any,
    placed: dict[str, Any],
    points: Any,
    image: Any,
    protect: Any,
) -> Any:
    """One mobility field for every frame (docs/method.md 4.12): the ``--protect`` mask and
    the face's fade, as wide as the strongest key needs (a field per frame would flicker),
    its side vectors and jaw drop included."""
    from elasticgl.core.controls import scale_controls
    from elasticgl.expression import mobility_field, mouth_mode

    strongest = max((abs(k.intensity) for k in timeline.keys), default=1.0)
    every = [c for p in placed.values() for c in p.controls]
    controls = scale_controls(every, strongest) if every and strongest > 0 else ()
    faces = () if args.no_fade else (points,)
    # a clip whose lips part: its jaw drops move the face too (its side vectors are placed)
    opening = mouth_mode(args.mouth) != "closed"
    jaw = strongest * max((p.jaw for p in placed.values()), default=0.0) if opening else 0.0
    mobility, _label = mobility_field(protect, faces, image.shape[:2], controls, jaw=jaw)
    return mobility

"""``elasticgl video``: apply an expression to the faces of a video clip, keeping its sound."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Literal

from elasticgl.apps.cli.common import (
    CREASES_HELP,
    Subparsers,
    add_au_option,
    add_mouth_options,
    add_protect_options,
    add_quiet,
    crease_strength,
    face_choice,
    field_step,
    nonnegative_float,
    note,
    open_renderer,
    protect_picture,
    steps,
    warn,
    wrote,
)
from elasticgl.errors import UserError


def add_parser(sub: Subparsers) -> None:
    """Add the ``video`` subcommand to ``sub``."""
    from elasticgl.io.clip import containers

    p = sub.add_parser(
        "video",
        help="apply an expression to the faces of a video clip (its sound kept)",
        description=(
            "Follow the faces of the clip IN (full detection on the first frame, after a cut "
            "and where tracking is lost; the shape predictor in the last face box otherwise), "
            "smooth their landmarks over time, place the expression (and choose its detail, "
            "mouth and crease layers) once per shot and carry it with the head, decoding the "
            "clip once, and write OUT: the same frame count, size, frame rate and "
            "timestamps, the audio streams copied as they are. Frames with no face pass "
            "unchanged. OUT is written to a temporary file and renamed when complete: an "
            "error or Ctrl-C leaves nothing behind."
        ),
    )
    p.add_argument("input", type=Path, metavar="IN", help="the input clip (anything FFmpeg reads)")
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        required=True,
        metavar="OUT",
        help=f"the output clip ({containers()})",
    )
    p.add_argument(
        "--preset", metavar="NAME|FILE", help="an expression preset (bundled name or .toml)"
    )
    add_au_option(p)
    p.add_argument(
        "--controls",
        type=Path,
        metavar="SCENE.toml",
        help="a scene's [[control]] vectors, in the pixels of the clip's first frame with a "
        "face; they move with the head",
    )
    p.add_argument(
        "--intensity",
        type=nonnegative_float,
        default=None,
        metavar="S",
        help="the expression's strength (default 1; 0 leaves the clip as it is)",
    )
    p.add_argument(
        "--timeline",
        type=Path,
        metavar="T.toml",
        help="a timeline file ([[key]] tables with t, preset, intensity, ease): which "
        "presets, how strong, at each time of the clip (seconds from its first frame); "
        "instead of --preset / --au / --controls and --intensity",
    )
    p.add_argument(
        "--face",
        type=face_choice,
        default=0,
        metavar="N|all",
        help="which face, largest first at each detection (default 0), or 'all'",
    )
    add_mouth_options(p)
    p.add_argument("--creases", type=crease_strength, default=1.0, metavar="S", help=CREASES_HELP)
    p.add_argument(
        "--no-detail",
        action="store_true",
        help="skip the preset's detail layer (chosen, prepared and scaled once per shot, "
        "then moved with the head)",
    )
    p.add_argument(
        "--no-smooth",
        action="store_true",
        help="use each frame's raw landmarks (no forward-backward smoothing over time)",
    )
    add_protect_options(p, size="the clip's frame size")
    p.add_argument(
        "--quality",
        type=int,
        default=None,
        metavar="Q",
        help="encoder quality 0-100 (default 80: H.264 crf 18, VP9 crf 24)",
    )
    p.add_argument(
        "--lossless", action="store_true", help="encode without loss (H.264 RGB / VP9 lossless)"
    )
    p.add_argument("--iterations", type=steps, default=None, help="Newton steps, as for render")
    p.add_argument(
        "--field-step",
        type=field_step,
        default="auto",
        metavar="PX|auto|exact",
        help="force-field grid spacing, as for render",
    )
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="draw progress bars (default: when stderr is a terminal)",
    )
    add_quiet(p)
    p.set_defaults(func=run)


def _check(args: argparse.Namespace) -> None:
    given = [name for name in ("preset", "controls", "timeline") if getattr(args, name)]
    if args.au and args.controls is not None:
        raise UserError("--au places action units on the landmarks: not with --controls")
    if args.au and args.timeline is not None:
        raise UserError(
            "give --preset/--au or --timeline, not both (a timeline keys units by name: "
            'preset = "AU12")'
        )
    if not given and not args.au:
        raise UserError(
            f"{args.input}: nothing to apply: give --preset NAME, --au UNIT, --controls "
            "SCENE.toml or --timeline T.toml"
        )
    if len(given) > 1:
        raise UserError(f"give one of --preset, --controls, --timeline, not {' and '.join(given)}")
    if args.au:  # said before the clip is tracked, in render's words
        from elasticgl.face.action_units import parse_units

        parse_units(args.au)
    if args.timeline is not None and args.intensity is not None:
        raise UserError("--intensity is the timeline's own: give --timeline or --intensity")
    if args.quality is not None and not 0 <= args.quality <= 100:
        raise UserError(f"--quality must be from 0 to 100, got {args.quality}")
    if args.quality is not None and args.lossless:
        raise UserError("give --quality or --lossless, not both")
    from elasticgl.face.mouth_spec import check_mouth_mode

    check_mouth_mode(args.mouth, where="--mouth")
    named = args.mouth in ("auto", "closed", "procedural") or args.mouth.startswith("donor:")
    if args.mouth_landmarks is not None and named:
        raise UserError(
            "--mouth-landmarks gives the --mouth PHOTO's points: it needs --mouth PHOTO"
        )
    if not named:  # read before the clip is decoded; its landmarks found once
        from elasticgl.face.mouth import read_mouth_photo

        args.mouth_landmarks = read_mouth_photo(args.mouth, args.mouth_landmarks)[1]


def _crf(args: argparse.Namespace) -> int | None:
    if args.quality is None:
        return None
    from elasticgl.io.video import crf_for

    return crf_for("webm" if args.output.suffix.lower() == ".webm" else "mp4", args.quality)


def _expression(
    args: argparse.Namespace, shape: tuple[int, int], shown: list[str], protect: Any
) -> tuple[Any, list[Path]]:
    """(ClipExpression, the files it reads) for the options; scene vectors get their reference
    face later (:func:`_scene_expression`). Each segment's expression is built by the
    expression builder (:func:`elasticgl.expression.build_expression`), once per segment."""
    from elasticgl.face.presets import load_preset, preset_input_files
    from elasticgl.io.timeline import NEUTRAL, load_timeline
    from elasticgl.jobs.clip_plan import ClipExpression

    # (the points' values, name) -> Expression: keyed by value, not id(), as each segment
    # hands a fresh view whose id can be a freed view's
    built_for: dict[tuple[bytes, str], Any] = {}
    fields: dict[bytes, Any] = {}  # the points' values -> (fixed, face) mobility fields
    units = tuple(args.au or ())

    def build(points: Any, name: str, preset: Any) -> Any:
        import numpy as np

        from elasticgl.expression import ExpressionRequest, build_expression

        key = (np.asarray(points, dtype=np.float64).tobytes(), name)
        if key not in built_for:
            built_for.clear()  # one segment at a time: place() and detail() share it
            request = ExpressionRequest(
                presets=() if preset is None else ((preset, 1.0),),
                action_units=units,
                faces=(points,),
                use_detail=not args.no_detail,
                mouth=args.mouth,
                mouth_landmarks=args.mouth_landmarks,
                protect_face=False,  # the segment's field is made once, at its strongest
                creases=args.creases,
            )
            built_for[key] = build_expression(request, shape=shape)
        return built_for[key]

    def placer(presets: dict[str, Any], strongest: float) -> Any:
        def place(points: Any) -> dict[str, Any]:
            parts, every, origin, mouth = {}, [], "", None
            for name, preset in presets.items():
                built = build(points, name, preset)
                _say(built.messages, shown)
                parts[name] = built.controls
                every += built.controls
                origin = origin or built.origin
                mouth = mouth or built.mouth
            fields.clear()
            fields[_key(points)] = _segment_mobility(
                args, protect, points, shape, every, strongest, mouth
            )
            _check_folds(args, origin, every, shape, strongest, fields[_key(points)], shown, mouth)
            return parts

        return place

    def mobility(points: Any) -> tuple[Any, Any]:
        return fields.get(_key(points), (None, None))

    def detailer(presets: dict[str, Any]) -> Any:
        def detail(points: Any) -> dict[str, Any]:
            out = {}
            for name, preset in presets.items():
                spec = build(points, name, preset).detail
                if spec is not None and getattr(spec, "transfer", "bands") != "bands":
                    import dataclasses  # a ratio layer is not moved with the head: bands

                    _say((("note", f"{name}: the detail layer is carried as bands"),), shown)
                    spec = dataclasses.replace(spec, transfer="bands")
                if spec is not None:
                    out[name] = spec
            return out

        return None if args.no_detail else detail

    def layer(presets: dict[str, Any], what: str) -> Any:
        def one(points: Any) -> dict[str, Any]:
            out = {}
            for name, preset in presets.items():
                value = getattr(build(points, name, preset), what)
                if value is not None:
                    out[name] = value
            return out

        return one

    def expression(presets: dict[str, Any], strongest: float, weights: Any) -> Any:
        return ClipExpression(
            placer(presets, strongest),
            weights,
            detailer(presets),
            mobility,
            mouth=None if args.mouth == "closed" else layer(presets, "mouth"),
            creases=None if args.creases == 0 else layer(presets, "creases"),
        )

    if args.timeline is not None:
        timeline = load_timeline(args.timeline)
        presets = {n: load_preset(n) for n in timeline.presets if n != NEUTRAL}
        files = [args.timeline]
        for name in presets:
            files += list(preset_input_files(name))
        strongest = max((abs(k.intensity) for k in timeline.keys), default=0.0)
        return expression(presets, strongest, timeline.weights), files
    strength = 1.0 if args.intensity is None else float(args.intensity)
    if args.preset is not None or units:
        preset = None if args.preset is None else load_preset(args.preset)
        files = [] if args.preset is None else list(preset_input_files(args.preset))
        return expression({"preset": preset}, strength, lambda _t: {"preset": strength}), files
    return None, [args.controls]


def _key(points: Any) -> bytes:
    """A segment's first landmarks as a key (by value: each segment hands a fresh view, whose
    id() can be a freed view's)."""
    import numpy as np

    return np.asarray(points, dtype=np.float64).tobytes()


def _segment_mobility(
    args: argparse.Namespace,
    protect: Any,
    points: Any,
    shape: tuple[int, int],
    controls: Any,
    strength: float,
    mouth: Any = None,
) -> tuple[Any, Any]:
    """A segment's (protect mask's field, face's fade) on its first frame (docs/method.md
    4.12), each None where it protects nothing: as wide as the segment's strongest frame
    needs (one field per segment: a field per frame would flicker), by the expression
    builder's :func:`~elasticgl.expression.mobility_field`. The mask's stays where it is
    in the frame; the fade moves with the head (:func:`elasticgl.jobs.clip.plan_clip`)."""
    from elasticgl.core.controls import scale_controls
    from elasticgl.expression import face_motion, mobility_field

    if not (controls or mouth is not None) or strength <= 0:
        return None, None
    # the mouth's sides and its jaw move the face too: the fade is as wide as they need
    layer = None if mouth is None else mouth.scaled(strength)
    moving, jaw = face_motion(scale_controls(controls, strength), layer)
    fixed = mobility_field(protect, (), shape, moving, jaw=jaw)[0] if protect is not None else None
    face = None if args.no_fade else mobility_field(None, (points,), shape, moving, jaw=jaw)[0]
    return fixed, face


def _check_folds(
    args: argparse.Namespace,
    origin: str,
    controls: Any,
    shape: tuple[int, int],
    strength: float,
    fields: tuple[Any, Any],
    shown: list[str],
    mouth: Any = None,
) -> None:
    """The fold check of a segment's expression at the strongest ``strength`` the clip asks
    of it, with its mobility on its first frame (once per segment): refused unless
    --allow-folds, as ``render`` refuses a still; with it, warned once per clip."""
    if strength == 0 or not controls or ("folds" in shown and args.allow_folds):
        return
    from elasticgl.apps.cli.common import fold_refusal
    from elasticgl.core.controls import scale_controls
    from elasticgl.core.folds import FOLD_STEP, FOLDS
    from elasticgl.face.protect import combine

    import numpy as np

    fixed, face = fields
    mobility = combine(fixed, face)
    if mobility is not None and bool(np.all(mobility == 1.0)):
        mobility = None
    scaled = scale_controls(controls, strength)
    report = FOLDS.check(scaled, shape, step=FOLD_STEP, mobility=mobility)
    if report.folds:
        if not args.allow_folds:
            raise fold_refusal(origin, report, scaled)
        shown.append("folds")
        warn(f"{origin}: {report.describe(scaled)}")
        return
    if mouth is None:
        return
    from elasticgl.core.mouth import find_side_folds

    sides = find_side_folds(
        scaled, mouth.scaled(strength), shape, step=FOLD_STEP, mobility=mobility
    )
    if sides.folds:  # as render says it (check_expression)
        if not args.allow_folds:
            raise UserError(
                f"{origin}: {sides.describe()}; the render would smear there: weaken it "
                "(--intensity), or give --allow-folds to render it anyway"
            )
        shown.append("folds")
        warn(f"{origin}: {sides.describe()}")


def _say(messages: Any, shown: list[str]) -> None:
    """Print the builder's warnings and notes, each once for the whole clip."""
    for level, text in messages:
        if text not in shown:
            shown.append(text)
            (warn if level == "warning" else note)(text)


def _scene_expression(
    args: argparse.Namespace,
    scene: Any,
    shape: tuple[int, int],
    shown: list[str],
    protect: Any,
) -> Any:
    """The --controls ``scene`` (parsed before the clip is decoded) as a ClipExpression:
    its vectors are pixels of the clip's first frame with a face, and belong to the face
    they were written for there (the one nearest to them, :func:`owner_of`): they are
    carried by that face's motion and no other face gets them (with ``--face all`` too).
    Its protect mask (--protect, or the scene's own ``protect``) stays where it is in the
    frame; a scene's pixel vectors get no face fade (as for a still)."""
    from elasticgl.expression import ExpressionRequest, build_expression
    from elasticgl.face.track import head_motion, moved_controls
    from elasticgl.jobs.clip_plan import ClipExpression

    strength = 1.0 if args.intensity is None else float(args.intensity)
    mask = protect if protect is not None else scene.protect
    fields: dict[bytes, Any] = {}  # the points' values -> (fixed, None)
    reference: list[Any] = []  # the owner's landmarks on the first frame with a face

    def owner(faces: Any) -> int:
        index = owner_of(scene.controls, faces)
        reference.append(faces[index])
        return index

    def place(points: Any) -> dict[str, Any]:
        moved = moved_controls(scene.controls, head_motion(reference[0], points))
        request = ExpressionRequest(scene=scene, scene_controls=moved, use_detail=False)
        built = build_expression(request, shape=shape)
        _say(built.messages, shown)
        fixed = None
        if mask is not None and built.controls and strength > 0:
            from elasticgl.core.controls import scale_controls
            from elasticgl.expression import mobility_field

            fixed = mobility_field(mask, (), shape, scale_controls(built.controls, strength))[0]
        fields.clear()
        fields[_key(points)] = (fixed, None)
        _check_folds(args, built.origin, built.controls, shape, strength, (fixed, None), shown)
        return {"scene": built.controls}

    def mobility(points: Any) -> tuple[Any, Any]:
        return fields.get(_key(points), (None, None))

    return ClipExpression(place, lambda _t: {"scene": strength}, mobility=mobility, owner=owner)


def owner_of(controls: Any, faces: Any) -> int:
    """Which of ``faces`` ((68, 2) landmarks each) pixel ``controls`` were written for: the
    face whose landmarks' mean is nearest to the vectors' mean point, in each face's own
    interocular distances (a vector placed on a face lies within about one of its centre)."""
    import numpy as np

    from elasticgl.face.frame import interocular_distance

    if not controls or len(faces) == 1:
        return 0
    centre = np.mean([[c.x, c.y] for c in controls], axis=0)
    distances = [
        float(np.hypot(*(np.asarray(f).mean(axis=0) - centre)))
        / max(interocular_distance(np.asarray(f)), 1e-9)
        for f in faces
    ]
    return int(np.argmin(distances))


def run(args: argparse.Namespace) -> int:
    """Run ``elasticgl video``; returns the exit status."""
    from elasticgl.face.landmarks import ALL_FACES
    from elasticgl.face.track import DlibDetector, FaceTracker
    from elasticgl.io.clip import CONTAINERS, check_clip_output, containers, probe_clip
    from elasticgl.io.images import check_not_input
    from elasticgl.io.scene import load_scene
    from elasticgl.jobs import clip

    _check(args)
    out: Path = args.output
    if out.suffix.lower() not in CONTAINERS:
        ext = out.suffix or "(none)"
        raise UserError(f"{out}: unknown video container {ext} (use {containers()})")
    if out.is_dir():
        raise UserError(f"{out}: is a folder; give a file name ({containers()})")
    if not (out.parent if str(out.parent) else Path(".")).is_dir():
        raise UserError(f"{out}: folder {out.parent} does not exist")
    shown: list[str] = []
    info = probe_clip(args.input)
    check_clip_output(out, args.input)
    shape = (info.height, info.width)
    protect = protect_picture(args.protect, shape, of="the clip's frames")
    expression, files = _expression(args, shape, shown, protect)
    mouth_photo = [] if args.mouth_landmarks is None else [Path(args.mouth)]
    check_not_input(
        out, args.input, *files, *mouth_photo, *([args.protect] if args.protect else [])
    )
    # every user file is read before the clip is decoded and before any GL
    if expression is None:
        scene = load_scene(args.controls)
        expression = _scene_expression(args, scene, shape, shown, protect)
    detector = DlibDetector()
    face: int | Literal["all"] = "all" if args.face == ALL_FACES else int(args.face)
    tracker = FaceTracker(detector, face=face)
    progress = args.progress if args.progress is not None else None
    with open_renderer() as renderer:
        report = clip.video_clip(
            args.input,
            out,
            expression,
            tracker,
            renderer=renderer,
            smooth=not args.no_smooth,
            crf=_crf(args),
            lossless=args.lossless,
            iterations=args.iterations,
            field_step=args.field_step,
            progress=progress,
            label=out.name,
        )
    stats = tracker.stats
    if not args.quiet:
        sound = f"audio copied ({report.audio_packets} packets)" if info.audio else "no audio"
        note(
            f"{args.input}: {report.frames} frames ({info.width} x {info.height}, "
            f"{float(info.rate):.4g} fps): {report.rendered} rendered, {report.no_face} with no "
            f"face (unchanged), {report.unchanged} at strength 0 (unchanged); {stats.searches} "
            f"face searches, {stats.cuts} cuts, {stats.lost} tracking losses; {sound}; "
            f"{report.fps:.1f} fps"
        )
    wrote(args, out, shape=(info.height, info.width), frames=report.frames)
    if report.frames == 0:
        print(f"elasticgl: warning: {args.input}: no frames decoded", file=sys.stderr)
    return 0

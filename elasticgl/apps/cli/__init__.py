"""The ``elasticgl`` command line.

Every subcommand turns user errors (:class:`elasticgl.errors.UserError`) into one line on
stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from elasticgl import __version__
from elasticgl.errors import UserError
from elasticgl.resources import data_dir

#: The bundled sample portrait and its example scene.
SAMPLE_IMAGE = "hopper.jpg"
SAMPLE_SCENE = "hopper_smile.toml"


def _number(*, minimum: float, inclusive: bool) -> Callable[[str], float]:
    """An argparse type: a finite number > ``minimum`` (or >= when ``inclusive``)."""
    relation = ">=" if inclusive else ">"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
        ok = value >= minimum if inclusive else value > minimum
        if not (math.isfinite(value) and ok):
            raise argparse.ArgumentTypeError(
                f"must be a finite number {relation} {minimum:g}, got {text!r}"
            )
        return value

    return parse


_positive_float = _number(minimum=0.0, inclusive=False)
_nonnegative_float = _number(minimum=0.0, inclusive=True)


def _steps(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if not 0 <= value <= 64:
        raise argparse.ArgumentTypeError(f"must be between 0 and 64, got {value}")
    return value


def _face_index(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 (0 is the best-scoring face), got {value}")
    return value


def _field_step(text: str) -> float | str:
    if text in ("auto", "exact"):
        return text
    return _positive_float(text)


def open_renderer():  # type: ignore[no-untyped-def]
    """Make the headless renderer, turning a missing EGL/OpenGL into a one-line error."""
    from elasticgl.gpu.renderer import Renderer

    try:
        return Renderer()
    except RuntimeError as exc:
        raise UserError(str(exc)) from None


def _warn(message: str) -> None:
    print(f"elasticgl: warning: {message}", file=sys.stderr)


# --------------------------------------------------------------------------- render


def _add_render(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "render",
        help="warp a face photo by control vectors and write a still image",
        description=(
            "Warp IMAGE by the control vectors of a scene file (pixels) or of an expression "
            "preset placed on the face's landmarks, and write OUT. With no IMAGE: the bundled "
            "sample portrait (and, with neither --controls nor --preset, its example smile "
            "scene). OUT is written to a temporary file and renamed when complete; an input "
            "is never overwritten."
        ),
    )
    p.add_argument("image", nargs="?", type=Path, help="input photo (PNG, JPEG, WebP, TIFF)")
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        required=True,
        metavar="OUT.png",
        help="output image (.png, .jpg)",
    )
    p.add_argument(
        "--overlay",
        action="store_true",
        help="draw the controls on OUT (red control point, green direction point, sigma "
        "circle, as in the paper's Figure 1)",
    )
    p.add_argument(
        "--overlay-to",
        type=Path,
        metavar="PATH",
        help="draw the controls on the input photo and write that to PATH (OUT stays clean)",
    )
    _add_expression_options(p)
    p.set_defaults(func=_cmd_render)


def _add_expression_options(p: argparse.ArgumentParser) -> None:
    """The options that say which expression to render, shared by render and batch."""
    p.add_argument(
        "--controls",
        type=Path,
        metavar="SCENE.toml",
        help="scene file with [[control]] vectors in pixels",
    )
    p.add_argument(
        "--preset",
        metavar="NAME|FILE",
        help="an expression preset: a bundled name (see 'elasticgl presets') or a .toml "
        "file, placed on the face's 68 landmarks (not with --controls)",
    )
    p.add_argument(
        "--intensity",
        type=_nonnegative_float,
        default=1.0,
        metavar="S",
        help="expression intensity: scales every d0 and the detail strength (default 1; "
        "0 gives the input unchanged)",
    )
    p.add_argument(
        "--landmarks",
        type=Path,
        metavar="FILE",
        help="with --preset: the face's 68 landmarks (JSON or CK+ text); default: bundled "
        "for the sample faces, else detected (needs the elasticgl[landmarks] extra)",
    )
    p.add_argument(
        "--face",
        type=_face_index,
        default=0,
        metavar="N",
        help="with --preset: which detected face, by detection score (default 0, the best)",
    )
    p.add_argument(
        "--detail",
        type=Path,
        metavar="PHOTO",
        help="with --preset: an expressive photo to take the preset's detail regions from "
        "(its landmarks bundled or detected) instead of the preset's own",
    )
    p.add_argument(
        "--iterations",
        type=_steps,
        default=None,
        help="at most this many Newton steps of the exact inverse warp; each pixel stops at "
        "a 1e-3 px residual (default 8)",
    )
    p.add_argument(
        "--field-step",
        type=_field_step,
        default="auto",
        metavar="PX|auto|exact",
        help="spacing of the coarse force-field grid in pixels; 'exact' evaluates "
        "the force sum per pixel (default auto: bilinear error < 0.08 px)",
    )
    p.add_argument(
        "--no-detail",
        action="store_true",
        help="skip the scene's or preset's detail (the Laplacian-pyramid pass)",
    )
    p.add_argument(
        "--detail-strength",
        type=_nonnegative_float,
        default=None,
        metavar="S",
        help="override the detail strength of the scene or preset (0 = none, 1 = full)",
    )


def _cmd_render(args: argparse.Namespace) -> int:
    from elasticgl.io.images import check_not_input, check_output, read_image, write_image

    from elasticgl.io.scene import load_scene

    _check_expression_options(args)
    scene_path: Path | None = args.controls
    if scene_path is None and args.image is None and args.preset is None:
        scene_path = data_dir() / SAMPLE_SCENE
        args.controls = scene_path
    image_path: Path = args.image or data_dir() / SAMPLE_IMAGE
    if args.image is None and scene_path is not None:
        scene_image = load_scene(scene_path).image  # the photo the scene was made for
        if scene_image is not None:
            image_path = scene_image
    inputs = (image_path, scene_path, args.landmarks, args.detail)
    overlay_path: Path | None = args.overlay_to
    check_output(args.output)
    check_not_input(args.output, *inputs)
    if overlay_path is not None:
        check_output(overlay_path)
        check_not_input(overlay_path, *inputs)
        if overlay_path.resolve() == Path(args.output).resolve():
            raise UserError(f"{overlay_path}: --overlay-to and -o name the same file")
    image = read_image(image_path)
    controls, detail = _expression_for(args, image_path, image)
    for path in (args.output, overlay_path):
        if path is not None:
            check_not_input(path, *_detail_inputs(detail))
    with open_renderer() as renderer:
        result = _render_still(renderer, args, image_path, image, controls, detail)

    from elasticgl.io.overlay import draw_controls

    if args.overlay:
        result = draw_controls(result, controls, scale=1)
    write_image(args.output, result)
    if overlay_path is not None:
        write_image(overlay_path, draw_controls(image, controls))
    return 0


def _check_expression_options(args: argparse.Namespace) -> None:
    if args.preset is not None and args.controls is not None:
        raise UserError("give --controls SCENE or --preset NAME|FILE, not both")
    if args.preset is None:
        for flag in ("landmarks", "detail"):
            if getattr(args, flag) is not None:
                raise UserError(f"--{flag} needs --preset")
        if args.face != 0:
            raise UserError("--face needs --preset")


def _expression_for(args: argparse.Namespace, image_path: Path, image):  # type: ignore[no-untyped-def]
    """(controls, detail spec or None) that --controls or --preset give for this image."""
    from elasticgl.core.folds import find_folds
    from elasticgl.io.scene import load_scene

    detail = None
    if args.preset is not None:
        controls, detail, origin = _place_preset(args, image_path, image)
    else:
        scene = load_scene(args.controls) if args.controls is not None else None
        controls = scene.controls if scene is not None else ()
        origin = str(args.controls)
        if scene is None:
            _warn("no --controls or --preset given: the output equals the input")
        elif not args.no_detail:
            detail = scene.detail()
        if args.intensity != 1.0:
            controls = tuple(c.scaled(args.intensity) for c in controls)
            if detail is not None:
                detail = detail.with_strength(detail.strength * args.intensity)
    if detail is not None and args.detail_strength is not None:
        detail = detail.with_strength(args.detail_strength)
    report = find_folds(controls, image.shape[:2], step=2.0)
    if report.folds:
        _warn(f"{origin}: {report.describe(controls)}")
    return controls, detail


def _detail_inputs(detail) -> tuple[Path, ...]:  # type: ignore[no-untyped-def]
    """The files a detail spec reads (its source photo), to protect them from -o."""
    source = getattr(detail, "source", None)
    return (source,) if isinstance(source, Path) else ()


def _render_still(renderer, args, image_path, image, controls, detail):  # type: ignore[no-untyped-def]
    """Warp (and detail) one image with the renderer; errors name the image."""
    if len(controls) > renderer.capacity:
        raise UserError(
            f"{image_path}: {len(controls)} control vectors do not fit this GPU's uniform "
            f"block ({renderer.capacity} at most, from GL_MAX_UNIFORM_BLOCK_SIZE)"
        )
    try:
        if detail is not None:
            return renderer.render(
                image,
                controls,
                detail=detail,
                iterations=args.iterations,
                field_step=args.field_step,
            )
        return renderer.warp(
            image, controls, iterations=args.iterations, field_step=args.field_step
        )
    except UserError as exc:
        raise UserError(f"{image_path}: {exc}") from None


# --------------------------------------------------------------------------- batch


def _add_batch(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "batch",
        help="render one expression on many photos into a folder",
        description=(
            "Render the same scene or preset on every IMAGE, with one GPU context, into "
            "OUTDIR/<name><suffix>.<format>, with a progress bar. Each output is written "
            "to a temporary file and renamed when complete; inputs are never overwritten. "
            "A photo that fails (unreadable, no face found, ...) is reported on one line "
            "and skipped; the exit status is then 2."
        ),
    )
    p.add_argument("images", nargs="+", type=Path, metavar="IMAGE", help="input photos")
    p.add_argument(
        "-o", "--output", type=Path, required=True, metavar="OUTDIR", help="output folder"
    )
    p.add_argument(
        "--suffix", default="", help="added to each output's name, e.g. _happy (default none)"
    )
    p.add_argument(
        "--format", choices=("png", "jpg"), default="png", help="output format (default png)"
    )
    _add_expression_options(p)
    p.set_defaults(func=_cmd_batch)


def _cmd_batch(args: argparse.Namespace) -> int:
    from elasticgl.io.images import check_not_input, check_output, read_image, write_image
    from elasticgl.io.progress import ProgressBar

    _check_expression_options(args)
    if args.preset is not None and args.landmarks is not None and len(args.images) > 1:
        raise UserError("--landmarks gives one face's points; with several images leave it out")
    outdir: Path = args.output
    if outdir.exists() and not outdir.is_dir():
        raise UserError(f"{outdir}: not a folder (batch writes one file per image into -o)")
    if not outdir.exists():
        if not outdir.parent.is_dir():
            raise UserError(f"{outdir}: folder {outdir.parent} does not exist")
        outdir.mkdir()
    outputs: dict[Path, Path] = {}
    for image_path in args.images:
        out = outdir / f"{image_path.stem}{args.suffix}.{args.format}"
        if out in outputs:
            raise UserError(
                f"{image_path} and {outputs[out]} would both be written to {out}; "
                "rename one or render them separately"
            )
        check_output(out)
        check_not_input(out, image_path, args.controls, args.landmarks, args.detail)
        outputs[out] = image_path
    failures = 0
    with (
        open_renderer() as renderer,
        ProgressBar(len(outputs), label="batch", unit="images") as bar,
    ):
        for out, image_path in outputs.items():
            try:
                image = read_image(image_path)
                controls, detail = _expression_for(args, image_path, image)
                check_not_input(out, *_detail_inputs(detail))
                write_image(out, _render_still(renderer, args, image_path, image, controls, detail))
            except UserError as exc:
                failures += 1
                print(f"elasticgl: error: {exc}", file=sys.stderr)
            bar.update()
    if failures:
        print(
            f"elasticgl: {failures} of {len(outputs)} images failed; the others are in {outdir}",
            file=sys.stderr,
        )
        return UserError.exit_status
    return 0


def _place_preset(args: argparse.Namespace, image_path: Path, image):  # type: ignore[no-untyped-def]
    """(controls, detail spec or None, preset file) of ``--preset`` on the image's face."""
    from elasticgl.face.landmarks import landmarks_for_image
    from elasticgl.face.presets import load_preset

    preset = load_preset(args.preset)
    if args.face != 0 and args.landmarks is not None:
        raise UserError(f"--face {args.face} picks a detected face; not with --landmarks")
    points = landmarks_for_image(image_path, image, landmarks=args.landmarks, face=args.face)
    placed = preset.place(
        points,
        intensity=args.intensity,
        detail_photo=args.detail,
        image_path=image_path,
        use_detail=not args.no_detail,
    )
    for note in placed.notes:
        _warn(f"{preset.name}: {note}")
    return placed.controls, placed.detail, str(preset.path or preset.name)


# --------------------------------------------------------------------------- presets


def _add_presets(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "presets",
        help="list the bundled expression presets",
        description="List the bundled expression presets (name and description) that "
        "'elasticgl render --preset NAME' takes.",
    )
    p.set_defaults(func=_cmd_presets)


def _cmd_presets(args: argparse.Namespace) -> int:
    from elasticgl.face.presets import list_presets

    presets = list_presets()
    width = max((len(p.name) for p in presets), default=0)
    for preset in presets:
        print(f"{preset.name:<{width}}  {preset.description}")
    return 0


# --------------------------------------------------------------------------- landmarks


def _add_landmarks(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "landmarks",
        help="write (and draw) the 68 facial landmarks of a photo",
        description="Write the 68 landmarks (iBUG / Multi-PIE layout, pixels) that elasticgl "
        "uses for IMAGE as JSON: from --landmarks FILE, the bundled file of a sample face, or "
        "detection (needs pip install 'elasticgl[landmarks]'; its model's training data, "
        "iBUG 300-W, forbids commercial use).",
    )
    p.add_argument("image", type=Path, help="input photo (PNG, JPEG, WebP, TIFF)")
    p.add_argument(
        "-o", "--output", type=Path, required=True, metavar="POINTS.json", help="output JSON"
    )
    p.add_argument(
        "--overlay", type=Path, metavar="OUT.png", help="also draw the points on the image"
    )
    p.add_argument(
        "--face", type=_face_index, default=0, metavar="N", help="which detected face (default 0)"
    )
    p.add_argument(
        "--landmarks",
        type=Path,
        metavar="FILE",
        help="read the points from this file (JSON or CK+ text) instead of detecting them",
    )
    p.set_defaults(func=_cmd_landmarks)


def _cmd_landmarks(args: argparse.Namespace) -> int:
    from elasticgl.face.landmarks import landmarks_command

    landmarks_command(
        args.image, args.output, overlay=args.overlay, face=args.face, landmarks=args.landmarks
    )
    return 0


# --------------------------------------------------------------------------- preview


def _add_preview(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "preview",
        help="open a window that shows the warped face live and lets you edit the vectors",
        description=(
            "Show IMAGE warped by a preset or a scene in a window, rendered live on the GPU; "
            "drag the red points to move vectors and the green points to turn them, scroll "
            "for sigma (Shift: d0), double-click to add, Ctrl+S to save (H shows every "
            "shortcut). With no IMAGE: the bundled sample portrait with the happy preset. "
            "Needs a display; without one use 'elasticgl render' or 'elasticgl animate'."
        ),
    )
    p.add_argument("image", nargs="?", type=Path, help="input photo (PNG, JPEG, WebP, TIFF)")
    source = p.add_mutually_exclusive_group()
    source.add_argument(
        "--preset",
        metavar="NAME|FILE",
        help="an expression preset (a bundled name such as 'happy', or a .toml file), "
        "placed on the face's landmarks (default: happy)",
    )
    source.add_argument(
        "--controls",
        type=Path,
        metavar="SCENE.toml",
        help="a scene file with [[control]] vectors in pixels",
    )
    p.add_argument(
        "--landmarks",
        type=Path,
        metavar="FILE",
        help="with a preset: the face's 68 landmarks (JSON or CK+ text); default: bundled "
        "for the sample faces, else detected (needs the elasticgl[landmarks] extra)",
    )
    p.add_argument(
        "--size",
        type=_window_size,
        default=(1200, 760),
        metavar="WxH",
        help="window size in screen units (default 1200x760)",
    )
    p.set_defaults(func=_cmd_preview)


def _window_size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be WIDTHxHEIGHT, got {text!r}") from None
    if not (200 <= width <= 16384 and 150 <= height <= 16384):
        raise argparse.ArgumentTypeError(f"must be at least 200x150, got {text!r}")
    return (width, height)


def _cmd_preview(args: argparse.Namespace) -> int:
    import os

    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise UserError(_NO_DISPLAY.format(reason="no DISPLAY or WAYLAND_DISPLAY is set"))
    try:
        from elasticgl.apps.preview.window import open_preview
    except ImportError as exc:
        raise UserError(
            f"the preview window needs imgui-bundle and glfw ({exc}); "
            "install them with: pip install 'elasticgl[preview]'"
        ) from None
    options: dict[str, object] = {"size": args.size}
    if args.landmarks is not None:
        from elasticgl.face.landmarks import load_landmarks

        options["landmarks"] = load_landmarks(args.landmarks)
    window = open_preview(args.image, preset=args.preset, scene=args.controls, **options)
    window.run()
    return 0


_NO_DISPLAY = (
    "elasticgl preview needs a display ({reason}); without one, render headless with "
    "'elasticgl render IMAGE --controls SCENE -o OUT.png' or make a video with "
    "'elasticgl animate'"
)


# --------------------------------------------------------------------------- animate

_ANIMATE_SHAPE_FLAGS = ("duration", "ease", "loop", "hold", "intensity")


def _add_animate(sub: argparse._SubParsersAction) -> None:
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
        "--face", type=_face_index, default=0, metavar="N", help="which detected face (default 0)"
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
    p.set_defaults(func=_cmd_animate)


def _cmd_animate(args: argparse.Namespace) -> int:
    import signal

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    try:  # SIGTERM aborts the writer as Ctrl-C does: no partial output, no temporary
        previous = signal.signal(signal.SIGTERM, interrupt)
    except ValueError:  # not the main thread
        previous = None
    try:
        return _animate(args)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _animate_timeline(args: argparse.Namespace):  # -> Timeline (imported lazily)
    from elasticgl.face.presets import bundled_preset_names
    from elasticgl.io.timeline import Timeline, load_timeline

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
    if not (math.isfinite(duration) and duration > 0):
        raise UserError(f"--duration must be a finite number of seconds > 0, got {duration:g}")
    return Timeline.from_presets(
        args.presets,
        duration=duration,
        ease=args.ease or "smoothstep",
        loop=args.loop or "once",
        hold=0.0 if args.hold is None else args.hold,
        intensity=1.0 if args.intensity is None else args.intensity,
    )


def _animate(args: argparse.Namespace) -> int:
    from elasticgl.animate import DEFAULT_FPS, expression_at, frames, place_presets, write_frames
    from elasticgl.core.folds import find_folds
    from elasticgl.io.images import check_not_input, read_image
    from elasticgl.face.landmarks import landmarks_for_image
    from elasticgl.io.video import open_video

    timeline = _animate_timeline(args)
    fps = args.fps if args.fps is not None else (timeline.fps or DEFAULT_FPS)
    if not (math.isfinite(fps) and fps > 0):
        raise UserError(f"--fps must be a finite number > 0, got {fps:g}")
    count = timeline.frame_count(fps)
    image_path: Path = args.image or data_dir() / SAMPLE_IMAGE
    check_not_input(args.output, image_path, args.timeline, args.landmarks)
    # The output is checked (extension, folder, PyAV) and its temporary made first; leaving
    # this block by an error or an interruption removes the temporary.
    with open_video(args.output, fps=fps, loop=timeline.loop != "once") as writer:
        image = read_image(image_path)
        points = landmarks_for_image(image_path, image, landmarks=args.landmarks, face=args.face)
        placed = place_presets(
            timeline.presets, points, detail=not args.no_detail, image_path=image_path
        )
        for note in dict.fromkeys(n for p in placed.values() for n in p.notes):
            _warn(note)
        for key in timeline.keys:
            controls = expression_at(placed, timeline.weights(key.t)).controls
            if controls:
                report = find_folds(controls, image.shape[:2], step=2.0)
                if report.folds:
                    _warn(f"at t = {key.t:g} s ({key.preset}): {report.describe(controls)}")
        with open_renderer() as renderer:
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


# --------------------------------------------------------------------------- fit


def _fit_vectors(text: str) -> int:
    from elasticgl.face.fit import MAX_VECTORS

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if not 0 <= value <= MAX_VECTORS:
        raise argparse.ArgumentTypeError(f"must be between 0 and {MAX_VECTORS}, got {value}")
    return value


def _fit_sigma(text: str) -> float | str:
    if text == "auto":
        return text
    value = _positive_float(text)
    if value > 4:
        raise argparse.ArgumentTypeError(f"is in IOD units (0.1-0.3 is typical), got {text!r}")
    return value


def _add_fit(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fit",
        help="fit a landmark-anchored preset to a neutral/expressive photo pair",
        description="Find the control vectors that warp the NEUTRAL face's landmarks onto "
        "the EXPRESSIVE ones (the same person; head motion between the photos is removed "
        "first) and write them as a preset in canonical units, which 'elasticgl render "
        "--preset' then applies to any face (docs/method.md E4). Landmarks come from "
        "--landmarks-neutral/--landmarks-expressive (JSON or CK+ text), the bundled file of "
        "a sample face, or dlib detection. With OpenCV (pip install 'elasticgl[fit]') the "
        "optical flow inside the face is fitted too (the dense fit).",
    )
    p.add_argument("neutral", type=Path, help="the neutral photo")
    p.add_argument("expressive", type=Path, help="the same face showing the expression")
    p.add_argument(
        "-o", "--output", type=Path, required=True, metavar="PRESET.toml", help="output preset"
    )
    p.add_argument(
        "--vectors",
        type=_fit_vectors,
        default=None,
        metavar="N",
        help="place at most N control vectors, mirrored twins counted (default: chosen by "
        "cross-validation over the landmarks, up to 30)",
    )
    p.add_argument(
        "--sigma",
        type=_fit_sigma,
        default="auto",
        metavar="auto|IOD",
        help="every vector's radius, in interocular distances (default auto: each "
        "vector's from 0.08-0.4 IOD)",
    )
    p.add_argument(
        "--landmarks-neutral", type=Path, metavar="F", help="the neutral photo's 68 landmarks"
    )
    p.add_argument(
        "--landmarks-expressive",
        type=Path,
        metavar="F",
        help="the expressive photo's 68 landmarks",
    )
    p.add_argument(
        "--report",
        type=Path,
        metavar="REPORT.png",
        help="also write a picture: residuals, landmarks and motion, the flow used, the warped "
        "neutral face beside the expressive photo",
    )
    p.add_argument(
        "--aligned",
        action="store_true",
        help="the photos are registered already (synthetic pairs, frames of a fixed camera): "
        "remove no head motion",
    )
    p.add_argument(
        "--landmarks-only",
        action="store_true",
        help="fit the 68 landmarks only, not the optical flow (the default without OpenCV)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="no warning when the two photos look like two different people",
    )
    p.set_defaults(func=_cmd_fit)


def _cmd_fit(args: argparse.Namespace) -> int:
    import numpy as np

    from elasticgl.core.folds import find_folds
    from elasticgl.face.fit import draw_report, fit_photos
    from elasticgl.io.images import check_not_input, check_output, read_image, write_image
    from elasticgl.face.landmarks import landmarks_for_image
    from elasticgl.face.presets import save_preset

    inputs = (args.neutral, args.expressive, args.landmarks_neutral, args.landmarks_expressive)
    check_output(args.output, allowed=(".toml",))
    check_not_input(args.output, *inputs)
    if args.report is not None:
        check_output(args.report)
        check_not_input(args.report, *inputs)
        if args.report.resolve() == args.output.resolve():
            raise UserError(f"{args.report}: the report and the preset must differ")
    neutral_image = read_image(args.neutral)
    expressive_image = read_image(args.expressive)
    neutral = landmarks_for_image(args.neutral, neutral_image, landmarks=args.landmarks_neutral)
    expressive = landmarks_for_image(
        args.expressive, expressive_image, landmarks=args.landmarks_expressive
    )
    if not args.force:
        from elasticgl.face.identity import same_person_warning

        warning = same_person_warning(
            args.neutral.name,
            neutral_image,
            neutral,
            args.expressive.name,
            expressive_image,
            expressive,
        )
        if warning:
            _warn(warning)
    result = fit_photos(
        neutral_image,
        expressive_image,
        neutral,
        expressive,
        dense=False if args.landmarks_only else None,
        aligned=args.aligned,
        vectors=args.vectors,
        sigma=args.sigma,
        name=args.output.stem or "fitted",
        description=f"fitted by elasticgl fit from {args.neutral.name} and {args.expressive.name}",
    )
    preset = result.preset
    if preset.vectors:
        from dataclasses import replace

        preset = replace(
            preset,
            description=f"{preset.description}: {result.vector_count} vectors, landmark "
            f"residual {result.rms_after_pct:.2f}% IOD (no warp: {result.rms_before_pct:.2f}%)",
        )
    with np.errstate(under="ignore"):  # far from every vector the terms are exactly 0
        report = find_folds(result.controls, neutral_image.shape[:2], step=2.0)
    if report.folds:  # the fit checks a canonical grid; this is the photo's own grid
        _warn(f"{args.output}: {report.describe(result.controls)}")
    save_preset(args.output, preset)
    for line in result.summary():
        print(line)
    print(f"wrote {args.output} ({len(preset.vectors)} [[vector]] tables)")
    if args.report is not None:
        with open_renderer() as renderer:
            warped = renderer.warp(neutral_image, result.controls)
        title = f"elasticgl fit {args.neutral.name} -> {args.expressive.name}"
        write_image(
            args.report, draw_report(result, neutral_image, expressive_image, warped, title=title)
        )
        print(f"wrote {args.report}")
    return 0


# --------------------------------------------------------------------------- main


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="elasticgl",
        description="Facial expressions from one neutral photo by Gaussian elastic forces, "
        "rendered on the GPU (Merrikhi & Ebrahimnezhad 2019).",
    )
    parser.add_argument("--version", action="version", version=f"elasticgl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    _add_render(sub)
    _add_batch(sub)
    _add_presets(sub)
    _add_landmarks(sub)
    _add_preview(sub)
    _add_animate(sub)
    _add_fit(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"elasticgl: error: {exc}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print("elasticgl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

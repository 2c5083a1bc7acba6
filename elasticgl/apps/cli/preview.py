"""``elasticgl preview``: the live editing window."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from elasticgl.apps.cli.common import (
    add_detail_mode_option,
    add_au_option,
    CREASES_HELP,
    Subparsers,
    add_mouth_options,
    crease_strength,
)
from elasticgl.errors import UserError


def add_parser(sub: Subparsers) -> None:
    """Add the ``preview`` subcommand to ``sub``."""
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
    add_au_option(p)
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
    p.add_argument("--creases", type=crease_strength, default=1.0, metavar="S", help=CREASES_HELP)
    add_detail_mode_option(p)
    p.add_argument(
        "--no-detail",
        action="store_true",
        help="start with the detail layer off (the panel's 'detail' box turns it on)",
    )
    add_mouth_options(p, landmarks=False)
    p.add_argument(
        "--protect",
        type=Path,
        metavar="MASK.png",
        help="a picture of the photo's size (with --camera / --source: of the frames), "
        "white where it must stay still (glasses frames, a hat, the background; on live "
        "frames it stays where it is in the frame)",
    )
    p.add_argument(
        "--no-fade",
        action="store_true",
        help="let the warp reach past the face's outline and hairline (by default it fades "
        "to nothing outside them; on live frames the fade moves with the head)",
    )
    p.add_argument(
        "--size",
        type=_window_size,
        default=(1200, 760),
        metavar="WxH",
        help="window size in screen units (default 1200x760)",
    )
    live = p.add_mutually_exclusive_group()
    live.add_argument(
        "--camera",
        type=int,
        nargs="?",
        const=0,
        default=None,
        metavar="N",
        help="show camera N (default 0: /dev/video0) with the expression applied live, "
        "following the face; the vectors are edited on its first frame with a face",
    )
    live.add_argument(
        "--source",
        type=Path,
        metavar="CLIP",
        help="play a video file as if it were a camera (real time, looping)",
    )
    p.add_argument(
        "--record",
        type=Path,
        metavar="OUT.mp4",
        help="with --camera / --source: write the rendered frames to OUT (at the source's rate)",
    )
    p.add_argument(
        "--seconds",
        type=float,
        default=None,
        metavar="S",
        help="close the window after S seconds (scripted runs)",
    )
    p.set_defaults(func=run)


def _window_size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be WIDTHxHEIGHT, got {text!r}") from None
    if not (200 <= width <= 16384 and 150 <= height <= 16384):
        raise argparse.ArgumentTypeError(f"must be at least 200x150, got {text!r}")
    return (width, height)


def run(args: argparse.Namespace) -> int:
    """Run ``elasticgl preview``; returns the exit status."""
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
    from elasticgl.expression import mouth_mode

    live = args.camera is not None or args.source is not None
    if mouth_mode(args.mouth) == "photo":
        if not live:
            raise UserError(
                "preview --mouth takes auto, closed, procedural or donor:NAME "
                "(a PHOTO with --camera / --source)"
            )
        from elasticgl.face.mouth import read_mouth_photo

        read_mouth_photo(args.mouth, None)  # one line now, not in the window
    options: dict[str, object] = {
        "size": args.size,
        "action_units": tuple(args.au or ()),
        "protect_face": not args.no_fade,
        "creases": args.creases,
        "detail_mode": args.detail_mode,
        "mouth": args.mouth,
    }
    if args.record is not None and args.camera is None and args.source is None:
        raise UserError("--record needs --camera or --source (R records the window)")
    if live:
        if args.image is not None or args.landmarks is not None:
            raise UserError("--camera / --source show live frames: not with IMAGE or --landmarks")
        if args.record is not None:
            _check_record(args.record, args.source, args.controls, args.preset, args.protect)
        return _run_live(args, options)
    if args.landmarks is not None:
        from elasticgl.face.landmarks import load_landmarks

        options["landmarks"] = load_landmarks(args.landmarks)
    if args.protect is not None:
        from elasticgl.apps.cli.common import protect_picture
        from elasticgl.io.images import read_image
        from elasticgl.resources import data_dir

        photo = read_image(args.image or data_dir() / "hopper.jpg")
        options["protect"] = protect_picture(args.protect, photo.shape)
    window = open_preview(args.image, preset=args.preset, scene=args.controls, **options)
    if args.no_detail:
        window.app.model.detail_enabled = False
    _run(window, args.seconds)
    return 0


def _check_record(record: Path, *inputs: str | os.PathLike[str] | None) -> None:
    """Refuse a ``--record`` file that is one of the inputs (the clip, the scene, a preset
    file): the recording is renamed over it when the window closes."""
    from elasticgl.io.images import same_file

    for given in inputs:
        if given is not None and same_file(record, given):
            raise UserError(
                f"{record}: refusing to overwrite the input {given}; choose another --record"
            )


def _run(window: object, seconds: float | None) -> None:
    """Run the window until it is closed, or for ``seconds``."""
    import time

    if seconds is None:
        window.run()  # type: ignore[attr-defined]
        return
    end = time.perf_counter() + seconds
    try:
        while not window.should_close and time.perf_counter() < end:  # type: ignore[attr-defined]
            window.frame()  # type: ignore[attr-defined]
    finally:
        window.close()  # type: ignore[attr-defined]


#: Seconds of live frames searched for a face before the window opens.
FIRST_FACE_S = 10.0


def _run_live(args: argparse.Namespace, options: dict[str, object]) -> int:
    """``preview --camera N`` / ``--source CLIP``."""
    import time

    from elasticgl.apps.cli.common import note
    from elasticgl.apps.preview.live import LiveFace, LiveFeed, open_source
    from elasticgl.apps.preview.window import Window
    from elasticgl.face.track import DlibDetector, FaceTracker

    source = open_source(args.camera, args.source)
    try:
        fps = float(getattr(source, "fps", 30.0))
        face = LiveFace(FaceTracker(DlibDetector(), fps=fps), fps=fps)
        end = time.perf_counter() + FIRST_FACE_S
        while face.reference is None:
            frame = source.read()
            if frame is not None:
                face.update(frame)
            elif getattr(source, "ended", False) or time.perf_counter() > end:
                what = args.source if args.source is not None else f"camera {args.camera}"
                raise UserError(f"{what}: no face found in its first {FIRST_FACE_S:g} s")
            else:
                time.sleep(0.002)
        assert face.reference_frame is not None
        if args.protect is not None:
            from elasticgl.apps.cli.common import protect_picture

            what = "the source's frames" if args.source is not None else "the camera's frames"
            options["protect"] = protect_picture(args.protect, face.reference_frame.shape, of=what)
        preset = args.preset if args.preset is not None or args.controls or args.au else "happy"
        window = Window(
            face.reference_frame,
            preset=preset,
            scene=args.controls,
            landmarks=face.reference,
            **options,  # type: ignore[arg-type]
        )
        if args.no_detail:
            window.app.model.detail_enabled = False
        # the reference is shown first: the layers are made on it (live.LiveLayers)
        feed = LiveFeed(source, face, record=args.record, first=face.reference_frame)
        window.app.live = feed
    except BaseException:
        source.close()
        raise
    try:
        _run(window, args.seconds)
    finally:
        recorded = feed.close()
    note(feed.summary())
    if recorded is not None:
        note(f"recorded {feed.shown} frames to {recorded}")
    return 0


_NO_DISPLAY = (
    "elasticgl preview needs a display ({reason}); without one, render headless with "
    "'elasticgl render IMAGE --controls SCENE -o OUT.png' or make a video with "
    "'elasticgl animate'"
)

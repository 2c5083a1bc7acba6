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

from . import __version__
from .errors import UserError
from .resources import data_dir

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


def _field_step(text: str) -> float | str:
    if text in ("auto", "exact"):
        return text
    return _positive_float(text)


def open_renderer():  # type: ignore[no-untyped-def]
    """Make the headless renderer, turning a missing EGL/OpenGL into a one-line error."""
    from .renderer import Renderer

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
            "Warp IMAGE by the control vectors of a scene file (pixels) and write OUT. "
            "With no IMAGE and no --controls, renders the bundled sample portrait with its "
            "example smile scene. OUT is written to a temporary file and renamed when "
            "complete; an input is never overwritten."
        ),
    )
    p.add_argument("image", nargs="?", type=Path, help="input photo (PNG, JPEG, WebP, TIFF)")
    p.add_argument(
        "--controls",
        type=Path,
        metavar="SCENE.toml",
        help="scene file with [[control]] vectors in pixels",
    )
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
        nargs="?",
        const=True,
        default=None,
        metavar="PATH",
        help="draw the controls (red point, green direction, sigma circle): on OUT "
        "itself, or, given PATH, on the input written to PATH",
    )
    p.add_argument(
        "--iterations",
        type=_steps,
        default=None,
        help="Newton steps of the exact inverse warp (default 3)",
    )
    p.add_argument(
        "--field-step",
        type=_field_step,
        default="auto",
        metavar="PX|auto|exact",
        help="spacing of the coarse force-field grid in pixels; 'exact' evaluates "
        "the force sum per pixel (default auto: bilinear error < 0.05 px)",
    )
    p.add_argument(
        "--no-detail",
        action="store_true",
        help="skip the scene's [detail] section (the Laplacian-pyramid pass)",
    )
    p.add_argument(
        "--detail-strength",
        type=_nonnegative_float,
        default=None,
        metavar="S",
        help="override the detail strength of the scene (0 = none, 1 = full)",
    )
    p.set_defaults(func=_cmd_render)


def _cmd_render(args: argparse.Namespace) -> int:
    from .controls import find_folds
    from .imageio import check_not_input, check_output, read_image, write_image
    from .scene import load_scene

    image_path: Path = args.image or data_dir() / SAMPLE_IMAGE
    scene_path: Path | None = args.controls
    if scene_path is None and args.image is None:
        scene_path = data_dir() / SAMPLE_SCENE
    overlay_path = Path(args.overlay) if isinstance(args.overlay, str) else None
    check_output(args.output)
    check_not_input(args.output, image_path, scene_path)
    if overlay_path is not None:
        check_output(overlay_path)
        check_not_input(overlay_path, image_path, scene_path)
    image = read_image(image_path)
    scene = load_scene(scene_path) if scene_path is not None else None
    controls = scene.controls if scene is not None else ()
    if scene is None:
        _warn("no --controls given: the output equals the input")

    report = find_folds(controls, image.shape[:2], step=2.0)
    if report.folds:
        _warn(f"{scene_path}: {report.describe(controls)}")

    detail = None
    if scene is not None and not args.no_detail:
        detail = scene.detail()
        if detail is not None and args.detail_strength is not None:
            detail = detail.with_strength(args.detail_strength)

    with open_renderer() as renderer:
        try:
            if detail is not None:
                result = renderer.render(
                    image,
                    controls,
                    detail=detail,
                    iterations=args.iterations,
                    field_step=args.field_step,
                )
            else:
                result = renderer.warp(
                    image, controls, iterations=args.iterations, field_step=args.field_step
                )
        except UserError as exc:
            raise UserError(f"{image_path}: {exc}") from None

    from .overlay import draw_controls

    if args.overlay is True:
        result = draw_controls(result, controls, scale=1)
    write_image(args.output, result)
    if overlay_path is not None:
        write_image(overlay_path, draw_controls(image, controls))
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
        from .window import open_preview
    except ImportError as exc:
        raise UserError(
            f"the preview window needs imgui-bundle and glfw ({exc}); "
            "install them with: pip install 'elasticgl[preview]'"
        ) from None
    window = open_preview(args.image, preset=args.preset, scene=args.controls, size=args.size)
    window.run()
    return 0


_NO_DISPLAY = (
    "elasticgl preview needs a display ({reason}); without one, render headless with "
    "'elasticgl render IMAGE --controls SCENE -o OUT.png' or make a video with "
    "'elasticgl animate'"
)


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
    _add_preview(sub)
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

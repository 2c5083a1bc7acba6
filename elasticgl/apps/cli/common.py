"""What the subcommands share: argument types, warnings, the renderer, the expression options.

Every subcommand module exposes ``add_parser(subparsers)`` and ``run(args) -> int``; this
module holds what more than one of them needs.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, TypeAlias

from elasticgl.errors import UserError

if TYPE_CHECKING:
    import numpy as np

    from elasticgl.core.controls import ControlVector
    from elasticgl.face.detail import DetailSpec
    from elasticgl.gpu.renderer import Renderer

#: The bundled sample portrait and its example scene.
SAMPLE_IMAGE = "hopper.jpg"
SAMPLE_SCENE = "hopper_smile.toml"

#: What ``ArgumentParser.add_subparsers`` returns (argparse does not name the class publicly).
Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"


def number(*, minimum: float, inclusive: bool) -> Callable[[str], float]:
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


positive_float = number(minimum=0.0, inclusive=False)
nonnegative_float = number(minimum=0.0, inclusive=True)


def steps(text: str) -> int:
    """An argparse type: a Newton step count, 0 to ``MAX_NEWTON_STEPS`` (64)."""
    from elasticgl.core.controls import MAX_NEWTON_STEPS

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if not 0 <= value <= MAX_NEWTON_STEPS:
        raise argparse.ArgumentTypeError(f"must be between 0 and {MAX_NEWTON_STEPS}, got {value}")
    return value


def face_index(text: str) -> int:
    """An argparse type: which detected face, 0 (the best-scoring) or more."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 (0 is the best-scoring face), got {value}")
    return value


def field_step(text: str) -> float | str:
    """An argparse type: ``auto``, ``exact`` or a grid spacing in pixels (>= 0.5)."""
    from elasticgl.core.controls import FIELD_STEP_MIN

    if text in ("auto", "exact"):
        return text
    value = positive_float(text)
    if value < FIELD_STEP_MIN:
        raise argparse.ArgumentTypeError(
            f"must be >= {FIELD_STEP_MIN:g} px (finer is what 'exact' gives), got {text!r}"
        )
    return value


def detail_strength(text: str) -> float:
    """An argparse type: a detail strength in [0, MAX_DETAIL_STRENGTH]."""
    from elasticgl.face.detail import MAX_DETAIL_STRENGTH

    value = nonnegative_float(text)
    if value > MAX_DETAIL_STRENGTH:
        raise argparse.ArgumentTypeError(
            f"must be in [0, {MAX_DETAIL_STRENGTH:g}] (1 = the source's own detail), got {text!r}"
        )
    return value


def open_renderer() -> Renderer:
    """Make the headless renderer, turning a missing EGL/OpenGL into a one-line error."""
    from elasticgl.gpu.renderer import Renderer

    try:
        return Renderer()
    except RuntimeError as exc:
        raise UserError(str(exc)) from None


def warn(message: str) -> None:
    """Print ``elasticgl: warning: MESSAGE`` on stderr."""
    print(f"elasticgl: warning: {message}", file=sys.stderr)


# --------------------------------------------------------------------------- expression options


def add_expression_options(p: argparse.ArgumentParser) -> None:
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
        type=nonnegative_float,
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
        type=face_index,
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
        "--detail-landmarks",
        type=Path,
        metavar="FILE",
        help="with --detail: the detail photo's own 68 landmarks (JSON or CK+ text) instead "
        "of bundled or detected ones",
    )
    p.add_argument(
        "--iterations",
        type=steps,
        default=None,
        help="at most this many Newton steps of the exact inverse warp; each pixel stops at "
        "a 1e-3 px residual (default 8)",
    )
    p.add_argument(
        "--field-step",
        type=field_step,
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
        type=detail_strength,
        default=None,
        metavar="S",
        help="override the detail strength of the scene or preset (0 = none, 1 = full)",
    )
    p.add_argument(
        "--check",
        action="store_true",
        help="with --preset: run 'elasticgl check' on the input and its render (landmarks "
        "detected on both) and report it; a failed check makes the exit status 1",
    )


def check_expression_options(args: argparse.Namespace) -> None:
    """Reject combinations of the expression options that make no sense together."""
    if args.preset is not None and args.controls is not None:
        raise UserError("give --controls SCENE or --preset NAME|FILE, not both")
    if args.preset is None:
        if getattr(args, "check", False):
            raise UserError("--check needs --preset (its [check] table says what must move)")
        for flag in ("landmarks", "detail"):
            if getattr(args, flag) is not None:
                raise UserError(f"--{flag} needs --preset")
        if args.face != 0:
            raise UserError("--face needs --preset")
    if getattr(args, "detail_landmarks", None) is not None and args.detail is None:
        raise UserError("--detail-landmarks gives the --detail photo's points: it needs --detail")


def expression_for(
    args: argparse.Namespace, image_path: Path, image: np.ndarray, *, capacity: int | None = None
) -> tuple[Sequence[ControlVector], DetailSpec | None]:
    """(controls, detail spec or None) that --controls or --preset give for this image.

    ``capacity`` (the renderer's) is checked before the fold check, the cheap limit first.
    """
    from elasticgl.core.folds import find_folds
    from elasticgl.io.scene import load_scene

    detail: DetailSpec | None = None
    controls: Sequence[ControlVector]
    if args.preset is not None:
        controls, detail, origin = place_preset(args, image_path, image)
    else:
        scene = load_scene(args.controls) if args.controls is not None else None
        controls = scene.controls if scene is not None else ()
        origin = str(args.controls)
        if scene is None:
            warn("no --controls or --preset given: the output equals the input")
        elif not args.no_detail:
            detail = scene.detail()
        if args.intensity != 1.0:
            controls = _scaled(controls, args.intensity, origin)
            if detail is not None:
                detail = detail.with_strength(detail.strength * args.intensity)
    if detail is not None and args.detail_strength is not None:
        detail = detail.with_strength(args.detail_strength)
    if capacity is not None:
        check_capacity(image_path, controls, capacity)
    report = find_folds(controls, image.shape[:2], step=2.0)
    if report.folds:
        warn(f"{origin}: {report.describe(controls)}")
    return controls, detail


def check_capacity(image_path: Path, controls: Sequence[ControlVector], capacity: int) -> None:
    """A one-line error when ``controls`` do not fit the renderer's uniform block."""
    if len(controls) > capacity:
        raise UserError(
            f"{image_path}: {len(controls)} control vectors do not fit this GPU's uniform "
            f"block ({capacity} at most, from GL_MAX_UNIFORM_BLOCK_SIZE)"
        )


def _scaled(
    controls: Sequence[ControlVector], intensity: float, origin: str
) -> tuple[ControlVector, ...]:
    """``controls`` with every d0 times ``intensity``, or a one-line error naming the most
    ``--intensity`` allows (a d0 is at most SIGMA_RANGE[1] pixels)."""
    from elasticgl.core.controls import SIGMA_RANGE

    try:
        return tuple(c.scaled(intensity) for c in controls)
    except ValueError:
        strongest = max(c.d0 for c in controls)
        raise UserError(
            f"--intensity {intensity:g} is too strong for {origin}: its d0 would pass "
            f"{SIGMA_RANGE[1]:g} px; at most {SIGMA_RANGE[1] / strongest:.4g}"
        ) from None


def detail_inputs(detail: DetailSpec | None) -> tuple[Path, ...]:
    """The files a detail spec reads (its source photo), to protect them from -o."""
    source = getattr(detail, "source", None)
    return (source,) if isinstance(source, Path) else ()


def render_still(
    renderer: Renderer,
    args: argparse.Namespace,
    image_path: Path,
    image: np.ndarray,
    controls: Sequence[ControlVector],
    detail: DetailSpec | None,
) -> np.ndarray:
    """Warp (and detail) one image with the renderer; errors name the image."""
    import warnings

    from elasticgl.errors import FoldWarning

    check_capacity(image_path, controls, renderer.capacity)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FoldWarning)  # expression_for has said it, by name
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


def place_preset(
    args: argparse.Namespace, image_path: Path, image: np.ndarray
) -> tuple[Sequence[ControlVector], DetailSpec | None, str]:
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
        detail_landmarks=args.detail_landmarks,
        image_path=image_path,
        use_detail=not args.no_detail,
    )
    for note in placed.notes:
        warn(f"{preset.name}: {note}")
    return placed.controls, placed.detail, str(preset.path or preset.name)

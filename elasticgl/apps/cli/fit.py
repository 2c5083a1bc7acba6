"""``elasticgl fit``: fit a preset to a neutral/expressive photo pair."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from elasticgl.apps.cli.common import (
    Subparsers,
    add_quiet,
    note,
    open_renderer,
    positive_float,
    warn,
    wrote,
)
from elasticgl.errors import UserError

if TYPE_CHECKING:
    import numpy as np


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
    value = positive_float(text)
    if value > 4:
        raise argparse.ArgumentTypeError(f"is in IOD units (0.1-0.3 is typical), got {text!r}")
    return value


def add_parser(sub: Subparsers) -> None:
    """Add the ``fit`` subcommand to ``sub``."""
    p = sub.add_parser(
        "fit",
        help="fit a landmark-anchored preset to a neutral/expressive photo pair",
        description="Find the control vectors that warp the NEUTRAL face's landmarks onto "
        "the EXPRESSIVE ones (the same person; head motion between the photos is removed "
        "first) and write them as a preset in canonical units, which 'elasticgl render "
        "--preset' then applies to any face (docs/method.md E4). Landmarks come from "
        "--landmarks-neutral/--landmarks-expressive (JSON or CK+ text), the bundled file of "
        "a sample face, or dlib detection. With OpenCV (pip install 'elasticgl[fit]') the "
        "optical flow inside the face is fitted too (the dense fit). A head turned between "
        "the photos is removed as a rigid 3-D pose and what it leaves is reported, not "
        "fitted; where the example's inner lips are apart the preset opens the mouth, with "
        "the example as the interior's source (docs/fit.md).",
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
        "vector's from 0.08-0.27 IOD)",
    )
    p.add_argument(
        "--symmetric",
        choices=("auto", "on", "off"),
        default="auto",
        help="mirrored vector pairs (mirror = true) where the example's motion is close to "
        "mirror-symmetric, single vectors where it is one-sided (default auto); on: mirrored "
        "everywhere off the midline; off: single vectors only",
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
    add_quiet(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``elasticgl fit``; returns the exit status."""
    import numpy as np

    from elasticgl.expression import ExpressionRequest, build_expression
    from elasticgl.face.fit import draw_report, fit_photos
    from elasticgl.face.presets import save_preset
    from elasticgl.io.images import check_not_input, check_output, read_image, write_image
    from elasticgl.io.scene import Scene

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
    neutral = _landmarks(args.neutral, neutral_image, args.landmarks_neutral, "neutral")
    expressive = _landmarks(
        args.expressive, expressive_image, args.landmarks_expressive, "expressive"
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
            warn(warning)
    result = fit_photos(
        neutral_image,
        expressive_image,
        neutral,
        expressive,
        dense=False if args.landmarks_only else None,
        aligned=args.aligned,
        vectors=args.vectors,
        sigma=args.sigma,
        symmetric=args.symmetric,
        name=args.output.stem or "fitted",
        description=f"fitted by elasticgl fit from {args.neutral.name} and {args.expressive.name}",
    )
    preset = result.preset
    if preset.vectors:
        from dataclasses import replace

        preset = replace(
            preset,
            description=f"{preset.description}: {result.vector_count} vectors, landmark "
            f"residual {result.rms_after_pct:.2f}% IOD (no warp: {result.rms_before_pct:.2f}%); "
            + (result.symmetry.line() if result.symmetry is not None else ""),
        )
        preset = _open_mouth(preset, neutral, args.expressive, args.output, quiet=args.quiet)
    # the fitted vectors as an expression of their own (no detail): the builder's fold
    # report on the photo's grid, and the report's render below; an opening preset is
    # built as render builds it (its sheets, the example's interior)
    if preset.mouth is not None:
        from dataclasses import replace

        expression = build_expression(
            ExpressionRequest(
                presets=((replace(preset, path=args.output.resolve()), 1.0),),
                faces=(neutral,),
                use_detail=False,
                mouth=str(args.expressive),
                mouth_landmarks=expressive,
                label=str(args.output),
            ),
            shape=neutral_image.shape,
        )
    else:
        expression = build_expression(
            ExpressionRequest(
                scene=Scene(tuple(result.controls)),
                scene_controls=tuple(result.controls),
                use_detail=False,
                label=str(args.output),
            ),
            shape=neutral_image.shape,
        )
    with np.errstate(under="ignore"):  # far from every vector the terms are exactly 0
        report = expression.fold_report
    if report.folds:  # the fit checks a canonical grid; this is the photo's own grid
        warn(f"{args.output}: {report.describe(expression.controls)}")
    save_preset(args.output, preset)
    if not args.quiet:
        for line in result.summary():
            print(line)
    wrote(args, args.output, what=f"{len(preset.vectors)} [[vector]] tables")
    if args.report is not None:
        controls, mouth = expression.controls, expression.mouth
        with open_renderer() as renderer:
            warped = renderer.render(neutral_image, controls, mouth=mouth)
        title = f"elasticgl fit {args.neutral.name} -> {args.expressive.name}"
        picture = draw_report(result, neutral_image, expressive_image, warped, title=title)
        write_image(args.report, picture)
        wrote(args, args.report, shape=picture.shape)
    return 0


def _open_mouth(
    preset: Any,
    neutral: np.ndarray,
    photo: Path,
    output: Path,
    *,
    quiet: bool = False,
) -> Any:
    """The fitted preset of an example whose inner lips are apart (it has a ``[mouth]``
    table: its vectors have their sides and it has the fitted jaw drop) with the example as
    the interior's source (its path relative to the preset, docs/mouth.md)."""
    import os
    from dataclasses import replace

    from elasticgl.face.mouth_spec import PresetMouth

    if preset.mouth is None:
        return preset
    source = Path(os.path.relpath(photo.resolve(), output.resolve().parent)).as_posix()
    if not quiet:
        gap = _model_gap(preset, neutral)
        note(
            f"{photo}: the example's lips are apart: the preset opens the mouth (inner lips "
            f"{gap:.2f} IOD apart on the neutral face, jaw drop {preset.mouth.jaw:.2f} IOD) "
            "and takes the interior from the example"
        )
    return replace(preset, mouth=PresetMouth(jaw=preset.mouth.jaw, source=source))


def _model_gap(preset: Any, neutral: np.ndarray) -> float:
    """The inner lips' opening (IOD, the mean over 61/67, 62/66, 63/65 along the mouth's
    normal) that ``preset``'s two-sided render gives the neutral face."""
    import numpy as np

    from elasticgl.face.fit_mouth import inner_gap
    from elasticgl.face.mouth import mouth_geometry, moved_landmarks

    placed = preset.place(neutral, use_detail=False, mouth=True)
    both, layer = mouth_geometry(neutral, placed.controls, placed.sides, placed.jaw)
    if layer is None:
        return inner_gap(neutral)
    with np.errstate(under="ignore"):
        return inner_gap(moved_landmarks(neutral, both, layer))


def _landmarks(image_path: Path, image: np.ndarray, given: Path | None, which: str) -> np.ndarray:
    """One photo's landmarks; a failed detection names the photo and its own flag."""
    from elasticgl.face.landmarks import landmarks_for_image

    try:
        return landmarks_for_image(
            image_path, image, landmarks=given, hint=f"--landmarks-{which} FILE"
        )
    except UserError as exc:
        message = str(exc)
        raise UserError(
            message if message.startswith(str(image_path)) else f"{image_path}: {message}"
        ) from None

"""``elasticgl check``: the manipulation check of a rendered expression.

Re-detects the 68 landmarks on a neutral photo and on its render, computes the expression
measures of :mod:`elasticgl.face.measures` (IOD units) on both, and compares their change
with what the preset's ``[check]`` table asks for. Exit status 0 when every requirement
passes (or there are none), 1 when one fails, 2 on a user error.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from elasticgl.apps.cli.common import warn
from elasticgl.errors import UserError
from elasticgl.face.measures import MEASURES, CheckReport, check_expression
from elasticgl.face.action_units import with_own_checks
from elasticgl.face.unit_measures import Warp

if TYPE_CHECKING:
    from elasticgl.face.landmarks import FaceBox
    from elasticgl.face.presets import Preset

#: Exit status of a check that fails.
FAIL_STATUS = 1
#: The file ``elasticgl batch --check`` writes into its output folder.
BATCH_LISTING = "check.csv"


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``check`` subcommand to ``subparsers``; returns its parser."""
    p = subparsers.add_parser(
        "check",
        help="measure what an expression changed between a neutral photo and its render",
        description=(
            "Detect the 68 landmarks on NEUTRAL and on RENDERED (or read them from files), "
            "and print expression measures in interocular distances (IOD) for both: each "
            "mouth corner's rise above the lips' centre, mouth width and opening, inner and "
            "outer brow height above the eye, eye aperture, nose-to-upper-lip distance. With "
            "--preset, the changes are checked against the preset's [check] table: the exit "
            "status is 1 when a requirement fails. Detection needs pip install "
            "'elasticgl[landmarks]'."
        ),
    )
    p.add_argument("neutral", type=Path, metavar="NEUTRAL", help="the input (neutral) photo")
    p.add_argument("rendered", type=Path, metavar="RENDERED", help="its rendered expression")
    p.add_argument(
        "--preset",
        metavar="NAME|FILE",
        help="check the changes against this preset's [check] table (a bundled name or a "
        ".toml file); without it the measures are only reported",
    )
    p.add_argument(
        "--landmarks-neutral",
        type=Path,
        metavar="FILE",
        help="NEUTRAL's 68 landmarks (JSON or CK+ text) instead of detecting them",
    )
    p.add_argument(
        "--landmarks-rendered",
        type=Path,
        metavar="FILE",
        help="RENDERED's 68 landmarks (JSON or CK+ text) instead of detecting them",
    )
    p.add_argument(
        "--json", action="store_true", help="print the report as JSON instead of a table"
    )
    p.set_defaults(func=run)
    return p


def _points(
    image_path: Path,
    landmarks: Path | None,
    image: np.ndarray | None = None,
    *,
    boxes: list[FaceBox] | None = None,
    fallback: FaceBox | None = None,
    option: str = "--landmarks-neutral",
) -> np.ndarray:
    """Landmarks from a file, else detected on the image and its mirror
    (:func:`~elasticgl.face.landmarks.detect_landmarks_mirrored`; never the bundled
    files: both images of a check are measured by the same detector). ``boxes`` and
    ``fallback`` are passed on; a fallback's note is printed as a warning. ``option`` is
    the flag that gives this image's points by hand (named when no face is found).

    Raises
    ------
    UserError
        Also for landmarks that cannot be measured (eyes or nose line collapsed to a point,
        every point on one line), naming the file they came from.
    """
    from elasticgl.face.landmarks import detect_landmarks_mirrored, landmarks_for_image
    from elasticgl.io.images import read_image

    if image is None:
        image = read_image(image_path)
    if landmarks is not None:
        points = landmarks_for_image(image_path, image, landmarks=landmarks)
        _check_measurable(points, landmarks)
        return points
    notes: list[str] = []
    try:
        points = detect_landmarks_mirrored(
            image, boxes=boxes, fallback=fallback, notes=notes, hint=f"{option} FILE"
        )
    except UserError as exc:
        raise UserError(f"{image_path}: {exc}") from None
    for note in notes:
        warn(f"{image_path}: {note}")
    _check_measurable(points, image_path)
    return points


def _check_measurable(points: np.ndarray, source: Path) -> None:
    """Refuse landmarks whose measures are undefined (a UserError naming ``source``)."""
    from elasticgl.face.measures import measure

    centred = points - points.mean(axis=0)
    spread = np.linalg.eigvalsh(centred.T @ centred / len(points))  # variances, ascending
    if not spread[0] > 1e-6 * max(spread[1], 1e-300):
        raise UserError(f"{source}: the 68 landmarks lie on one line or point: not a face")
    try:
        measure(points)
    except ValueError as exc:
        raise UserError(f"{source}: {exc}; are these the landmarks of this image?") from None


def check_images(
    neutral: str | os.PathLike[str],
    rendered: str | os.PathLike[str],
    *,
    preset: str | os.PathLike[str] | Preset | None = None,
    landmarks_neutral: str | os.PathLike[str] | None = None,
    landmarks_rendered: str | os.PathLike[str] | None = None,
    rendered_image: np.ndarray | None = None,
    neutrals: dict[Path, tuple[np.ndarray, FaceBox | None]] | None = None,
    warp: Warp | None = None,
) -> CheckReport:
    """The check of one render: landmarks of both images (files or detection), measures,
    and the requirements of ``preset`` (a name or a file; None: measures only).

    ``rendered_image`` is the render as an array when it is not (yet) a file.
    ``neutrals``, when given, keeps each detected neutral's points and face box by path,
    so that the renders of one photo (``batch --check``) detect it once.

    A preset of action units with lid units (6, 7, 43, 45, 46) is judged on those measures
    by the units' own checks (:func:`~elasticgl.face.action_units.with_own_checks`, dlib's
    reading beside) on ``warp``, the render's own landmarks, controls and fade; without it
    (two image files) on the preset placed on NEUTRAL's landmarks at intensity 1.
    """
    from elasticgl.face.presets import Preset, load_preset

    requirements: tuple = ()
    name = None
    loaded: Preset | None = None
    if preset is not None:
        loaded = preset if isinstance(preset, Preset) else load_preset(preset)
        requirements, name = loaded.check, loaded.name
    neutral_path = Path(neutral)
    if landmarks_neutral is None and neutrals is not None and neutral_path in neutrals:
        before, box = neutrals[neutral_path]
    else:
        boxes: list[FaceBox] = []  # the neutral's face box: the render's, should dlib miss it
        before = _points(
            neutral_path,
            None if landmarks_neutral is None else Path(landmarks_neutral),
            boxes=boxes,
        )
        box = boxes[0] if boxes else None
        if landmarks_neutral is None and neutrals is not None:
            neutrals[neutral_path] = (before, box)
    after = _points(
        Path(rendered),
        None if landmarks_rendered is None else Path(landmarks_rendered),
        rendered_image,
        fallback=box,
        option="--landmarks-rendered",
    )
    report = check_expression(before, after, requirements, preset=name)
    if loaded is None or not loaded.units:
        return report
    if warp is None:
        warp = _placed_warp(loaded, before, neutral_path)
    return with_own_checks(report, loaded, warp.points, warp.controls, mobility=warp.mobility)


def _placed_warp(preset: Preset, points: np.ndarray, image_path: Path) -> Warp:
    """The warp ``render IMAGE --preset PRESET`` makes on the face ``points`` (intensity
    1, the face's fade): what ``elasticgl check`` judges the units' own checks on."""
    from elasticgl.expression import ExpressionRequest, build_expression
    from elasticgl.io.images import read_image

    shape = read_image(image_path).shape
    request = ExpressionRequest(
        presets=((preset, 1.0),), faces=(points,), use_detail=False, image_path=image_path
    )
    expr = build_expression(request, shape=shape)
    return Warp(points, expr.controls, expr.mobility)


def print_report(report: CheckReport, *, as_json: bool = False) -> None:
    """Print a report as its table, or as JSON."""
    if as_json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
        print(report.format_table())


def run(args: argparse.Namespace) -> int:
    """``elasticgl check``: print the report; 1 when a requirement fails, else 0."""
    report = check_images(
        args.neutral,
        args.rendered,
        preset=args.preset,
        landmarks_neutral=args.landmarks_neutral,
        landmarks_rendered=args.landmarks_rendered,
    )
    print_report(report, as_json=args.json)
    return 0 if report.passed else FAIL_STATUS


def write_listing(path: Path, entries: Sequence[tuple[Path, Path, CheckReport | None]]) -> None:
    """Write ``batch --check``'s listing: one CSV row per image (atomically).

    Columns: ``image``, ``output``, ``preset``, ``passed`` (``yes``/``no``, empty when the
    image failed to render), then each measure's change (rendered minus neutral, IOD).
    """
    from elasticgl.io.images import atomic_output

    with atomic_output(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(["image", "output", "preset", "passed", *MEASURES])
        for image, output, report in entries:
            row: list[Any] = [str(image), str(output)]
            if report is None:
                row += ["", "", *([""] * len(MEASURES))]
            else:
                row += [report.preset or "", "yes" if report.passed else "no"]
                row += [f"{r.change:+.4f}" for r in report.rows]
            writer.writerow(row)

"""``elasticgl aus``: list the FACS action units, or render them as a labelled contact sheet."""

from __future__ import annotations

import argparse
from pathlib import Path

from elasticgl.apps.cli.common import SAMPLE_IMAGE, Subparsers, add_quiet, open_renderer, wrote
from elasticgl.errors import UserError
from elasticgl.resources import data_dir


def add_parser(sub: Subparsers) -> None:
    """Add the ``aus`` subcommand to ``sub``."""
    p = sub.add_parser(
        "aus",
        help="list the FACS action units (--sheet OUT.png: each one rendered on a face)",
        description="List the action units that '--au AU[:INTENSITY]' takes (number, name, "
        "region; docs/aus.md). With --sheet OUT.png, render each unit at --intensity on PHOTO "
        "(default: the bundled sample portrait) and write a labelled contact sheet of face "
        "crops, the photo itself first.",
    )
    p.add_argument(
        "photo",
        nargs="?",
        type=Path,
        metavar="PHOTO",
        help="with --sheet: the face to render the units on (default: the bundled sample)",
    )
    p.add_argument("--sheet", type=Path, metavar="OUT.png", help="write the contact sheet here")
    p.add_argument(
        "--nearest",
        metavar="NAME|FILE",
        help="report the action units nearest a preset (a fitted one, say): the bounded "
        "least-squares sum of units closest to its displacement on the canonical face",
    )
    p.add_argument(
        "--units",
        metavar="CODES",
        help="with --sheet: comma-separated unit codes to show (e.g. 1,2,R12,46; default: all)",
    )
    p.add_argument(
        "--intensity",
        default="E",
        metavar="I",
        help="with --sheet: each unit's intensity, a FACS letter A-E or a number in [0, 1] "
        "(default E = 1)",
    )
    p.add_argument(
        "--landmarks",
        type=Path,
        metavar="FILE",
        help="with --sheet: PHOTO's 68 landmarks (JSON or CK+ text); default: bundled or detected",
    )
    p.add_argument(
        "--zoom", type=int, default=1, choices=(1, 2, 3, 4), help="with --sheet: tile size factor"
    )
    p.add_argument("--columns", type=int, default=6, metavar="N", help="tiles per row (default 6)")
    add_quiet(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``elasticgl aus``; returns the exit status."""
    from elasticgl.face.action_units import load_library, unit_names

    library = load_library()
    if args.nearest is not None:
        if args.sheet is not None:
            raise UserError("give --nearest PRESET or --sheet OUT.png, not both")
        return _nearest(args, library)
    if args.sheet is None:
        for name, flag in (("photo", "PHOTO"), ("units", "--units"), ("landmarks", "--landmarks")):
            if getattr(args, name) is not None:
                raise UserError(f"{flag} needs --sheet OUT.png")
        for line in unit_names(library):
            print(line)
        return 0
    return _sheet(args, library)


def _nearest(args: argparse.Namespace, library: object) -> int:
    from elasticgl.face.action_units import UnitLibrary, format_units
    from elasticgl.face.unit_expressions import nearest_units
    from elasticgl.face.presets import load_preset

    assert isinstance(library, UnitLibrary)
    preset = load_preset(args.nearest)
    specs, residual = nearest_units(preset, library=library)
    codes = format_units(specs) or "(none)"
    print(f"{preset.name}: {codes}  (residual {residual:.0%} of its displacement)")
    return 0


def _sheet(args: argparse.Namespace, library: object) -> int:
    import numpy as np

    from elasticgl.api import render
    from elasticgl.expression import ExpressionRequest, build_expression
    from elasticgl.face.action_units import UnitLibrary, UnitSpec, parse_intensity, parse_unit
    from elasticgl.face.unit_expressions import compose
    from elasticgl.face.landmarks import landmarks_for_image
    from elasticgl.face.contact_sheet import TILE, face_crop, labelled_grid
    from elasticgl.io.images import check_not_input, check_output, read_image, write_image

    assert isinstance(library, UnitLibrary)
    if args.columns < 1:
        raise UserError(f"--columns must be at least 1, got {args.columns}")
    intensity = parse_intensity(args.intensity, where="--intensity")
    photo: Path = args.photo or data_dir() / SAMPLE_IMAGE
    check_output(args.sheet)
    check_not_input(args.sheet, photo, args.landmarks)
    if args.units:
        specs = [
            parse_unit(code, library=library, where="--units").with_intensity(intensity)
            for code in args.units.split(",")
            if code.strip()
        ]
    else:
        specs = [UnitSpec(u.number, None, intensity) for u in library]
    image = read_image(photo)
    points = landmarks_for_image(photo, image, landmarks=args.landmarks)
    tile = (TILE[0] * args.zoom, TILE[1] * args.zoom)
    tiles = [(f"{photo.name}\n(the photo)", face_crop(image, points, tile))]
    with open_renderer() as renderer:
        for spec in specs:
            # what 'render PHOTO --au CODE' writes: the face's fade, creases at 1, the
            # mouth opening of 25-27 (docs/mouth.md)
            request = ExpressionRequest(
                presets=((compose([spec], library=library), 1.0),),
                faces=(points,),
                use_detail=False,
                image_path=photo,
                creases=1.0,
            )
            expr = build_expression(request, shape=image.shape)
            result = image
            if expr.controls or expr.mouth is not None:  # 25, 26: every vector on a side
                result = render(image, expr, renderer=renderer)
            unit = library.unit(spec.number)
            tiles.append((f"AU{spec.code}\n{unit.name}", face_crop(result, points, tile)))
    sheet = labelled_grid(
        tiles, columns=args.columns, title=f"FACS action units at intensity {intensity:g}"
    )
    write_image(args.sheet, np.ascontiguousarray(sheet))  # atomic
    wrote(args, args.sheet, shape=sheet.shape, what=f"{len(specs)} units")
    return 0

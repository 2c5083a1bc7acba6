"""``elasticgl render``: warp a photo by a scene or a preset and write a still."""

from __future__ import annotations

import argparse
from pathlib import Path

from elasticgl.apps.cli.common import (
    SAMPLE_IMAGE,
    SAMPLE_SCENE,
    Subparsers,
    add_expression_options,
    add_quiet,
    check_expression,
    check_expression_options,
    expression_for,
    expression_preset,
    face_landmarks,
    has_landmark_expression,
    nothing_to_apply,
    open_renderer,
    protect_picture,
    render_still,
    wrote,
)
from elasticgl.errors import UserError
from elasticgl.expression import expression_inputs
from elasticgl.face.presets import preset_input_files
from elasticgl.resources import data_dir


def add_parser(sub: Subparsers) -> None:
    """Add the ``render`` subcommand to ``sub``."""
    p = sub.add_parser(
        "render",
        help="warp a face photo by control vectors and write a still image",
        description=(
            "Warp IMAGE by the control vectors of a scene file (pixels) or of an expression "
            "preset placed on the face's landmarks, and write OUT. With no IMAGE: the bundled "
            "sample portrait (and, with neither --controls nor --preset, its example smile "
            "scene); with an IMAGE, --preset or --controls is required. OUT is written to a "
            "temporary file and renamed when complete; an input is never overwritten."
        ),
    )
    p.add_argument("image", nargs="?", type=Path, help="input photo (PNG, JPEG, WebP, TIFF)")
    p.add_argument(  # required, checked in run(): `render photo.jpg` says what to apply first
        "-o",
        "--output",
        type=Path,
        metavar="OUT.png",
        help="output image (.png, .jpg); required",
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
    p.add_argument(
        "--crop",
        choices=("face",),
        default=None,
        help="face: write only a square around the face (its landmarks, with a margin; with "
        "--face all, around every face)",
    )
    add_expression_options(p)
    add_quiet(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``elasticgl render``; returns the exit status."""
    from elasticgl.io.files import MAX_IMAGE_BYTES, check_regular_file
    from elasticgl.io.images import check_not_input, check_output, read_image, write_image
    from elasticgl.io.scene import load_scene

    check_expression_options(args)
    if args.output is None:
        if args.image is not None and args.controls is None and args.preset is None:
            check_regular_file(args.image, what="image file", limit=MAX_IMAGE_BYTES)
            raise nothing_to_apply(args.image)
        raise UserError("give the output image: -o OUT.png (or .jpg)")
    scene_path: Path | None = args.controls
    if scene_path is None and args.image is None and not has_landmark_expression(args):
        scene_path = data_dir() / SAMPLE_SCENE
        args.controls = scene_path
    image_path: Path = args.image or data_dir() / SAMPLE_IMAGE
    if args.image is None and scene_path is not None:
        scene_image = load_scene(scene_path).image  # the photo the scene was made for
        if scene_image is not None:
            image_path = scene_image
    inputs = (
        image_path,
        scene_path,
        args.landmarks,
        args.detail,
        args.detail_landmarks,
        args.protect,
        *preset_input_files(args.preset, detail=args.detail),
    )
    overlay_path: Path | None = args.overlay_to
    check_output(args.output)
    check_not_input(args.output, *inputs)
    if overlay_path is not None:
        check_output(overlay_path)
        check_not_input(overlay_path, *inputs)
        if overlay_path.resolve() == Path(args.output).resolve():
            raise UserError(f"{overlay_path}: --overlay-to and -o name the same file")
    image = read_image(image_path)  # a missing or broken photo is said first
    if scene_path is None and not has_landmark_expression(args):
        raise nothing_to_apply(image_path)
    faces = None
    scene_controls = None
    protect = protect_picture(args.protect, image.shape)
    if protect is None and scene_path is not None and args.crop is not None:
        protect = protect_picture(load_scene(scene_path).protect, image.shape)
    if has_landmark_expression(args) or args.crop is not None:
        faces = face_landmarks(args, image_path, image)
    if args.crop is not None:
        from elasticgl.face.framing import framing
        from elasticgl.io.scene import scene_mismatch

        assert faces is not None
        framing_notes: list[str] = []
        frame = framing(image.shape, faces=faces, crop=args.crop, notes=framing_notes)
        from elasticgl.apps.cli.common import note

        for text in framing_notes:
            note(f"{image_path}: {text}")
        if scene_path is not None:  # warn about the scene against the photo it is put on
            scene = load_scene(scene_path)
            mismatch = scene_mismatch(scene, image_path, image.shape)
            if mismatch is not None:
                from elasticgl.apps.cli.common import warn

                warn(mismatch)
            scene_controls = frame.controls(scene.controls)
        image = frame.image(image)
        faces = [frame.points(points) for points in faces]
        if protect is not None:  # the mask is cut and scaled as the photo is
            protect = frame.image(protect)
    # every user file is parsed and the expression placed before a GL context opens
    expression = expression_for(
        args, image_path, image, faces=faces, scene_controls=scene_controls, protect=protect
    )
    controls, detail = expression.controls, expression.detail
    for path in (args.output, overlay_path):
        if path is not None:
            check_not_input(path, *expression_inputs(expression))
    with open_renderer() as renderer:
        # capacity, then folds (refused unless --allow-folds)
        check_expression(
            image_path, expression, renderer.capacity, allow_folds=bool(args.allow_folds)
        )
        result = render_still(
            renderer,
            args,
            image_path,
            image,
            controls,
            detail,
            expression.mouths,
            expression.mobility,
            expression.creases,
        )

    from elasticgl.io.overlay import draw_controls

    if args.overlay:
        result = draw_controls(result, controls, scale=1)
    write_image(args.output, result)
    wrote(args, args.output, shape=result.shape)
    if overlay_path is not None:
        overlay = draw_controls(image, controls)
        write_image(overlay_path, overlay)
        wrote(args, overlay_path, shape=overlay.shape)
    if args.check:
        from elasticgl.apps.cli import check

        from dataclasses import replace

        from elasticgl.face.unit_measures import Warp

        # the lid units' own checks judge this render's own warp (face 0's landmarks)
        warp = None if not faces else Warp(faces[0], controls, expression.mobility)
        report = replace(
            check.check_images(image_path, args.output, preset=expression_preset(args), warp=warp),
            provenance=expression.provenance.to_dict(),
            expression=expression.provenance.describe(),
        )
        check.print_report(report)
        return 0 if report.passed else check.FAIL_STATUS
    return 0

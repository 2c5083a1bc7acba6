"""``elasticgl batch``: one expression on many photos, one GPU context."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from elasticgl.apps.cli.common import (
    Subparsers,
    add_expression_options,
    check_expression_options,
    detail_inputs,
    expression_for,
    open_renderer,
    preset_inputs,
    render_still,
)
from elasticgl.errors import UserError


def add_parser(sub: Subparsers) -> None:
    """Add the ``batch`` subcommand to ``sub``."""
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
    add_expression_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``elasticgl batch``; returns the exit status."""
    from elasticgl.io.images import check_not_input, check_output, read_image, write_image
    from elasticgl.io.progress import ProgressBar

    check_expression_options(args)
    if args.preset is not None and args.landmarks is not None and len(args.images) > 1:
        raise UserError("--landmarks gives one face's points; with several images leave it out")
    outdir: Path = args.output
    if outdir.exists() and not outdir.is_dir():
        raise UserError(f"{outdir}: not a folder (batch writes one file per image into -o)")
    if not outdir.exists():
        if not outdir.parent.is_dir():
            raise UserError(f"{outdir}: folder {outdir.parent} does not exist")
        try:
            outdir.mkdir()
        except OSError as exc:
            raise UserError(f"{outdir}: cannot make the folder ({exc.strerror or exc})") from None
    protected = preset_inputs(args.preset, detail=args.detail)
    outputs: dict[Path, Path] = {}
    for image_path in args.images:
        out = outdir / f"{image_path.stem}{args.suffix}.{args.format}"
        if out in outputs:
            raise UserError(
                f"{image_path} and {outputs[out]} would both be written to {out}; "
                "rename one or render them separately"
            )
        check_output(out)
        check_not_input(out, image_path, args.controls, args.landmarks, args.detail, *protected)
        outputs[out] = image_path
    failures = 0
    with (
        open_renderer() as renderer,
        ProgressBar(len(outputs), label="batch", unit="images") as bar,
    ):
        for out, image_path in outputs.items():
            try:
                image = read_image(image_path)
                controls, detail = expression_for(args, image_path, image)
                check_not_input(out, *detail_inputs(detail))
                write_image(out, render_still(renderer, args, image_path, image, controls, detail))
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

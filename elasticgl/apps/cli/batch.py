"""``elasticgl batch``: a manifest-driven job (:mod:`elasticgl.jobs`) from options or JOB.toml.

The old form (one scene or preset on many photos, ``--suffix``, ``--format``) is the
one-expression job; it keeps its output names and writes no manifest unless asked.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from elasticgl.apps.cli.common import (
    add_mouth_options,
    add_protect_options,
    CREASES_HELP,
    add_quiet,
    crease_strength,
    detail_strength,
    add_detail_mode_option,
    face_choice,
    field_step,
    human_size,
    steps,
)
from elasticgl.errors import UserError
from elasticgl.jobs.spec import JOB_KEYS, MAX_WORKERS


def _whole(minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
        if value < minimum or (maximum is not None and value > maximum):
            bound = f"between {minimum} and {maximum}" if maximum is not None else f">= {minimum}"
            raise argparse.ArgumentTypeError(f"must be {bound}, got {value}")
        return value

    return parse


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``batch`` to the ``elasticgl`` subcommands."""
    p = subparsers.add_parser(
        "batch",
        help="render many photos x expressions x intensities x variants into a folder",
        description=(
            "Render every IMAGE (files, globs, folders, or a CSV with a 'path' column) with "
            "every --preset (or a --controls scene) at every --intensity, in --variants "
            "jittered copies, into OUTDIR, with a progress bar. The same keys may come from "
            "a JOB.toml (--job); options given here win. Each output is written atomically; "
            "inputs are never overwritten. A job with more than one output per photo writes "
            "OUTDIR/manifest.csv (and manifest.parquet with pyarrow), one row per output, and "
            "re-running it skips what is done and retries failures. A photo that fails "
            "(unreadable, no face found, ...) is reported on one line and skipped; the exit "
            "status is then 2."
        ),
    )
    p.add_argument("images", nargs="*", type=Path, metavar="IMAGE", help="input photos")
    p.add_argument("-o", "--output", type=Path, metavar="OUTDIR", help="output folder")
    p.add_argument("--job", type=Path, metavar="JOB.toml", help="a job file with these keys")
    p.add_argument(
        "--suffix", default=None, help="added to each output's name, e.g. _happy (default none)"
    )
    p.add_argument(
        "--format", choices=("png", "jpg"), default=None, help="output format (default png)"
    )
    p.add_argument(
        "--template",
        default=None,
        metavar="T",
        help="output name, with {stem} {name} {preset} {intensity} {variant} {face} {index} "
        "{seed} {suffix} {format} (default {stem}{suffix}.{format} for one expression, else "
        "{stem}_{preset}_{intensity:.2f}_{variant}{suffix}.{format}); may hold subfolders",
    )
    p.add_argument(
        "--controls", type=Path, metavar="SCENE.toml", help="scene file with [[control]] vectors"
    )
    p.add_argument(
        "--preset",
        dest="presets",
        action="append",
        metavar="NAME|FILE|BLEND",
        help="an expression preset (bundled name, .toml file, or a blend like "
        "happy+surprise*0.5); repeat for several",
    )
    p.add_argument(
        "--au",
        dest="action_units",
        action="append",
        metavar="AU[:I]|AU:START:STOP:STEP",
        help="a FACS action unit on top of every --preset (or alone; docs/aus.md), at one "
        "intensity (12, 6:C, L14:0.3) or a continuum (12:0:1:0.25: 0, 0.25, ... 1); "
        "repeatable: every combination is rendered, and the manifest has a column per unit "
        "(au12, ...)",
    )
    p.add_argument(
        "--intensity",
        dest="intensity",
        action="append",
        metavar="S|A:B:STEP|S,S",
        help="intensities: a number, a list 0,0.5,1 or a range 0:1:0.2 (stop included); "
        "repeatable (default 1)",
    )
    p.add_argument(
        "--variants", type=_whole(1), default=None, metavar="N", help="jittered copies per item"
    )
    p.add_argument(
        "--jitter",
        default=None,
        metavar="SPREAD",
        help="per-vector random spread of the variants: d0=0.1,angle=5,sigma=0.1 (relative, "
        "degrees, relative), or one number S for d0=S, sigma=S, angle=S rad",
    )
    p.add_argument("--seed", type=_whole(0), default=None, help="the job's seed (default 0)")
    p.add_argument(
        "--size",
        type=_whole(16),
        default=None,
        metavar="PX",
        help="scale inputs down so their long side is at most PX before rendering",
    )
    p.add_argument(
        "--engine",
        choices=("default", "ray"),
        default=None,
        help="where items run (default: "
        "this machine's processes; ray needs pip install 'elasticgl[ray]')",
    )
    p.add_argument(
        "--workers",
        type=_whole(1, MAX_WORKERS),
        default=None,
        metavar="N",
        help="processes (default engine) or actors (ray), each with its own GL context "
        f"(at most {MAX_WORKERS}, and no more than the items to render)",
    )
    p.add_argument("--address", default=None, metavar="ADDR", help="a Ray cluster to join")
    p.add_argument(
        "--export-field",
        action="store_const",
        const=True,
        default=None,
        help="write each output's inverse map (float32 (H, W, 2), input pixels) as .field.npy",
    )
    p.add_argument(
        "--flo",
        action="store_const",
        const=True,
        default=None,
        help="with --export-field: also the Middlebury .flo of the output-to-input flow",
    )
    p.add_argument(
        "--manifest",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="write OUTDIR/manifest.csv and resume from it (default: on unless one output per "
        "photo)",
    )
    p.add_argument(
        "--overwrite",
        action="store_const",
        const=True,
        default=None,
        help="replace files already in OUTDIR that the job's manifest does not list (by "
        "default such a file stops the job before any work)",
    )
    p.add_argument(
        "--landmarks", type=Path, metavar="FILE", help="with --preset and one IMAGE: its landmarks"
    )
    p.add_argument(
        "--face",
        type=face_choice,
        default=None,
        metavar="N|all",
        help="which detected face, largest first (default 0), or all: every face of each "
        "photo, each with its own landmarks and vectors, in one render",
    )
    p.add_argument(
        "--detail", type=Path, metavar="PHOTO", help="with --preset: the detail photo to use"
    )
    p.add_argument(
        "--detail-landmarks",
        type=Path,
        metavar="FILE",
        help="with --detail: the detail photo's own 68 landmarks (JSON or CK+ text)",
    )
    add_mouth_options(p, default=None, landmarks=False)
    p.add_argument("--iterations", type=steps, default=None, help="at most this many Newton steps")
    p.add_argument(
        "--field-step",
        type=field_step,
        default=None,
        metavar="PX|auto|exact",
        help="spacing of the coarse force-field grid (default auto)",
    )
    p.add_argument(
        "--no-detail",
        action="store_const",
        const=True,
        default=None,
        help="skip the detail pass",
    )
    p.add_argument(
        "--detail-strength",
        type=detail_strength,
        default=None,
        metavar="S",
        help="override the detail strength (0 = none, 1 = full)",
    )
    add_detail_mode_option(p)
    p.add_argument("--creases", type=crease_strength, default=None, metavar="S", help=CREASES_HELP)
    p.add_argument(
        "--check",
        action="store_true",
        help="with --preset: run 'elasticgl check' on every input and its render and write "
        "OUTDIR/check.csv; a failed check makes the exit status 1",
    )
    add_protect_options(p, defaults=None)
    add_quiet(p)
    p.set_defaults(func=run)
    return p


#: The job keys the options give (the inputs come as IMAGE arguments).
_KEYS = tuple(key for key in JOB_KEYS if key != "inputs")
# --mouth-landmarks is the CLI's only (a job names a mouth photo whose landmarks are bundled,
# beside it or detected)


def run(args: argparse.Namespace) -> int:
    """Run ``elasticgl batch``; returns the exit status (2 when some item failed)."""
    from elasticgl.jobs.run import run_job
    from elasticgl.jobs.spec import load_job

    if args.job is None and not args.images:
        raise UserError("give the input photos (IMAGE ...) or a job file (--job JOB.toml)")
    if args.job is None and args.output is None:
        raise UserError("give the output folder: -o OUTDIR")
    overrides = {key: getattr(args, key) for key in _KEYS}
    spec = load_job(args.job, overrides, inputs=args.images)
    if args.check and not (spec.presets or spec.action_units):
        raise UserError("--check needs --preset (its [check] table says what must move)")
    summary = run_job(spec, progress=False if args.quiet else None)
    check_failed = _check_renders(spec.output, summary.rendered_items) if args.check else False
    per_image = summary.total == len(spec.inputs)
    if not args.quiet and summary.written:
        size = sum(n for _, n in summary.written)
        plural = "" if len(summary.written) == 1 else "s"
        print(
            f"wrote {len(summary.written)} file{plural} in {spec.output} "
            f"({human_size(size)} in all)",
            file=sys.stderr,
        )
    if summary.skipped:
        print(
            f"elasticgl: {summary.skipped} of {summary.total} outputs were already done "
            f"({spec.output / 'manifest.csv'})",
            file=sys.stderr,
        )
    if summary.failed:
        what = "image" if per_image else "item"
        if summary.failed == summary.total:
            n = summary.total
            told = f"the {what} failed" if n == 1 else f"all {n} {what}s failed"
            print(f"elasticgl: {told}; nothing was rendered", file=sys.stderr)
        else:
            done = summary.total - summary.failed
            print(
                f"elasticgl: {summary.failed} of {summary.total} {what}s failed; the other "
                f"{done} {'is' if done == 1 else 'are'} in {spec.output}",
                file=sys.stderr,
            )
        return UserError.exit_status
    return 1 if check_failed else 0


def _check_renders(outdir: Path, rendered: list[tuple[Path, Path, str]]) -> bool:
    """``--check`` every render of this run into OUTDIR/check.csv; True if one failed."""
    from elasticgl.apps.cli import check

    entries: list[tuple[Path, Path, check.CheckReport | None]] = []
    neutrals: dict = {}  # each input detected once, for all of its renders
    for image, output, expression in rendered:
        # a blend has no [check] table; units alone (--au) are measured, not judged
        preset = None if "+" in expression or expression == "units" else expression
        try:
            report = check.check_images(image, output, preset=preset, neutrals=neutrals)
            entries.append((image, output, report))
        except UserError as exc:
            print(f"elasticgl: error: {output.name}: check: {exc}", file=sys.stderr)
            entries.append((image, output, None))
    check.write_listing(outdir / check.BATCH_LISTING, entries)
    failed = [str(o.name) for _, o, r in entries if r is not None and not r.passed]
    print(
        f"elasticgl: check: {len(entries) - len(failed)} of {len(entries)} passed"
        + (f" (failed: {', '.join(failed)})" if failed else "")
        + f"; listing in {outdir / check.BATCH_LISTING}",
        file=sys.stderr,
    )
    return bool(failed) or any(r is None for _, _, r in entries)

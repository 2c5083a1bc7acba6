"""``elasticgl presets``: list the bundled expression presets, show their files, copy one."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from elasticgl.apps.cli.common import Subparsers, add_quiet, wrote
from elasticgl.errors import UserError


def add_parser(sub: Subparsers) -> None:
    """Add the ``presets`` subcommand to ``sub``."""
    p = sub.add_parser(
        "presets",
        help="list the bundled expression presets (--paths: their files; --copy: start your own)",
        description="List the bundled expression presets (name and description) that "
        "'elasticgl render --preset NAME' takes. --paths adds each preset's file; --copy NAME "
        "DEST.toml copies a bundled preset to DEST.toml to edit as your own (atomically; an "
        "existing file is kept unless --force).",
    )
    p.add_argument("--paths", action="store_true", help="show each preset's file path")
    p.add_argument(
        "--copy",
        nargs=2,
        metavar=("NAME", "DEST.toml"),
        help="copy the bundled preset NAME to DEST.toml, to start your own from it",
    )
    p.add_argument("--force", action="store_true", help="with --copy: replace an existing DEST")
    add_quiet(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``elasticgl presets``; returns the exit status."""
    from elasticgl.face.presets import list_presets

    if args.copy is not None:
        return _copy(args, args.copy[0], Path(args.copy[1]))
    if args.force:
        raise UserError("--force goes with --copy NAME DEST.toml")
    presets = list_presets()
    width = max((len(p.name) for p in presets), default=0)
    for preset in presets:
        line = f"{preset.name:<{width}}  {preset.description}"
        if args.paths:
            line = f"{preset.name:<{width}}  {preset.path}"
        print(line)
    return 0


def _copy(args: argparse.Namespace, name: str, dest: Path) -> int:
    """Copy the bundled preset ``name`` to ``dest`` (atomic; never over a file unless --force)."""
    from elasticgl.face.presets import bundled_preset_names, load_preset
    from elasticgl.io.images import atomic_output, check_not_input, check_output

    names = bundled_preset_names()
    if name not in names:
        raise UserError(f"--copy {name}: not a bundled preset (bundled: {', '.join(names)})")
    source = load_preset(name).path
    assert source is not None  # bundled presets are files
    check_output(dest, allowed=(".toml",))
    check_not_input(dest, source)
    if dest.exists() and not args.force:
        raise UserError(f"{dest}: exists; choose another name or add --force to replace it")
    data = source.read_bytes()
    with atomic_output(dest) as tmp:
        tmp.write_bytes(data)
    wrote(args, dest, what=f"a copy of preset {name}")
    if not args.quiet:
        print(
            f"elasticgl: edit it, then: elasticgl render PHOTO --preset {dest} -o OUT.png",
            file=sys.stderr,
        )
    return 0

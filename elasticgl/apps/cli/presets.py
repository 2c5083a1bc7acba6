"""``elasticgl presets``: list the bundled expression presets."""

from __future__ import annotations

import argparse

from elasticgl.apps.cli.common import (
    Subparsers,
)


def add_parser(sub: Subparsers) -> None:
    """Add the ``presets`` subcommand to ``sub``."""
    p = sub.add_parser(
        "presets",
        help="list the bundled expression presets",
        description="List the bundled expression presets (name and description) that "
        "'elasticgl render --preset NAME' takes.",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``elasticgl presets``; returns the exit status."""
    from elasticgl.face.presets import list_presets

    presets = list_presets()
    width = max((len(p.name) for p in presets), default=0)
    for preset in presets:
        print(f"{preset.name:<{width}}  {preset.description}")
    return 0

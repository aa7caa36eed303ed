"""``bdtrack data ...``: dataset tools. Each action is a module with ``add_parser(subparsers)``."""

from __future__ import annotations

import argparse
import importlib

from bdtrack.cli.options import add_command

_ACTION_MODULES = [
    "bdtrack.cli.data_check",
    "bdtrack.cli.data_synth",
    "bdtrack.cli.data_stills",
]


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = add_command(
        sub,
        "data",
        help="dataset tools: check layouts, generate the synthetic benchmark",
        description="Dataset tools. 'bdtrack data ACTION --help' shows each action's options.",
        examples=["bdtrack data check uav123 /data/UAV123", "bdtrack data synth --out data/synth/test"],
    )
    actions = parser.add_subparsers(dest="data_command", metavar="ACTION")
    for name in _ACTION_MODULES:
        importlib.import_module(name).add_parser(actions)
    parser.set_defaults(func=lambda args: parser.print_help() or 2)

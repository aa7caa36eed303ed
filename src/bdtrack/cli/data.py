"""``bdtrack data ...``: dataset tools. Each action is a module with ``add_parser(subparsers)``."""

from __future__ import annotations

import argparse
import importlib

_ACTION_MODULES = [
    "bdtrack.cli.data_check",
    "bdtrack.cli.data_synth",
]


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("data", help="dataset tools: check layouts, generate the synthetic benchmark")
    actions = parser.add_subparsers(dest="data_command", metavar="ACTION")
    for name in _ACTION_MODULES:
        importlib.import_module(name).add_parser(actions)
    parser.set_defaults(func=lambda args: parser.print_help() or 2)

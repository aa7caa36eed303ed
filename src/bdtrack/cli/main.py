"""Entry point of ``bdtrack`` and ``python -m bdtrack``.

Each subcommand lives in its own module under :mod:`bdtrack.cli` with ``add_parser(subparsers)``, which
registers the parser (with :func:`bdtrack.cli.options.add_command`) and sets ``func`` to a
``run(args) -> int``. Modules import heavy libraries inside ``run`` so that ``bdtrack --help`` stays fast.
Exit statuses: :data:`bdtrack.cli.options.EXIT_STATUS_HELP`.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

import bdtrack
from bdtrack.cli.options import EXIT_FAILED, EXIT_STATUS_HELP, EXIT_USAGE, UsageError

# (module, one per subcommand family) in the order ``--help`` lists them.
_COMMAND_MODULES = [
    "bdtrack.cli.track",
    "bdtrack.cli.pick",
    "bdtrack.cli.profile",
    "bdtrack.cli.demo",
    "bdtrack.cli.data",
    "bdtrack.cli.eval",
    "bdtrack.cli.analyze",
    "bdtrack.cli.calibrate",
    "bdtrack.cli.show",
    "bdtrack.cli.train",
    "bdtrack.cli.distill",
    "bdtrack.cli.export_weights",
    "bdtrack.cli.export",
    "bdtrack.cli.bench",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bdtrack",
        description="BDTrack: real-time UAV single-object tracking. 'bdtrack COMMAND --help' shows each "
        "command's options and examples.",
        epilog=EXIT_STATUS_HELP,
    )
    parser.add_argument("--version", action="version", version=f"bdtrack {bdtrack.__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMAND_MODULES:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except UsageError as err:
        if args.verbose >= 2:
            raise
        command = getattr(args, "command_parser", parser)
        command.print_usage(sys.stderr)
        print(f"{command.prog}: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except (ValueError, OSError, RuntimeError) as err:
        # Library errors carry the value and its source; print them without a traceback.
        if args.verbose >= 2:
            raise
        print(f"bdtrack {args.command}: error: {err}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        # A second Ctrl-C (the first stops a track cleanly) or one in a command without a clean stop.
        print(f"bdtrack {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())

"""``bdtrack train``: train (or resume) a run from a YAML config or a packaged preset.

One device::

    bdtrack train bdtrack_deit_tiny --pretrained deit_tiny_patch16_224.pth --out runs/deit
    bdtrack train runs/deit/config.yaml --out runs/deit --resume auto        # after a kill

Several (one process per GPU, or per CPU share with gloo)::

    torchrun --nproc-per-node 4 -m bdtrack train bdtrack_deit_tiny --out runs/deit4
"""

from __future__ import annotations

import argparse
import logging
import os

from bdtrack.cli.options import UsageError, add_command, add_device_argument


def add_parser(sub: argparse._SubParsersAction) -> None:
    from bdtrack.training.config import preset_names  # light: dataclasses and YAML, no torch

    p = add_command(
        sub,
        "train",
        help="train BDTrack (resumable; torchrun for several devices)",
        description=f"Train BDTrack from a YAML config or a packaged preset ({', '.join(preset_names())}). "
        "Checkpoints, the resolved config and metrics go to --out; see docs/training.md.",
        examples=[
            "bdtrack train bdtrack_deit_tiny --pretrained deit_tiny_patch16_224.pth --out runs/bdtrack_deit",
            "bdtrack train runs/bdtrack_deit/config.yaml --out runs/bdtrack_deit --resume auto",
            "torchrun --nproc-per-node 4 -m bdtrack train bdtrack_deit_tiny train.lr=4e-4",
        ],
    )
    p.add_argument("config", help="YAML file or preset name")
    p.add_argument("overrides", nargs="*", metavar="key=value", help="dotted overrides, e.g. train.lr=4e-4")
    p.add_argument("--out", help="run folder (default: runs/<config name>)")
    p.add_argument(
        "--resume",
        metavar="auto|PATH",
        help="continue a run: 'auto' = the newest checkpoint in --out (a fresh start when there is "
        "none), or a checkpoint file or run folder",
    )
    p.add_argument("--init-from", metavar="PATH", help="start a new run from these weights (bdtrack checkpoint)")
    p.add_argument("--pretrained", metavar="PATH", help="ImageNet backbone weights (.pth, .safetensors, .npz)")
    add_device_argument(p, default=None, default_text="the config's train.device")
    p.add_argument(
        "--data-root",
        action="append",
        default=[],
        metavar="NAME=PATH",
        help="root of a dataset of the mixture, over the config and $BDTRACK_DATA (repeatable)",
    )
    p.set_defaults(func=run)
    _allow_intermixed(p)


def _allow_intermixed(parser: argparse.ArgumentParser) -> None:
    """Lets ``key=value`` overrides come after options too (``train CFG --out D train.lr=1e-3``): the
    subcommand's parser parses intermixed; the main parser hands it its arguments through
    ``parse_known_args``, which is redirected here (guarded, as the intermixed parse calls it itself)."""
    plain = parser.parse_known_args

    def parse_known_args(args=None, namespace=None):
        if getattr(parser, "_intermixing", False):
            return plain(args, namespace)
        parser._intermixing = True  # type: ignore[attr-defined]
        try:
            return parser.parse_known_intermixed_args(args, namespace)
        finally:
            parser._intermixing = False  # type: ignore[attr-defined]

    parser.parse_known_args = parse_known_args  # type: ignore[method-assign]


def _roots(items: list[str]) -> dict[str, str]:
    roots = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise UsageError(f"--data-root {item!r} is not of the form NAME=PATH")
        roots[name] = path
    return roots


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from bdtrack.training.config import load_run_config
    from bdtrack.training.distributed import cleanup_distributed
    from bdtrack.training.runner import train_run

    roots = _roots(args.data_root)
    overrides = list(args.overrides)
    for flag, key in (
        (args.pretrained, "train.pretrained"),
        (args.init_from, "train.init_from"),
        (args.device, "train.device"),
    ):
        if flag:
            overrides.append(f"{key}={flag}")
    cfg = load_run_config(args.config, overrides)
    run_dir = Path(args.out) if args.out else Path("runs") / cfg.name
    rank = int(os.environ.get("RANK", "0") or 0)
    if rank:
        logging.getLogger().setLevel(logging.WARNING)
    else:
        logging.getLogger("bdtrack.training").setLevel(min(logging.getLogger().level, logging.INFO))
    finished = False
    try:
        result = train_run(cfg, run_dir, resume=args.resume, roots=roots)
        finished = True
    finally:
        cleanup_distributed(finished)
    if rank == 0:
        print(f"run folder: {result.run_dir}")
        print(f"epochs done: {result.epoch}/{cfg.train.epochs}, steps: {result.global_step}")
        if result.checkpoint:
            print(f"last checkpoint: {result.checkpoint}")
            print(f"weights for tracking: bdtrack export-weights {result.run_dir} model.safetensors")
    return 0

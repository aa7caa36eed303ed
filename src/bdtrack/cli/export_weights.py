"""``bdtrack export-weights``: the inference weights of a run or checkpoint, without optimiser and loop state."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export-weights", help="weights for tracking from a training run or checkpoint")
    p.add_argument("source", metavar="RUN_OR_CKPT", help="run folder (its newest checkpoint) or a checkpoint file")
    p.add_argument("out", help="output file, .safetensors (recommended) or .pt")
    p.add_argument("--half", action="store_true", help="store float16 tensors (half the size; loads as float32)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from bdtrack.config import ModelConfig, from_dict
    from bdtrack.models import build_model
    from bdtrack.models.checkpoint import CheckpointError, load_state, read_checkpoint, save_model
    from bdtrack.training.checkpoint import latest_checkpoint

    source = Path(args.source)
    if source.is_dir():
        ckpt = latest_checkpoint(source)
        if ckpt is None:
            raise FileNotFoundError(
                f"run folder {str(source)!r} has no readable checkpoint in {source / 'checkpoints'}"
            )
    else:
        ckpt = source
    state, cfg_dict, meta = read_checkpoint(ckpt)
    if cfg_dict is None:
        raise CheckpointError(f"checkpoint {str(ckpt)!r} carries no model config; it is not a bdtrack checkpoint")
    net = build_model(from_dict(ModelConfig, cfg_dict, where=f"model config in {ckpt}"))
    load_state(net, state, ckpt, strict=True)
    extra = {"source_checkpoint": ckpt.name}
    for key in ("epoch", "global_step"):
        if key in meta:
            extra[f"trained_{key}"] = meta[key]
    out = save_model(net.eval(), args.out, half=args.half, extra_metadata=extra)
    n = sum(v.numel() for v in net.state_dict().values())
    print(
        f"{out}: {n / 1e6:.2f} M values from {ckpt} ({'float16' if args.half else 'float32'}, "
        f"{out.stat().st_size / 1e6:.1f} MB)"
    )
    return 0

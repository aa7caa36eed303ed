"""``bdtrack export-weights``: the inference weights of a run or checkpoint, without optimiser and loop state."""

from __future__ import annotations

import argparse

from bdtrack.cli.options import add_command


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "export-weights",
        help="weights for tracking from a training run or checkpoint",
        description="Write the weights and the model config of a training run's newest checkpoint (or of a "
        "checkpoint file) to one file for tracking, without the optimiser state.",
        examples=[
            "bdtrack export-weights runs/bdtrack_deit model.safetensors",
            "bdtrack export-weights runs/bdtrack_deit/checkpoints/ckpt_0300_000000.pt model_fp16.safetensors --half",
        ],
    )
    p.add_argument("source", metavar="RUN_OR_CKPT", help="run folder (its newest checkpoint) or a checkpoint file")
    p.add_argument("out", help="output file, .safetensors (recommended) or .pt")
    p.add_argument("--half", action="store_true", help="store float16 tensors (half the size; loads as float32)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from bdtrack.models.checkpoint import save_model
    from bdtrack.training.checkpoint import network_from_run

    net, ckpt, trained = network_from_run(args.source)
    extra = {"source_checkpoint": ckpt.name, **trained}
    out = save_model(net, args.out, half=args.half, extra_metadata=extra)
    n = sum(v.numel() for v in net.state_dict().values())
    print(
        f"{out}: {n / 1e6:.2f} M values from {ckpt} ({'float16' if args.half else 'float32'}, "
        f"{out.stat().st_size / 1e6:.1f} MB)"
    )
    return 0

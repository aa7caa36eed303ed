"""``bdtrack calibrate WEIGHTS --dataset NAME --root PATH --out NEW``: DEEM's exit threshold chosen on held-out data.

Tracks the validation sequences once at full depth, recording every gate's score and the box at every
exit depth, picks the threshold 1 − ε of the DEEM rule for a target mean depth (``--target-depth``) or a
largest AUC drop against full depth (``--max-drop``, in points), and writes the same weights with that
threshold in their model config (see :mod:`bdtrack.evaluation.calibrate`). Also prints each gate's ROC AUC
against the oracle exit label (exit safe = IoU ≥ IoU at full depth − ``--delta``).
"""

from __future__ import annotations

import argparse

from bdtrack.cli.options import (
    UsageError,
    add_command,
    add_dataset_arguments,
    add_device_argument,
    add_threads_argument,
    select_sequences,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "calibrate",
        help="pick DEEM's exit threshold on a validation split; write new weights",
        description="Track the validation sequences once at full depth, recording every gate's score and the box "
        "at every exit depth; pick the DEEM threshold for a target mean depth or a largest AUC drop against full "
        "depth; write the same weights with that threshold in their model config.",
        examples=[
            "bdtrack calibrate model.safetensors --dataset uav123 --root VAL --target-depth 9.5 --out cal.safetensors",
            "bdtrack calibrate model.safetensors --dataset uav123 --root VAL --max-drop 0.5 --out cal.safetensors",
        ],
    )
    p.add_argument("weights", help="BDTrack weights (.safetensors / .pt) with exit gates")
    add_dataset_arguments(p, "benchmark name of the validation sequences (e.g. uav123)")
    p.add_argument("--sequences", help="comma-separated sequence names to use (default: all)")
    goal = p.add_mutually_exclusive_group(required=True)
    goal.add_argument("--target-depth", type=float, help="the most accurate threshold with at most this mean depth")
    goal.add_argument("--max-drop", type=float, help="the fewest blocks with at most this AUC loss (points) vs full")
    p.add_argument("--out", required=True, help="the calibrated weights file (.safetensors or .pt)")
    p.add_argument(
        "--delta",
        type=float,
        help="the gates' ROC AUC is against 'exit safe' = IoU here >= IoU at full depth - DELTA (default: "
        "training's train.exit_delta, 0.05)",
    )
    add_device_argument(p)
    add_threads_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import math

    import torch

    from bdtrack.data.catalog import get_dataset
    from bdtrack.data.registry import resolve_root
    from bdtrack.evaluation.calibrate import calibrate, save_calibrated
    from bdtrack.models.checkpoint import load_model, read_checkpoint
    from bdtrack.utils.env import resolve_device
    from bdtrack.utils.threads import resolve_threads

    torch.set_num_threads(resolve_threads(args.threads))
    dataset = get_dataset(args.dataset)
    root = resolve_root(dataset, args.root)
    split = args.split if args.split is not None else dataset.splits[0]
    sequences = dataset.load(root, split)
    sequences = select_sequences(sequences, args.sequences, f"{args.dataset} at {root}")
    device = resolve_device(args.device)
    net = load_model(args.weights).to(device)
    if args.delta is not None and not 0 <= args.delta <= 1:
        raise UsageError(f"--delta {args.delta}: an IoU difference lies in [0, 1]")
    delta = {} if args.delta is None else {"delta": args.delta}
    result = calibrate(net, sequences, args.target_depth, args.max_drop, device=str(device), **delta)
    _, _, meta = read_checkpoint(args.weights)
    kept = {k: v for k, v in meta.items() if k not in ("format", "bdtrack_version", "model_config", "calibration")}
    out = save_calibrated(net, result, args.out, str(args.weights), kept)

    def row(label: str, c) -> str:
        return f"| {label} | {c.threshold:.4f} | {c.mean_depth:.2f} | {100 * c.auc:.1f} | {100 * c.precision_20:.1f} |"

    print(f"{result.sequences} sequences, {result.frames} tracked frames of {args.dataset} (open loop)")
    print("| | threshold | mean blocks | AUC | P@20 |\n|---|---:|---:|---:|---:|")
    print(row("full depth", result.full))
    print(row("current", result.current))
    print(row(f"chosen ({result.criterion})", result.chosen))
    print(f"\nGates against the oracle label (exit safe: IoU >= IoU at full depth - {result.delta:g}), ROC AUC:")
    print("| gate in front of block (blocks run) | frames | exit safe | ROC AUC |\n|---:|---:|---:|---:|")

    def auc(v: float) -> str:
        return f"{v:.3f}" if math.isfinite(v) else "– (one label only)"

    for g in result.gates:
        print(f"| {g.blocks} | {g.frames} | {g.safe} ({100 * g.safe / max(g.frames, 1):.0f} %) | {auc(g.auc)} |")
    print(f"| all gates pooled | | | {auc(result.gate_auc)} |")
    print(f"wrote {out} (model.exit_eps = {1.0 - result.chosen.threshold:.6g}); check it with bdtrack eval")
    return 0

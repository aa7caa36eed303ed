"""``bdtrack calibrate WEIGHTS --dataset NAME --root PATH --out NEW``: thresholds chosen on held-out data.

Two calibrations, each written into a copy of the weights, either or both in one run:

* DEEM's exit threshold (``--target-depth`` or ``--max-drop``): tracks the validation sequences once at
  full depth, recording every gate's score and the box at every exit depth, picks the threshold 1 − ε of
  the DEEM rule for a target mean depth or a largest AUC drop against full depth (in points), and stores it
  in the model config (see :mod:`bdtrack.evaluation.calibrate`). Also prints each gate's ROC AUC against
  the oracle exit label (exit safe = IoU ≥ IoU at full depth − ``--delta``).
* The target state (``--states``): tracks the sequences once without re-detection, and picks
  ``lost_threshold``, ``state_window`` and ``uncertain_threshold`` against the truth (lost: IoU < 0.1 or no
  target; :mod:`bdtrack.evaluation.calibration`); they are stored as the weights' tracking defaults
  (``track_config`` metadata), which every tracker built on the weights starts from.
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
        help="pick DEEM's exit threshold and the target-state thresholds on a validation split; write new weights",
        description="Track the validation sequences once at full depth, recording every gate's score and the box "
        "at every exit depth; pick the DEEM threshold for a target mean depth or a largest AUC drop against full "
        "depth; write the same weights with that threshold in their model config. With --states, also (or only) "
        "pick the lost/uncertain thresholds of the target state against the truth and store them as the "
        "weights' tracking defaults.",
        examples=[
            "bdtrack calibrate model.safetensors --dataset uav123 --root VAL --target-depth 9.5 --out cal.safetensors",
            "bdtrack calibrate model.safetensors --dataset uav123 --root VAL --max-drop 0.5 --out cal.safetensors",
            "bdtrack calibrate model.safetensors --dataset realclips --split val --root R --states --out c.safetensors",
        ],
    )
    p.add_argument("weights", help="BDTrack weights (.safetensors / .pt) with exit gates")
    add_dataset_arguments(p, "benchmark name of the validation sequences (e.g. uav123)")
    p.add_argument("--sequences", help="comma-separated sequence names to use (default: all)")
    goal = p.add_mutually_exclusive_group()
    goal.add_argument("--target-depth", type=float, help="the most accurate threshold with at most this mean depth")
    goal.add_argument("--max-drop", type=float, help="the fewest blocks with at most this AUC loss (points) vs full")
    p.add_argument(
        "--states",
        action="store_true",
        help="pick the target-state thresholds (lost, uncertain, window) and store them as the weights' "
        "tracking defaults",
    )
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


STATE_CALIBRATION_KEY = "state_calibration"  # metadata: how the stored state thresholds were chosen


def calibrate_states_of(net, sequences, source: str, device: str) -> str:
    """Picks the state thresholds on ``sequences`` (:func:`bdtrack.evaluation.calibration.choose_states`),
    puts them into ``net.track_defaults``, prints how the lost state does before and after, and returns how
    they were chosen (JSON, for the metadata)."""
    import json

    from bdtrack.evaluation.calibration import choose_states

    choice = choose_states(net, sequences, device)
    c, b = choice.chosen, choice.before
    print(
        f"target state on {choice.sequences} sequences, {c.frames} tracked frames ({c.lost_frames} lost: "
        "IoU < 0.1 or no target), one pass without re-detection"
    )
    print("| | lost threshold | window | uncertain threshold | lost precision | lost recall |")
    print("|---|---:|---:|---:|---:|---:|")
    print(
        f"| current | {b.lost_threshold:g} | {b.state_window} | {b.uncertain_threshold:g} | "
        f"{choice.before_precision:.3f} | {choice.before_recall:.3f} |"
    )
    print(
        f"| chosen | {c.lost_threshold:g} | {c.state_window} | {c.uncertain_threshold:g} | "
        f"{c.precision:.3f} | {c.recall:.3f} |"
    )
    net.track_defaults = {**net.track_defaults, **c.values()}
    return json.dumps(choice.record(source), sort_keys=True)


def run(args: argparse.Namespace) -> int:
    import json
    import math

    import torch

    from bdtrack.data.catalog import get_dataset
    from bdtrack.data.registry import resolve_root
    from bdtrack.evaluation.calibrate import calibrate, save_calibrated
    from bdtrack.models.checkpoint import TRACK_CONFIG_KEY, load_model, read_checkpoint, save_model
    from bdtrack.utils.env import resolve_device
    from bdtrack.utils.threads import resolve_threads

    torch.set_num_threads(resolve_threads(args.threads))
    dataset = get_dataset(args.dataset)
    root = resolve_root(dataset, args.root)
    split = args.split if args.split is not None else dataset.splits[0]
    sequences = dataset.load(root, split)
    sequences = select_sequences(sequences, args.sequences, f"{args.dataset} at {root}")
    exits = args.target_depth is not None or args.max_drop is not None
    if not exits and not args.states:
        raise UsageError("say what to calibrate: --target-depth or --max-drop (the exit threshold), --states, or both")
    device = resolve_device(args.device)
    net = load_model(args.weights).to(device)
    if args.delta is not None and not 0 <= args.delta <= 1:
        raise UsageError(f"--delta {args.delta}: an IoU difference lies in [0, 1]")
    state, _, meta = read_checkpoint(args.weights)
    # A float16 file (a shipped model) is written back as float16: the same values, the same size.
    half = any(v.dtype == torch.float16 for v in state.values())
    rewritten = ("format", "bdtrack_version", "model_config", TRACK_CONFIG_KEY)
    kept = {k: v for k, v in meta.items() if k not in rewritten + (("calibration",) if exits else ())}
    if args.states:
        kept[STATE_CALIBRATION_KEY] = calibrate_states_of(net, sequences, f"{args.dataset}:{split}", str(device))
    if not exits:
        out = save_model(net, args.out, half=half, extra_metadata=kept)
        print(
            f"wrote {out} (tracking defaults {json.dumps(net.track_defaults, sort_keys=True)}); check with bdtrack eval"
        )
        return 0
    delta = {} if args.delta is None else {"delta": args.delta}
    result = calibrate(net, sequences, args.target_depth, args.max_drop, device=str(device), **delta)
    out = save_calibrated(net, result, args.out, str(args.weights), kept, half=half)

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

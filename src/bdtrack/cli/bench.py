"""``bdtrack bench``: network and end-to-end tracking speed of every backend, beside KCF and CSRT."""

from __future__ import annotations

import argparse

from bdtrack.cli.options import (
    UsageError,
    add_command,
    add_export_dir_argument,
    add_model_argument,
    add_threads_argument,
    add_track_override_argument,
)


def _csv(text: str) -> tuple[str, ...]:
    return tuple(p.strip() for p in text.split(",") if p.strip())


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--size {text!r} is not WIDTHxHEIGHT, e.g. 1280x720") from None
    if w < 64 or h < 64:
        raise argparse.ArgumentTypeError(f"--size {text!r} is too small (at least 64x64)")
    return h, w


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "bench",
        help="speed of every backend x precision x exit policy on one clip, beside OpenCV KCF and CSRT",
        description="One run, one table: network ms and track() ms (median, p10-p90) and FPS for each "
        "backend, precision and exit policy on the same synthetic clip, the exit depths, OpenCV's KCF and "
        "CSRT, the correlation baseline and the online filter (dcf), and the machine's measured matmul peak. "
        "Timings on a shared machine vary between runs: compare rows of one run.",
        examples=[
            "bdtrack bench",
            "bdtrack bench --weights model.safetensors --backends openvino --precisions bf16 --threads 2 --json",
        ],
    )
    p.add_argument(
        "--weights",
        help="checkpoint; default: random weights of --model (exit depths are then "
        "arbitrary: read the fixed:k rows and the depth histogram)",
    )
    add_model_argument(p, help="preset for random weights (default: %(default)s)")
    p.add_argument("--frames", type=int, default=300, help="timed frames per configuration (default: 300)")
    p.add_argument("--warmup", type=int, default=30, help="untimed frames first (default: 30)")
    p.add_argument("--size", type=_size, default=(720, 1280), metavar="WxH", help="frame size (default: 1280x720)")
    add_threads_argument(p, default="all", per=" for every backend")
    p.add_argument(
        "--backends",
        type=_csv,
        default=("torch", "onnxruntime", "openvino"),
        help="comma-separated subset of torch,onnxruntime,openvino",
    )
    p.add_argument(
        "--precisions",
        type=_csv,
        default=("fp32", "bf16"),
        help="comma-separated: fp32,bf16,int8 (int8: openvino and onnxruntime rows, the graphs quantised "
        "before timing; the last column is the parity with PyTorch fp32)",
    )
    p.add_argument(
        "--policies",
        type=_csv,
        default=("dynamic", "full"),
        help="comma-separated exit policies (dynamic, full, fixed:k)",
    )
    p.add_argument(
        "--spread-gates",
        action="store_true",
        help="rescale the exit gates so that exits vary from frame to frame (for random weights; "
        "changes the network: speed only)",
    )
    p.add_argument(
        "--bf16",
        choices=("auto", "yes", "no"),
        default="auto",
        help="time the bf16 rows: auto (default) where the runtime has bf16 on this CPU, yes always, no never",
    )
    add_track_override_argument(p, "the timed trackers")
    p.add_argument("--no-sweep", action="store_true", help="skip the openvino fixed:k row of every exit depth")
    p.add_argument("--no-opencv", action="store_true", help="skip KCF and CSRT")
    p.add_argument(
        "--no-feature-peers",
        action="store_true",
        help="skip the trackers without tracking training on the ImageNet features (correlation, dcf)",
    )
    add_export_dir_argument(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--out", help="also write the JSON result to this file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json
    import sys

    from bdtrack.cli.export import load_net
    from bdtrack.config import parse_exit_policy
    from bdtrack.evaluation.speed import BenchConfig, format_table, run_bench
    from bdtrack.utils.io import atomic_write_text
    from bdtrack.utils.threads import resolve_threads

    for backend in args.backends:
        if backend not in ("torch", "onnxruntime", "openvino"):
            raise UsageError(f"--backends: {backend!r} is not one of torch, onnxruntime, openvino")
    for prec in args.precisions:
        if prec not in ("fp32", "bf16", "int8"):
            raise UsageError(f"--precisions: {prec!r} is not one of fp32, bf16, int8")
    policies = tuple(parse_exit_policy(policy, source="--policies") for policy in args.policies)
    if args.frames < 1 or args.warmup < 0:
        raise UsageError(f"--frames {args.frames} must be >= 1 and --warmup {args.warmup} >= 0")
    net = load_net(args.weights, args.model)
    weights = args.weights or f"random weights of {args.model} (seed 0)"
    if args.spread_gates:
        from bdtrack.evaluation.speed import MovingTargetClip, spread_exit_gates

        spread_exit_gates(net, MovingTargetClip(60, args.size))
        weights += ", exit gates spread (--spread-gates)"
    cfg = BenchConfig(
        frames=args.frames,
        warmup=args.warmup,
        size=args.size,
        threads=resolve_threads(args.threads),
        backends=args.backends,
        precisions=args.precisions,
        policies=policies,
        sweep=not args.no_sweep,
        opencv=() if args.no_opencv else ("KCF", "CSRT"),
        feature_peers=() if args.no_feature_peers else ("correlation", "dcf"),
        export_dir=args.export_dir,
        bf16=args.bf16,
        track_overrides=tuple(args.override),
    )
    result = run_bench(net, cfg, progress=lambda msg: print(f"bench: {msg}", file=sys.stderr, flush=True))
    result["weights"] = weights
    text = json.dumps(result, indent=1)
    if args.out:
        atomic_write_text(args.out, text + "\n")
    print(text if args.json else f"weights: {weights}\n" + format_table(result))
    return 0

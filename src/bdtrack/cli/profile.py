"""``bdtrack profile``: parameters, MACs and latency of the network at every exit depth."""

from __future__ import annotations

import argparse
import json

from bdtrack.cli.options import add_command, add_device_argument, add_model_argument, add_threads_argument


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "profile",
        help="params, MACs and CPU latency at every exit depth",
        description="Count the parameters and multiply-accumulates of the network at every exit depth "
        "(exactly, and as thop counts them, the paper's convention) and time one network call per depth.",
        examples=["bdtrack profile", "bdtrack profile --json --no-latency", "bdtrack profile --threads 1 --runs 50"],
    )
    add_model_argument(p, help="model preset (default: %(default)s)")
    p.add_argument("--weights", help="checkpoint to profile instead of a fresh network of --model")
    add_device_argument(p, default="cpu")
    add_threads_argument(p, default="all")
    p.add_argument("--runs", type=int, default=30, help="timed runs per depth (median reported)")
    p.add_argument("--no-latency", action="store_true", help="count only, do not time")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import torch

    from bdtrack.evaluation.speed import track_step_ms
    from bdtrack.models import build_model
    from bdtrack.models.checkpoint import load_model
    from bdtrack.models.profile import profile
    from bdtrack.utils.env import environment_info, resolve_device
    from bdtrack.utils.threads import resolve_threads, set_threads

    set_threads(resolve_threads(args.threads))
    net = load_model(args.weights, model=args.model) if args.weights else build_model(args.model)
    net = net.to(resolve_device(args.device)).eval()
    costs = profile(net, latency=not args.no_latency, runs=args.runs)
    track_ms = None if args.no_latency else track_step_ms(net, runs=args.runs)
    full, first = costs[-1], costs[0]
    result = {
        "model": net.cfg.name,
        "params_full_M": full.params / 1e6,
        "params_min_M": first.params / 1e6,
        "params_thop_full_M": full.params_thop / 1e6,
        "params_thop_min_M": first.params_thop / 1e6,
        "macs_full_G": full.macs / 1e9,
        "macs_min_G": first.macs / 1e9,
        "macs_thop_full_G": full.macs_thop / 1e9,
        "macs_thop_min_G": first.macs_thop / 1e9,
        "latency_ms": {str(c.blocks): c.latency_ms for c in costs} if not args.no_latency else {},
        "track_ms_full": track_ms,
        "depths": [c.__dict__ for c in costs],
        "device": str(next(net.parameters()).device),
        "threads": torch.get_num_threads(),
        "environment": environment_info(),
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{net.cfg.name}: cost at each exit depth (batch 1, {result['device']}, {result['threads']} threads)")
    print("MACs: all multiply-accumulates (FlopCounterMode, math attention); thop: Conv/Linear modules only,")
    print("      as thop-based tables (the paper's) count. Params thop: without the bare position embeddings.")
    print(f"{'blocks':>6} {'params M':>9} {'thop M':>7} {'MACs G':>7} {'thop G':>7} {'net ms':>7}")
    for c in costs:
        lat = f"{c.latency_ms:7.2f}" if c.latency_ms is not None else "      -"
        print(
            f"{c.blocks:>6} {c.params / 1e6:9.3f} {c.params_thop / 1e6:7.3f} {c.macs / 1e9:7.3f} "
            f"{c.macs_thop / 1e9:7.3f} {lat}"
        )
    if track_ms is not None:
        print(f"track() step at full depth (crop + network + window + map-back, 1280x720 frame): {track_ms:.2f} ms")
    return 0

"""End-to-end tracking speed on a GPU with CUDA graphs, one prepared run: ``python benchmarks/gpu_cuda_graphs.py``.

The network's pieces (stem, blocks, head and one graph per exit depth k = n_enf .. L) are captured as CUDA
graphs at batch 1 under fp16 or bf16 autocast (:mod:`bdtrack.tracking.engines_cuda`); the exit rule runs on
the host between replays, as for every backend. Each row tracks the same synthetic clip
(:class:`bdtrack.evaluation.speed.MovingTargetClip`, 1280×720 by default) through :class:`bdtrack.tracking.Tracker`:
the search crop and the map-back on the CPU, the network on the device. Rows:

* ``eager fp32 POLICY``: the PyTorch tracker as it is (``TorchEngine``), the reference of the last column;
* ``eager PREC POLICY``: the same under autocast;
* ``graphs PREC POLICY``: the captured pieces (``pieces PREC POLICY`` where graphs are off: the same code
  run eagerly, which is what a machine without CUDA checks).

The last column is the mean IoU and the share of frames with the same exit depth against ``eager fp32``
under the same policy, frame by frame along each tracker's own path. Timings are medians after the
warm-up frames; CUDA graphs are captured before the first timed frame. Without ``--weights`` the network
has random weights of ``--model`` (``--spread-gates`` makes its exits vary from frame to frame).

Usage: ``python benchmarks/gpu_cuda_graphs.py [--device cuda:0] [--precisions fp16,bf16]
[--policies dynamic,full] [--weights FILE | --model bdtrack_deit_tiny --spread-gates] [--frames 300]``.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import torch

from bdtrack.cli.export import load_net
from bdtrack.config import TrackConfig
from bdtrack.evaluation.speed import MovingTargetClip, Row, TimedEngine, box_iou, spread_exit_gates, time_tracker
from bdtrack.tracking.engine import TorchEngine
from bdtrack.tracking.engines_cuda import DTYPES, cuda_graph_engine
from bdtrack.tracking.tracker import Tracker
from bdtrack.utils.env import resolve_device
from bdtrack.utils.threads import resolve_threads


def _csv(text: str) -> tuple[str, ...]:
    return tuple(p.strip() for p in text.split(",") if p.strip())


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="auto", help="auto (CUDA when available, else CPU), cuda:N or cpu")
    p.add_argument("--precisions", type=_csv, default=("fp16", "bf16"), help="comma-separated: fp16, bf16, fp32")
    p.add_argument("--policies", type=_csv, default=("dynamic", "full"), help="dynamic, full, fixed:k")
    p.add_argument("--weights", help="checkpoint; default: random weights of --model")
    p.add_argument("--model", default="bdtrack_deit_tiny", help="preset for random weights")
    p.add_argument("--spread-gates", action="store_true", help="random weights: make exits vary by frame")
    p.add_argument("--frames", type=int, default=300, help="timed frames per row")
    p.add_argument("--warmup", type=int, default=30, help="untimed frames first")
    p.add_argument("--size", default="1280x720", help="frame size WxH")
    p.add_argument("--threads", default="auto", help="PyTorch CPU threads: N, auto or all")
    p.add_argument("--no-eager", action="store_true", help="skip the eager rows in reduced precision")
    p.add_argument("--graphs", choices=("auto", "on", "off"), default="auto", help="auto: on for CUDA devices")
    p.add_argument("--json", help="also write the rows as JSON to this file")
    args = p.parse_args(argv)
    for prec in args.precisions:
        if prec not in DTYPES:
            p.error(f"--precisions: {prec!r} is not one of {', '.join(DTYPES)}")
    return args


def _time(tracker: Tracker, timed: TimedEngine, clip: MovingTargetClip, warmup: int, row: Row, device) -> Row:
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return time_tracker(tracker, timed, clip, warmup, row)


def run(args: argparse.Namespace) -> dict:
    threads = resolve_threads(args.threads)
    torch.set_num_threads(threads)
    device = resolve_device(args.device)
    graphs = {"auto": device.type == "cuda", "on": True, "off": False}[args.graphs]
    w, h = (int(v) for v in args.size.lower().split("x"))
    clip = MovingTargetClip(args.frames + args.warmup + 1, (h, w))
    net = load_net(args.weights, args.model).to(device).eval()
    if args.spread_gates:
        spread_exit_gates(net, MovingTargetClip(60, (h, w)))
    sizes = (net.cfg.template_size, net.cfg.search_size)
    rows: list[Row] = []
    for policy in args.policies:
        config = TrackConfig(exit_policy=policy)
        plan = [("eager", "fp32")]
        plan += [("eager", p) for p in args.precisions if p != "fp32" and not args.no_eager]
        plan += [("graphs" if graphs else "pieces", p) for p in args.precisions]
        reference = None
        for kind, precision in plan:
            row = Row(f"{kind} {precision} {policy}", kind, precision, policy)
            print(f"gpu_cuda_graphs: {row.name}", file=sys.stderr, flush=True)
            if kind == "eager":
                engine = TorchEngine(net, device, policy, precision)
            else:
                engine = cuda_graph_engine(net, device, precision, policy, graphs=graphs)
                engine.prepare()  # every capture before the timed frames
            timed = TimedEngine(engine)
            _time(Tracker(timed, config, *sizes), timed, clip, args.warmup, row, device)
            if hasattr(engine, "stats"):
                row.extra["replays_per_frame"] = engine.stats["requests"] / max(engine.stats["frames"], 1)
            if reference is None:
                reference = row
            else:
                ious = [box_iou(a, b) for a, b in zip(row.boxes, reference.boxes, strict=True)]
                row.extra["iou_vs_eager_fp32"] = float(np.mean(ious))
                row.extra["same_exit_vs_eager_fp32"] = float(np.mean(np.equal(row.exit_layers, reference.exit_layers)))
            rows.append(row)
    return {
        "device": str(device),
        "device_name": torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu",
        "graphs": graphs,
        "torch": torch.__version__,
        "cuda": torch.version.cuda,
        "threads": threads,
        "model": net.cfg.name,
        "weights": args.weights or f"random weights of {args.model}" + (", gates spread" if args.spread_gates else ""),
        "clip": {"size": [w, h], "frames": args.frames, "warmup": args.warmup},
        "rows": [r.summary() for r in rows],
    }


def format_table(result: dict) -> str:
    lines = [
        f"device {result['device']} ({result['device_name']}); CUDA graphs {'on' if result['graphs'] else 'off'}; "
        f"torch {result['torch']}, CUDA {result['cuda']}, {result['threads']} CPU "
        f"thread(s); model {result['model']}, {result['weights']}",
        f"clip {result['clip']['size'][0]}x{result['clip']['size'][1]}, {result['clip']['frames']} timed frames after "
        f"{result['clip']['warmup']} warm-up; ms are medians (p10-p90); track() = crop + network + decode",
        "",
        "| configuration | network ms | track() ms | FPS | exit mean | replays/frame | IoU / same exit vs eager fp32 |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in result["rows"]:

        def ms(s: dict) -> str:
            return f"{s['median']:.2f} ({s['p10']:.2f}-{s['p90']:.2f})"

        agree = (
            f"{r['iou_vs_eager_fp32']:.3f} / {100 * r['same_exit_vs_eager_fp32']:.0f}%"
            if "iou_vs_eager_fp32" in r
            else "(reference)"
        )
        replays = f"{r['replays_per_frame']:.2f}" if "replays_per_frame" in r else "-"
        lines.append(
            f"| {r['name']} | {ms(r['net_ms'])} | {ms(r['track_ms'])} | {r['fps']:.1f} | {r['exit_mean']:.2f} | "
            f"{replays} | {agree} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    result = run(args)
    print(format_table(result))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

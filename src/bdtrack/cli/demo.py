"""``bdtrack demo``: generate a synthetic UAV clip, track it, and compare BDTrack with OpenCV's trackers.

No data and no network needed: the clip comes from the synthetic generator (test-split photographs,
which the bundled model never saw), the model is the one bundled with the package.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from bdtrack.cli.data_synth import parse_size
from bdtrack.cli.options import add_backend_arguments, add_command, add_device_argument, add_threads_argument

PEERS = ("kcf", "csrt")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "demo",
        help="track a generated UAV clip with the bundled model, beside KCF and CSRT",
        description="Generate a synthetic UAV clip (no data, no network needed), track it with the bundled "
        "model (dynamic and full depth) and OpenCV's KCF and CSRT, and write the boxes, success and "
        "precision plots and an annotated video to --out.",
        examples=["bdtrack demo", "bdtrack demo --frames 300 --seed 3 --out demo_3 --threads 1"],
    )
    p.add_argument("--out", default="demo_out", help="output folder (default: demo_out)")
    p.add_argument("--weights", help="checkpoint to use instead of the bundled model")
    p.add_argument("--frames", type=int, default=150, help="clip length (default: 150)")
    p.add_argument("--seed", type=int, default=1, help="generator seed of the clip (test-split photographs; default 1)")
    p.add_argument("--size", type=parse_size, default="640x360", metavar="WxH", help="frame size (default: 640x360)")
    add_device_argument(p, default="cpu")
    add_threads_argument(p)
    add_backend_arguments(p)
    p.set_defaults(func=run)


def _run_tracker(tracker, frames, init_box) -> tuple[list, list[int], list[float]]:
    boxes, blocks, times = [tuple(float(v) for v in init_box)], [], []
    tracker.initialize(frames[0], init_box)
    for frame in frames[1:]:
        t0 = time.perf_counter()
        res = tracker.track(frame)
        times.append(time.perf_counter() - t0)
        boxes.append(res.box)
        blocks.append(res.exit_layer)
    return boxes, blocks, times


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from bdtrack.config import TrackConfig
    from bdtrack.data.annotations import write_boxes
    from bdtrack.data.synth import generate_sequence
    from bdtrack.evaluation.metrics import score_sequence, summarize
    from bdtrack.evaluation.peers import OpenCVTracker
    from bdtrack.evaluation.plots import plot_curves
    from bdtrack.models.checkpoint import BUNDLED_WEIGHTS, load_model
    from bdtrack.tracking import Tracker
    from bdtrack.tracking.video import VideoWriter, draw_result
    from bdtrack.utils.threads import resolve_threads, set_threads

    threads = resolve_threads(args.threads)
    set_threads(threads)
    out = Path(args.out)
    w, h = args.size
    t0 = time.perf_counter()
    clip = generate_sequence(args.seed, "test", 0, (w, h), args.frames)
    gt = clip.boxes
    print(
        f"generated a {len(clip.frames)}-frame {w}x{h} clip (seed {args.seed}) in {time.perf_counter() - t0:.1f} s; "
        f"attributes: {' '.join(k for k, v in clip.attributes.items() if v) or 'none'}"
    )

    weights = args.weights or (BUNDLED_WEIGHTS if BUNDLED_WEIGHTS.is_file() else None)
    net = load_model(weights)
    source = str(weights) if weights else "untrained network (no bundled model in this build)"
    runs: dict[str, tuple] = {}
    for policy in ("dynamic", "full"):
        tracker = Tracker.from_net(
            net,
            TrackConfig(exit_policy=policy),
            device=args.device,
            precision=args.precision,
            backend=args.backend,
            export_dir=args.export_dir,
            threads=threads,
        )
        runs[f"BDTrack ({policy})"] = _run_tracker(tracker, clip.frames, gt[0])
    for name in PEERS:
        runs[f"OpenCV {name.upper()}"] = _run_tracker(OpenCVTracker(name), clip.frames, gt[0])

    out.mkdir(parents=True, exist_ok=True)
    summaries = {}
    rows = []
    for name, (boxes, blocks, times) in runs.items():
        pred = np.asarray(boxes)
        write_boxes(out / f"{name.lower().replace(' ', '_').replace('(', '').replace(')', '')}.txt", pred)
        summary = summarize([score_sequence(pred, gt, name="demo")])
        summaries[name] = summary
        fps = len(times) / sum(times)
        mean_blocks = f"{np.mean(blocks):.2f}" if name.startswith("BDTrack") else "-"
        rows.append((name, 100 * summary.auc, 100 * summary.precision_20, fps, mean_blocks))
    plot_curves(summaries, "success", "Success plot of OPE on the demo clip", out / "success.png")
    plot_curves(summaries, "precision", "Precision plot of OPE on the demo clip", out / "precision.png")

    dyn_boxes, dyn_blocks, _ = runs["BDTrack (dynamic)"]
    with VideoWriter(out / "demo.mp4", 25) as writer:
        for i, frame in enumerate(clip.frames):
            canvas = frame.copy()
            if np.all(np.isfinite(gt[i])):
                draw_result(canvas, gt[i], color=(255, 255, 255))
            for peer, color in zip(PEERS, ((0, 165, 255), (255, 0, 255)), strict=True):
                draw_result(canvas, runs[f"OpenCV {peer.upper()}"][0][i], color=color)
            draw_result(canvas, dyn_boxes[i], None, dyn_blocks[i - 1] if i else None, color=(0, 220, 0))
            writer.write(canvas)

    print(f"model: {source}; backend {args.backend}, precision {args.precision}")
    print("score convention: bdtrack (success AUC over 21 thresholds, precision at 20 px); FPS: track() calls")
    print(f"| {'tracker':<18} | {'AUC':>5} | {'P@20':>5} | {'FPS':>7} | {'mean blocks':>11} |")
    print(f"|{'-' * 20}|{'-' * 7}|{'-' * 7}|{'-' * 9}|{'-' * 13}|")
    for name, auc, p20, fps, blocks in rows:
        print(f"| {name:<18} | {auc:5.1f} | {p20:5.1f} | {fps:7.1f} | {blocks:>11} |")
    print(f"video (white: ground truth, green: BDTrack, orange: KCF, magenta: CSRT): {out / 'demo.mp4'}")
    print(f"plots: {out / 'success.png'}, {out / 'precision.png'}")
    return 0

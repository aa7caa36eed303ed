"""``bdtrack track SOURCE --init x,y,w,h``: follow a target through a video, a frame folder or a camera."""

from __future__ import annotations

import argparse
import time

# bdtrack.tracking.engines_export.BACKENDS, spelled out here so that parsing does not import torch
BACKENDS = ("torch", "onnxruntime", "openvino")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("track", help="track one target through a video, a folder of frames or a camera")
    p.add_argument("source", help="video file, folder of frames, or camera index (0, 1, ...)")
    p.add_argument("--init", required=True, metavar="X,Y,W,H", help="the target's box in the first frame, pixels")
    p.add_argument(
        "--weights",
        help="checkpoint (.safetensors/.pt, or OSTrack .pth.tar with --trust-pickle); default: the bundled model",
    )
    p.add_argument("--model", default="bdtrack_deit_tiny", help="preset used when the checkpoint has no config")
    p.add_argument("--trust-pickle", action="store_true", help="allow unpickling OSTrack/AVTrack checkpoints")
    p.add_argument("--exit-policy", default="dynamic", help="dynamic, full or fixed:k (default: dynamic)")
    p.add_argument("--device", default="auto", help="auto, cpu, cuda, cuda:1, ...")
    p.add_argument("--out", help="write an annotated video here (.mp4)")
    p.add_argument("--boxes", help="write one x,y,w,h line per frame here")
    p.add_argument("--max-frames", type=int, default=0, help="stop after this many frames (0: all)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_backend_arguments(p)
    p.set_defaults(func=run)


def add_backend_arguments(p: argparse.ArgumentParser) -> None:
    """``--backend`` and ``--precision``, as ``Tracker.from_weights`` / ``from_net`` take them."""
    p.add_argument(
        "--backend",
        default="torch",
        choices=BACKENDS,
        help="what runs the network (exported backends export it on first use and cache it; default: torch)",
    )
    p.add_argument("--precision", default="fp32", choices=("fp32", "bf16"), help="fp32 or bf16 (default: fp32)")


def run(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    from bdtrack.config import TrackConfig
    from bdtrack.data.annotations import write_boxes
    from bdtrack.tracking import Tracker
    from bdtrack.tracking.frames import parse_box
    from bdtrack.tracking.video import FrameSource, VideoWriter, draw_result

    init = parse_box(args.init, "--init")
    tracker = Tracker.from_weights(
        args.weights,
        TrackConfig(exit_policy=args.exit_policy),
        model=args.model,
        device=args.device,
        trust_pickle=args.trust_pickle,
        backend=args.backend,
        precision=args.precision,
    )
    source = FrameSource(args.source)
    writer = VideoWriter(args.out, source.fps) if args.out else None
    boxes, blocks, times = [], [], []
    total = len(source) or None
    if args.max_frames and total:
        total = min(total, args.max_frames)
    bar = tqdm(source, total=total, unit="frame", disable=args.no_progress, desc="track")
    try:
        for i, (name, frame) in enumerate(bar):
            if args.max_frames and i >= args.max_frames:
                break
            t0 = time.perf_counter()
            if i == 0:
                tracker.initialize(frame, init, where=f"--init box on frame {name}")
                box, score, layer = tuple(init), None, None
            else:
                res = tracker.track(frame)
                box, score, layer = res.box, res.score, res.exit_layer
                blocks.append(layer)
            times.append(time.perf_counter() - t0)
            boxes.append(box)
            if writer:
                writer.write(draw_result(frame.copy(), box, score, layer))
            if i and i % 10 == 0:
                bar.set_postfix(fps=f"{(len(times) - 1) / max(sum(times[1:]), 1e-9):.1f}")
    finally:
        bar.close()
        source.close()
        if writer:
            writer.close()
    if args.boxes:
        write_boxes(args.boxes, np.asarray(boxes))
    n = len(boxes)
    fps = (n - 1) / sum(times[1:]) if n > 1 else float("nan")
    mean_blocks = float(np.mean(blocks)) if blocks else float("nan")
    print(f"tracked {n} frames from {args.source}: {fps:.1f} FPS (track() only), mean blocks {mean_blocks:.2f}")
    if args.boxes:
        print(f"boxes: {args.boxes}")
    if args.out:
        print(f"video: {args.out}")
    return 0

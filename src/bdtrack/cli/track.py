"""``bdtrack track SOURCE --init x,y,w,h``: follow a target through a video, a frame folder or a camera.

Boxes are written as they come (one line per frame, ``--boxes``), so an undecodable frame, a camera
stopped with Ctrl-C or a SIGTERM keeps every box so far; on SIGINT or SIGTERM the frame in progress
finishes, the video is closed playable, and the command exits with 128 + the signal's number.
"""

from __future__ import annotations

import argparse
import time

from bdtrack.cli.options import (
    add_backend_arguments,
    add_checkpoint_arguments,
    add_command,
    add_device_argument,
    add_exit_policy_argument,
    add_progress_argument,
    add_threads_argument,
    add_tracker_argument,
    check_network_options,
    init_box,
    non_negative_int,
    output_file,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "track",
        help="track one target through a video, a folder of frames or a camera",
        description="Track one target from the box given for the first frame. Writes the boxes (one "
        "x,y,w,h,score,state line per frame, as they come) and an annotated video; Ctrl-C or SIGTERM stops it "
        "cleanly, keeping both. Pick the box with 'bdtrack pick SOURCE' when you do not know its pixels.",
        examples=[
            "bdtrack track video.mp4 --init 412,230,38,22 --out tracked.mp4 --boxes boxes.txt",
            "bdtrack track frames/ --init @init.txt --tracker opencv:csrt --boxes csrt.txt",
            "bdtrack track 0 --init 300,200,50,50 --threads 2        # camera 0, until Ctrl-C",
        ],
    )
    p.add_argument("source", help="video file, folder of frames, or camera index (0, 1, ...)")
    p.add_argument(
        "--init",
        required=True,
        type=init_box,
        metavar="X,Y,W,H|@FILE",
        help="the target's box in the first frame, in pixels, or @FILE: the first box of a box file "
        "(as 'bdtrack pick --save' writes it)",
    )
    add_tracker_argument(p)
    add_checkpoint_arguments(p)
    add_exit_policy_argument(p)
    add_device_argument(p)
    add_threads_argument(p)
    add_backend_arguments(p, precision="auto")
    p.add_argument("--out", type=output_file, help="write an annotated video here (.mp4)")
    p.add_argument(
        "--boxes",
        type=output_file,
        help="write one x,y,w,h,score,state line per frame here, as they come (state: init on the first frame, "
        "then tracked, uncertain or lost)",
    )
    p.add_argument("--max-frames", type=non_negative_int, default=0, help="stop after this many frames (0: all)")
    add_progress_argument(p)
    p.set_defaults(func=run)


def build(args: argparse.Namespace, threads: int):
    """The tracker ``--tracker`` names, with its options."""
    from bdtrack.evaluation.runner import TrackerSpec, build_tracker, parse_tracker
    from bdtrack.tracking import Tracker

    kind, name = parse_tracker(args.tracker)
    if kind in ("opencv", "correlation", "dcf", "static"):
        return build_tracker(TrackerSpec(kind, name, device=args.device, threads=threads))
    return Tracker.from_weights(
        args.weights,
        model=args.model,
        device=args.device,
        trust_pickle=args.trust_pickle,
        backend=args.backend,
        precision=args.precision,
        export_dir=args.export_dir,
        threads=threads,
        overrides=[f"exit_policy={args.exit_policy}"],
    )


def run(args: argparse.Namespace) -> int:
    import contextlib

    import numpy as np
    from tqdm import tqdm

    from bdtrack.data.annotations import BoxWriter
    from bdtrack.tracking.video import FrameSource, VideoWriter, draw_result
    from bdtrack.utils.signals import stop_on_signals
    from bdtrack.utils.threads import resolve_threads, set_threads

    check_network_options(args)
    threads = resolve_threads(args.threads)
    set_threads(threads)
    source = FrameSource(args.source)
    opencv = args.tracker != "bdtrack"  # an OpenCV peer or the correlation baseline: no blocks
    blocks, times = [], []
    n = 0
    with contextlib.ExitStack() as stack:
        stack.callback(source.close)
        tracker = build(args, threads)
        if getattr(tracker, "backend", None) is not None:
            print(f"{tracker.backend.describe()}, {tracker.backend.describe_precision()}")
        stop = stack.enter_context(stop_on_signals())
        boxes = stack.enter_context(BoxWriter(args.boxes)) if args.boxes else None
        writer = stack.enter_context(VideoWriter(args.out, source.fps)) if args.out else None
        total = len(source) or None
        if args.max_frames and total:
            total = min(total, args.max_frames)
        bar = stack.enter_context(tqdm(source, total=total, unit="frame", disable=args.no_progress, desc="track"))
        for i, (name, frame) in enumerate(bar):
            if stop or (args.max_frames and i >= args.max_frames):
                break
            t0 = time.perf_counter()
            if i == 0:
                tracker.initialize(frame, args.init, where=f"--init box on frame {name}")
                box, score, layer, state = tuple(args.init), None, None, "init"
            else:
                res = tracker.track(frame)
                box, score, layer, state = res.box, res.score, None if opencv else res.exit_layer, res.state
                blocks.append(layer)
            times.append(time.perf_counter() - t0)
            n += 1
            if boxes:
                boxes.write(box, (f"{1.0 if score is None else score:.4f}", state))
            if writer:
                writer.write(draw_result(frame.copy(), box, score, layer))
            if i and i % 10 == 0:
                bar.set_postfix(fps=f"{(len(times) - 1) / max(sum(times[1:]), 1e-9):.1f}")
    fps = (n - 1) / sum(times[1:]) if n > 1 else float("nan")
    line = (
        f"tracked {n} frames from {args.source} with {args.tracker}: {fps:.1f} FPS (track() only; threads: {threads})"
    )
    if not opencv:
        line += f", mean blocks {float(np.mean(blocks)) if blocks else float('nan'):.2f}"
    print(line)
    if args.boxes:
        print(f"boxes: {args.boxes}")
    if args.out:
        print(f"video: {args.out}")
    if stop:
        print(f"stopped by {stop.name} after {n} frames")
        return 128 + stop.signum
    return 0

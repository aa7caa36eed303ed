"""``bdtrack demo``: generate a short clip, track it, write an annotated video and print what happened."""

from __future__ import annotations

import argparse
import time
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="track a short generated clip and report (no data or network needed)")
    p.add_argument("--out", default="demo_out", help="output folder (default: demo_out)")
    p.add_argument("--weights", help="checkpoint to use instead of the bundled model")
    p.add_argument("--frames", type=int, default=40, help="clip length")
    p.add_argument("--device", default="cpu", help="device (default: cpu)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=run)


def _moving_target_clip(n: int, seed: int):
    """A textured patch gliding over a textured ground, with its exact boxes."""
    import cv2
    import numpy as np

    rng = np.random.default_rng(seed)
    h, w = 360, 640
    ground = cv2.GaussianBlur(rng.integers(40, 200, (h, w, 3), dtype=np.uint8), (0, 0), 3)
    patch = cv2.resize(rng.integers(0, 255, (6, 6, 3), dtype=np.uint8), (36, 28), interpolation=cv2.INTER_NEAREST)
    frames, boxes = [], []
    for i in range(n):
        x = 120 + 7.0 * i + 20 * np.sin(i / 6)
        y = 150 + 40 * np.sin(i / 9)
        f = ground.copy()
        xi, yi = round(x), round(y)
        f[yi : yi + 28, xi : xi + 36] = patch
        frames.append(f)
        boxes.append((xi, yi, 36, 28))
    return frames, np.asarray(boxes, dtype=np.float64)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from bdtrack.config import TrackConfig
    from bdtrack.data.annotations import write_boxes
    from bdtrack.tracking import Tracker
    from bdtrack.tracking.video import VideoWriter, draw_result

    out = Path(args.out)
    frames, gt = _moving_target_clip(args.frames, args.seed)
    tracker = Tracker.from_weights(args.weights, TrackConfig(), device=args.device)
    boxes, blocks, times = [gt[0]], [], []
    with VideoWriter(out / "demo.mp4", 25) as writer:
        tracker.initialize(frames[0], gt[0])
        writer.write(draw_result(frames[0].copy(), gt[0]))
        for f in frames[1:]:
            t0 = time.perf_counter()
            res = tracker.track(f)
            times.append(time.perf_counter() - t0)
            boxes.append(res.box)
            blocks.append(res.exit_layer)
            writer.write(draw_result(f.copy(), res.box, res.score, res.exit_layer))
    boxes_arr = np.asarray(boxes)
    write_boxes(out / "boxes.txt", boxes_arr)
    ctr_err = np.linalg.norm((boxes_arr[:, :2] + boxes_arr[:, 2:] / 2) - (gt[:, :2] + gt[:, 2:] / 2), axis=1)
    print(
        f"demo: tracked {len(frames)} generated frames; {len(times) / sum(times):.1f} FPS; "
        f"mean blocks {np.mean(blocks):.2f}; mean centre error {ctr_err.mean():.1f} px"
    )
    print(f"video: {out / 'demo.mp4'}; boxes: {out / 'boxes.txt'}")
    return 0

"""One whole-frame search of re-detection, three ways in one process, in alternating rounds: tiles, three
appearance proposals with their features in PyTorch, and with them in OpenVINO. The bundled model runs in
OpenVINO at the precision asked for, on a frame of the bench clip; prints each way's median ms and crops.

    python benchmarks/whole_frame_search.py [--precision fp32|bf16] [--size HxW] [--rounds 3] [--threads 1]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from bdtrack.config import track_config
from bdtrack.evaluation.speed import MovingTargetClip, time_whole_frame_search
from bdtrack.models.checkpoint import load_model
from bdtrack.tracking.tracker import Tracker


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--precision", default="fp32", choices=("fp32", "bf16"))
    p.add_argument("--size", default="720x1280", help="frame (height)x(width) (default: 720x1280)")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    h, w = (int(v) for v in args.size.split("x"))
    net = load_model(None)
    clip = MovingTargetClip(3, (h, w))
    base = Tracker.from_net(
        net, track_config(net.track_defaults), backend="openvino", precision=args.precision, threads=args.threads
    )
    print(base.backend.describe(), base.backend.describe_precision())
    # (redetect_search, backend choice handed to the tracker: None runs the proposals' features in PyTorch)
    ways = {
        "tiles": ("tiles", None),
        "proposals, features in PyTorch": ("proposals", None),
        "proposals, features in OpenVINO": ("proposals", base.backend),
    }
    times: dict[str, list[float]] = {name: [] for name in ways}
    crops: dict[str, int] = {}
    for _ in range(args.rounds):
        for name, (search, choice) in ways.items():
            cfg = track_config(net.track_defaults, [f"redetect_search={search}"])
            sizes = (net.cfg.template_size, net.cfg.search_size)
            tracker = Tracker(base.engine, cfg, *sizes, backend=choice, threads=args.threads)
            r = time_whole_frame_search(tracker, clip, runs=3)
            times[name].append(r["whole_frame_search_ms"])
            crops[name] = r["whole_frame_tiles"]
    for name, ms in times.items():
        print(f"{name} ({crops[name]} crops): median {np.median(ms):.1f} ms over {len(ms)} rounds")


if __name__ == "__main__":
    main()

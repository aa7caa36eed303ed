"""Per-frame agreement of every backend and precision with PyTorch fp32, on the same crops.

The PyTorch fp32 tracker follows a synthetic clip; every search crop it makes is handed to each other
engine too, so the comparison is frame by frame on identical inputs (no drift between paths). For each
engine: the mean and minimum IoU of the box decoded from its maps (windowed argmax, in crop
coordinates) with PyTorch fp32's, and the share of frames with the same exit depth. A second pair of
columns lets each tracker follow its own path (what a user sees).

Usage: ``python benchmarks/parity.py [--frames 120] [--model bdtrack_deit_tiny] [--spread-gates]``.
Random weights; ``--spread-gates`` rescales the exit gates so that exits vary (see
``bdtrack.evaluation.speed.spread_exit_gates``).
"""

from __future__ import annotations

import argparse
import tempfile

import numpy as np
import torch

from bdtrack.config import TrackConfig
from bdtrack.evaluation.speed import MovingTargetClip, box_iou, spread_exit_gates
from bdtrack.models import build_model
from bdtrack.models.head import decode_boxes, hann_window
from bdtrack.tracking import Tracker
from bdtrack.tracking.engine import TorchEngine
from bdtrack.tracking.engines_export import build_export_engine


def crop_box(out, window: torch.Tensor) -> tuple[float, float, float, float]:
    """(x, y, w, h) in normalised crop coordinates at the windowed argmax."""
    score = torch.from_numpy(out.score_map)[None, None] * window
    box, _ = decode_boxes(score, torch.from_numpy(out.size_map)[None], torch.from_numpy(out.offset_map)[None])
    cx, cy, w, h = box[0].tolist()
    return cx - w / 2, cy - h / 2, w, h


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--model", default="bdtrack_deit_tiny")
    ap.add_argument("--spread-gates", action="store_true")
    ap.add_argument("--policy", default="dynamic")
    args = ap.parse_args()
    torch.manual_seed(0)
    net = build_model(args.model).eval()
    clip = MovingTargetClip(args.frames + 1, (720, 1280))
    if args.spread_gates:
        spread_exit_gates(net, MovingTargetClip(60, (720, 1280), seed=5))
    crops: dict[str, object] = {"search": []}

    class Recorder(TorchEngine):
        def set_template(self, template: np.ndarray) -> None:
            crops["template"] = template.copy()
            super().set_template(template)

        def run(self, search: np.ndarray):
            crops["search"].append(search.copy())
            return super().run(search)

    config = TrackConfig(exit_policy=args.policy)
    ref_tracker = Tracker(Recorder(net, exit_policy=args.policy), config, 128, 256)
    ref_tracker.initialize(clip.frame(0), clip.box(0))
    ref_path = [ref_tracker.track(clip.frame(i)) for i in range(1, len(clip))]
    window = hann_window(net.cfg.feat_size)[None, None]
    with tempfile.TemporaryDirectory() as tmp:
        engines = {
            "torch bf16": lambda: TorchEngine(net, exit_policy=args.policy, precision="bf16"),
            "onnxruntime fp32": lambda: build_export_engine(net, "onnxruntime", "fp32", args.policy, tmp),
            "openvino fp32": lambda: build_export_engine(net, "openvino", "fp32", args.policy, tmp),
            "openvino bf16": lambda: build_export_engine(net, "openvino", "bf16", args.policy, tmp),
        }
        ref = TorchEngine(net, exit_policy=args.policy)
        ref.set_template(crops["template"])
        ref_out = [ref.run(x) for x in crops["search"]]
        gates = "spread" if args.spread_gates else "as built"
        print(f"{args.model}, policy {args.policy}, {args.frames} frames, gates {gates}")
        print(f"PyTorch fp32 exit depths: {np.bincount([o.exit_layer for o in ref_out]).tolist()} (count by depth)")
        print("| engine | same crops: mean IoU | min IoU | same exit | own path: mean IoU | same exit |")
        print("|---|---|---|---|---|---|")
        for name, make in engines.items():
            engine = make()
            engine.set_template(crops["template"])
            outs = [engine.run(x) for x in crops["search"]]
            ious = [box_iou(crop_box(a, window), crop_box(b, window)) for a, b in zip(outs, ref_out, strict=True)]
            same = np.mean([a.exit_layer == b.exit_layer for a, b in zip(outs, ref_out, strict=True)])
            tracker = Tracker(make(), config, 128, 256)
            tracker.initialize(clip.frame(0), clip.box(0))
            path = [tracker.track(clip.frame(i)) for i in range(1, len(clip))]
            own_iou = np.mean([box_iou(a.box, b.box) for a, b in zip(path, ref_path, strict=True)])
            own_same = np.mean([a.exit_layer == b.exit_layer for a, b in zip(path, ref_path, strict=True)])
            print(
                f"| {name} | {np.mean(ious):.4f} | {np.min(ious):.4f} | {100 * same:.1f}% | {own_iou:.4f} | "
                f"{100 * own_same:.1f}% |"
            )


if __name__ == "__main__":
    main()

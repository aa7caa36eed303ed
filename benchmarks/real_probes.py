"""Two probes of the real-footage splits (``realclips``) that ``bdtrack eval`` does not give.

``correlation``: the training-free correlation tracker at another feature stride and crop size (what
resolution the stem's features allow without any training); prints the mean AUC over the split's
targets, and per target.

``open-loop``: a bdtrack model's raw box on every frame with the search crop centred on the *true*
previous box (the tracker's state reset to the truth before each frame, so errors never compound; argmax
box, full depth): median log ratios of width and height to the truth, and the median centre error over
the true box's side sqrt(w·h). A size head that makes tall targets square shows as a large width ratio.

    python benchmarks/real_probes.py correlation --root CACHE --split real --stride 16 --crop 128
    python benchmarks/real_probes.py open-loop --root CACHE --split val --weights model.safetensors
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from bdtrack.config import TrackConfig
from bdtrack.data.benchmarks.realclips import load_realclips
from bdtrack.evaluation.metrics import score_sequence
from bdtrack.tracking import Tracker
from bdtrack.tracking.correlation import CorrelationTracker


def correlation(sequences, stride: int, crop: int) -> None:
    aucs = {}
    for seq in sequences:
        tracker = CorrelationTracker(stride=stride, crop_size=crop)
        tracker.initialize(seq.frame(0), seq.boxes[0])
        boxes = [seq.boxes[0]] + [tracker.track(seq.frame(i)).box for i in range(1, len(seq))]
        aucs[seq.name] = score_sequence(np.asarray(boxes), seq.boxes, absent=~seq.visible).auc
    print(f"correlation stride {stride} crop {crop}: mean AUC {100 * np.mean(list(aucs.values())):.1f}")
    for name, auc in aucs.items():
        print(f"  {name}: {100 * auc:.1f}")


def open_loop(sequences, weights: str) -> None:
    tracker = Tracker.from_weights(
        weights, TrackConfig(box_update="argmax", redetect=False, exit_policy="full"), backend="torch"
    )
    log_w, log_h, err = [], [], []
    for seq in sequences:
        tracker.initialize(seq.frame(0), seq.boxes[0])
        for i in range(1, len(seq)):
            prev, truth = seq.boxes[i - 1], seq.boxes[i]
            if not (np.isfinite(prev).all() and np.isfinite(truth).all()):
                continue
            tracker._box = np.asarray(prev, dtype=np.float64)  # the state reset to the truth: open loop
            x, y, w, h = tracker.track(seq.frame(i)).box
            log_w.append(np.log(w / truth[2]))
            log_h.append(np.log(h / truth[3]))
            dc = np.hypot(x + w / 2 - truth[0] - truth[2] / 2, y + h / 2 - truth[1] - truth[3] / 2)
            err.append(dc / np.sqrt(truth[2] * truth[3]))
    lw, lh = float(np.median(log_w)), float(np.median(log_h))
    print(
        f"{weights}: {len(log_w)} frames, median log w/w_true {lw:+.2f}, log h/h_true {lh:+.2f} "
        f"(area x{np.exp(np.median(np.add(log_w, log_h))):.2f}), median centre error / side {np.median(err):.2f}"
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("probe", choices=("correlation", "open-loop"))
    p.add_argument("--root", required=True, help="realclips frame cache")
    p.add_argument("--split", default="real", help="realclips split (real, val, animation, all)")
    p.add_argument("--stride", type=int, default=8)
    p.add_argument("--crop", type=int, default=256)
    p.add_argument("--weights", help="bdtrack weights (open-loop)")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    sequences = load_realclips(args.root, args.split)
    if args.probe == "correlation":
        correlation(sequences, args.stride, args.crop)
    else:
        if not args.weights:
            p.error("open-loop needs --weights")
        open_loop(sequences, args.weights)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Are a tracker's boxes the right size? Size and centre bias on the frames where it holds the target.

For each results folder (one tracker's ``bdtrack eval`` output for one benchmark), takes the frames after
the first whose ground truth is valid and whose predicted box overlaps it with IoU > ``--min-iou``, and
prints their mean IoU, the mean and spread of log(w_pred / w_gt) and log(h_pred / h_gt) (0 = right size,
+0.1 = 10.5 % too large), and the centre offset in target widths and heights, overall and by target
size (sqrt(w h) of the ground truth, in pixels). A tracker with a low OP75 but a good P@20 finds its
target and draws the wrong box: this says whether the box is too large, too small or just noisy.

Usage: ``python benchmarks/box_fit.py --dataset uav123 --root ROOT RESULTS_DIR [RESULTS_DIR ...]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from bdtrack.data.catalog import load_dataset
from bdtrack.data.registry import DatasetLayoutError
from bdtrack.data.sequence import valid_boxes
from bdtrack.evaluation import results as rf
from bdtrack.evaluation.metrics import centers, iou

SIZE_BINS = ((0, 20), (20, 35), (35, 60), (60, float("inf")))


def fit_stats(pred: np.ndarray, gt: np.ndarray) -> dict[str, np.ndarray]:
    """Per-frame IoU, log size ratios, normalised centre offsets and target size of matched rows."""
    ratio_w, ratio_h = np.log(pred[:, 2] / gt[:, 2]), np.log(pred[:, 3] / gt[:, 3])
    dx, dy = ((centers(pred) - centers(gt)) / gt[:, 2:4]).T
    return {
        "iou": iou(pred, gt),
        "lw": ratio_w,
        "lh": ratio_h,
        "dx": dx,
        "dy": dy,
        "size": np.sqrt(gt[:, 2] * gt[:, 3]),
    }


def _line(label: str, s: dict[str, np.ndarray], keep: np.ndarray) -> str:
    if not keep.any():
        return f"  {label:14s} no frames"
    m = {k: v[keep] for k, v in s.items()}
    return (
        f"  {label:14s} {int(keep.sum()):6d} frames  IoU {m['iou'].mean():.3f}  "
        f"log w {m['lw'].mean():+.3f} (sd {m['lw'].std():.3f})  log h {m['lh'].mean():+.3f} (sd {m['lh'].std():.3f})  "
        f"centre {m['dx'].mean():+.3f} w, {m['dy'].mean():+.3f} h"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("results", nargs="+", type=Path, help="results folders of one benchmark")
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--root", help="dataset root (default: $BDTRACK_DATA)")
    ap.add_argument("--split", help="split (default: the dataset's first)")
    ap.add_argument("--min-iou", type=float, default=0.3, help="frames that count as held (default: 0.3)")
    args = ap.parse_args()
    try:
        sequences = load_dataset(args.dataset, args.root, args.split)
    except DatasetLayoutError as err:
        raise SystemExit(f"--dataset {args.dataset} --root {args.root}: {err}") from None
    if not sequences:
        raise SystemExit(f"--dataset {args.dataset} --root {args.root}: no sequences")
    for folder in args.results:
        preds, gts = [], []
        for seq in sequences:
            path = rf.find_result(folder, seq.name)
            if path is None:
                raise SystemExit(f"{folder}: no result file for sequence {seq.name} (expected {folder}/{seq.name}.txt)")
            pred = rf.read_result(path)
            if len(pred) != len(seq.boxes):
                raise SystemExit(f"{path}: {len(pred)} rows for {len(seq.boxes)} frames of {seq.name}")
            rows = np.flatnonzero(seq.visible)
            rows = rows[rows > 0]
            preds.append(pred[rows])
            gts.append(seq.boxes[rows])
        pred, gt = np.concatenate(preds), np.concatenate(gts)
        ok = valid_boxes(pred)
        s = fit_stats(pred[ok], gt[ok])
        held = s["iou"] > args.min_iou
        print(f"{folder}: {len(gt)} scored frames, {int(held.sum())} with IoU > {args.min_iou}")
        print(_line("all sizes", s, held))
        for lo, hi in SIZE_BINS:
            label = f"{lo}-{hi:g} px" if np.isfinite(hi) else f">= {lo} px"
            print(_line(label, s, held & (s["size"] >= lo) & (s["size"] < hi)))


if __name__ == "__main__":
    main()

"""Why a lost track rarely comes back (issue 13): the default tracker's frames, then two probes on them.

    python benchmarks/redetect_probe.py run LONG_VAL OUT [-o key=value ...]   # per-sequence OUT/<seq>.npz
    python benchmarks/redetect_probe.py cues OUT                              # lost-state cues
    python benchmarks/redetect_probe.py redetect LONG_VAL OUT                 # proposals and acceptance

``run``: the bundled model's default tracker (auto backend, one thread) over every sequence of a UAV123-
layout folder; per frame its box, score, state, IoU with the truth and a stem cue: the cosine of the first
frame's correlation kernel (bdtrack.tracking.correlation) with the EfficientNet-Lite0 stride-8 features
around the box (the best of the 4 × 4 centre cells of a factor-2, 128-px crop).

``cues``: how well the score (mean of the last 1, 5 or 10 frames), the stem cue and their product tell
lost frames (IoU < 0.1 or no target) from the others: ROC AUC, and the best min(precision, recall) of a
threshold; also the precision and recall of the state the tracker reported.

``redetect``: on up to 60 frames per sequence where the tracker reported ``lost`` while the target was in
view and the box was off it (seed 0), with the true box as the last confident box (the best case): is the
target's centre within half a side of the first / any appearance proposal, does the network's best cell in
a search crop centred on the truth reach the acceptance threshold, and does the best proposal crop's?
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from bdtrack.config import track_config
from bdtrack.data.benchmarks.uav123 import load_uav123
from bdtrack.data.crops import crop_window, warp_crop
from bdtrack.evaluation.calibrate import roc_auc
from bdtrack.evaluation.calibration import LOST_IOU, history_mean, precision_recall, truly_below
from bdtrack.evaluation.metrics import iou
from bdtrack.models.checkpoint import load_model
from bdtrack.tracking import Tracker
from bdtrack.tracking.correlation import CorrelationTracker, cosine_response
from bdtrack.tracking.frames import to_rgb

STATES = ("tracked", "uncertain", "lost")


def run(root: Path, out: Path, overrides: list[str]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    net = load_model(None)
    for seq in load_uav123(root):
        dst = out / f"{seq.name}.npz"
        if dst.exists():
            continue
        tracker = Tracker.from_net(net, track_config(net.track_defaults, overrides), threads=1)
        corr = CorrelationTracker()
        gt = seq.boxes
        tracker.initialize(seq.frame(0), gt[0])
        corr.initialize(seq.frame(0), gt[0])
        boxes, scores, states, verify = [gt[0]], [1.0], [0], [1.0]
        for i in range(1, len(seq)):
            frame = seq.frame(i)
            res = tracker.track(frame)
            boxes.append(res.box)
            scores.append(res.score)
            states.append(STATES.index(res.state))
            win = crop_window(np.asarray(res.box, float), 2.0, 128, mode="exact")
            resp = cosine_response(corr.features_of(warp_crop(to_rgb(frame, "bgr", "frame"), win)), corr._kernel)[0, 0]
            c = resp.shape[-1] // 2
            verify.append(float(resp[c - 2 : c + 2, c - 2 : c + 2].max()))
        boxes = np.asarray(boxes)
        ious = np.where(np.isfinite(gt).all(1), iou(boxes, gt), np.nan)
        np.savez(
            dst, boxes=boxes, scores=np.asarray(scores), states=np.asarray(states), verify=np.asarray(verify), iou=ious
        )
        print(seq.name, "done", flush=True)


def cues(out: Path) -> None:
    data = [np.load(f) for f in sorted(out.glob("*.npz"))]
    lost = np.concatenate([truly_below(d["iou"], LOST_IOU)[1:] for d in data])
    called = np.concatenate([d["states"][1:] == 2 for d in data])
    print(f"{len(data)} sequences, {len(lost)} frames, {lost.mean():.3f} of them lost")
    p, r = precision_recall(called, lost)
    print(f"the reported lost state: precision {p:.2f}, recall {r:.2f}")
    for w in (1, 5, 10):
        s = np.concatenate([history_mean(d["scores"], w)[1:] for d in data])
        v = np.concatenate([history_mean(d["verify"], w)[1:] for d in data])
        print(
            f"mean of {w} frames, ROC AUC for lost: score {roc_auc(-s, lost):.3f}, stem cue "
            f"{roc_auc(-v, lost):.3f}, product {roc_auc(-s * v, lost):.3f}"
        )
        for name, c in (("score", s), ("stem cue", v)):
            rows = [(t, *precision_recall(c < t, lost)) for t in np.quantile(c, np.linspace(0.01, 0.99, 99))]
            t, p, r = max(rows, key=lambda row: min(row[1], row[2]))
            print(f"  {name} < {t:.3f}: precision {p:.2f}, recall {r:.2f}")


def redetect(root: Path, out: Path) -> None:
    net = load_model(None)
    rng = np.random.default_rng(0)
    first, any_, truth_ok, prop_ok = [], [], [], []
    accept = None
    for seq in load_uav123(root):
        f = out / f"{seq.name}.npz"
        if not f.exists():
            continue
        d, gt = np.load(f), seq.boxes
        frames = np.flatnonzero((d["states"] == 2) & np.isfinite(gt).all(1) & ~(d["iou"] >= 0.1))
        if len(frames) == 0:
            continue
        tracker = Tracker.from_net(net, net.track_defaults, threads=1)
        tracker.initialize(seq.frame(0), gt[0])
        cfg = tracker.config
        accept = cfg.resume_threshold
        for i in rng.choice(frames, min(60, len(frames)), replace=False):
            image, g = to_rgb(seq.frame(int(i)), "bgr", "frame"), gt[i]
            tracker._anchor = g.copy()
            side, cx, cy = np.sqrt(g[2] * g[3]), g[0] + g[2] / 2, g[1] + g[3] / 2
            dist = [np.hypot(px - cx, py - cy) / side for px, py, _ in tracker.proposals(image, g)]
            first.append(dist[0] < 0.5)
            any_.append(min(dist) < 0.5)
            win = tracker._crop_window(g, cfg.search_factor, tracker.search_size)
            out_truth = tracker.engine.run(np.ascontiguousarray(warp_crop(image, win)))
            truth_ok.append(tracker._candidate(out_truth, win, image.shape[:2], g)[1] >= accept)
            best = max(
                tracker._candidate(
                    tracker.engine.run(np.ascontiguousarray(warp_crop(image, w))), w, image.shape[:2], g
                )[1]
                for w in tracker.whole_frame_windows(image)
            )
            prop_ok.append(best >= accept)
        print(seq.name, len(frames), "lost frames with the target in view", flush=True)
    print(
        f"{len(first)} frames: the first proposal on the target {np.mean(first):.2f}, any "
        f"{np.mean(any_):.2f}; the network's best cell reaches {accept} in a crop centred on the truth "
        f"{np.mean(truth_ok):.2f}, in the best proposal's crop {np.mean(prop_ok):.2f}"
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("probe", choices=("run", "cues", "redetect"))
    p.add_argument("paths", nargs="+", type=Path, help="run/redetect: ROOT OUT; cues: OUT")
    p.add_argument("-o", dest="override", action="append", default=[], help="tracker key=value (run)")
    args = p.parse_args()
    torch.set_num_threads(1)
    if args.probe == "run":
        run(args.paths[0], args.paths[1], args.override)
    elif args.probe == "cues":
        cues(args.paths[0])
    else:
        redetect(args.paths[0], args.paths[1])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

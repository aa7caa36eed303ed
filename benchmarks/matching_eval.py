"""Scores the matching tracker (bdtrack.tracking.matching) beside the correlation baseline, per variant.

    python benchmarks/matching_eval.py --weights RUN/matching.pt --realclips CACHE --split val \
        --variant wi0.3:window_influence=0.3,size_lr=1.0 --variant held:size_lr=0 --correlation
    python benchmarks/matching_eval.py --weights RUN/matching.pt --uav123 SYNTH_FOLDER --sequences 30 ...
    python benchmarks/matching_eval.py --weights RUN/matching.pt --realclips CACHE --split real --open-loop-size 0.2

Prints AUC / P@20 (``bdtrack`` convention, absent frames as the benchmark marks them) per variant and,
with ``--per-target``, per sequence; ``--out`` writes result files that ``bdtrack analyze`` and
``benchmarks/paired_bootstrap.py`` read.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from bdtrack.evaluation.metrics import score_sequence, summarize
from bdtrack.evaluation.results import write_sequence
from bdtrack.tracking.correlation import CorrelationTracker
from bdtrack.tracking.matching import MatchingTracker


def run(tracker, seq) -> tuple[np.ndarray, list[float]]:
    t0 = time.perf_counter()
    tracker.initialize(seq.frame(0), seq.boxes[0])
    boxes, times = [seq.boxes[0]], [time.perf_counter() - t0]
    for i in range(1, len(seq)):
        frame = seq.frame(i)
        t0 = time.perf_counter()
        boxes.append(tracker.track(frame).box)
        times.append(time.perf_counter() - t0)
    return np.asarray(boxes), times


def open_loop_size(weights: str, sequences, sigma: float) -> None:
    """Can the head measure size? Every second frame, the search crop is centred on the true previous box
    with its width and height scaled by e^N(0, sigma); prints how the head's log change correlates with
    the true correction (size_lr 1, so the change is the head's × the peak's score)."""
    pred, true = [], []
    for seq in sequences:
        tracker = MatchingTracker(weights, size_lr=1.0)
        tracker.initialize(seq.frame(0), seq.boxes[0])
        for i in range(1, len(seq), 2):
            prev, truth = np.asarray(seq.boxes[i - 1], np.float64), seq.boxes[i]
            if not (np.isfinite(prev).all() and np.isfinite(truth).all()):
                continue
            sw, sh = np.exp(np.random.default_rng(i).normal(0.0, sigma, 2))
            cx, cy = prev[0] + prev[2] / 2, prev[1] + prev[3] / 2
            w, h = prev[2] * sw, prev[3] * sh
            tracker._box = np.array([cx - w / 2, cy - h / 2, w, h])  # the state set by hand: open loop
            box = tracker.track(seq.frame(i)).box
            pred.append([np.log(box[2] / w), np.log(box[3] / h)])
            true.append([np.log(truth[2] / w), np.log(truth[3] / h)])
    p, t = np.asarray(pred), np.asarray(true)
    corr = [np.corrcoef(p[:, k], t[:, k])[0, 1] for k in (0, 1)]
    print(
        f"open loop, sizes disturbed by e^N(0, {sigma}), {len(p)} frames: correlation of the head's log change with "
        f"the true one: width {corr[0]:.2f}, height {corr[1]:.2f}; mean error head {np.abs(p - t).mean(0).round(3)}, "
        f"no change {np.abs(t).mean(0).round(3)}"
    )


def variant(text: str) -> tuple[str, dict[str, float]]:
    name, _, rest = text.partition(":")
    kwargs = {k: float(v) for k, v in (kv.split("=") for kv in rest.split(",") if kv)}
    return name, kwargs


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", required=True)
    p.add_argument("--realclips", help="realclips frame cache")
    p.add_argument("--split", default="val")
    p.add_argument("--uav123", help="a UAV123-layout folder (bdtrack data synth)")
    p.add_argument("--sequences", type=int, default=0, help="the first N sequences only (0: all)")
    p.add_argument("--variant", action="append", default=[], help="NAME:key=value,... (MatchingTracker options)")
    p.add_argument("--correlation", action="store_true", help="also the correlation baseline")
    p.add_argument("--per-target", action="store_true")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--open-loop-size", type=float, metavar="SIGMA", help="the size probe instead of tracking")
    p.add_argument("--out", type=Path, help="also write OUT/<variant>/<seq>.txt result files (bdtrack analyze)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    if args.realclips:
        from bdtrack.data.benchmarks.realclips import load_realclips

        sequences = load_realclips(args.realclips, args.split)
    elif args.uav123:
        from bdtrack.data.benchmarks.uav123 import load_uav123

        sequences = load_uav123(Path(args.uav123))
    else:
        p.error("give --realclips or --uav123")
    if args.sequences:
        sequences = sequences[: args.sequences]
    if args.open_loop_size:
        open_loop_size(args.weights, sequences, args.open_loop_size)
        return 0
    makers = [
        (name, lambda kw=kw: MatchingTracker(args.weights, **kw))
        for name, kw in map(variant, args.variant or ["default:"])
    ]
    if args.correlation:
        makers.append(("correlation", CorrelationTracker))
    for name, make in makers:
        t0 = time.time()
        rows = []
        for seq in sequences:
            boxes, times = run(make(), seq)
            rows.append(score_sequence(boxes, seq.boxes, absent=~seq.visible, name=seq.name))
            if args.out:
                (args.out / name).mkdir(parents=True, exist_ok=True)
                write_sequence(args.out / name, seq.name, boxes, times)
        s = summarize(rows)
        print(f"{name}: AUC {100 * s.auc:.1f} P@20 {100 * s.precision_20:.1f} ({time.time() - t0:.0f} s)", flush=True)
        if args.per_target:
            for row in rows:
                print(f"  {row.name}: {100 * row.auc:.1f} / {100 * row.precision_at_20:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

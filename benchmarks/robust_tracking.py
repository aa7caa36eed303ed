"""Tracker variants on a benchmark in the UAV123 layout: AUC, box area ratio, lost-state precision/recall,
re-appearances recovered, and a calibration of the state thresholds.

``lost_precision`` / ``lost_recall`` score the ``lost`` state the tracker reported on each frame against
IoU < 0.1 (or no target). ``score_rule_*`` score the rule the calibration fits instead (the mean score of
the last ``state_window`` frames below ``lost_threshold``, recomputed from the reported scores): while a
lost track re-detects, its reported scores are the candidates', so the rule and the state differ there.
Before session 15 only the rule was reported, under the state's name.

    python benchmarks/robust_tracking.py ROOT --variant one_pass --variant default \
        --variant 'k0.1:penalty_k=0.1,size_lr=0.3' [--sequences 8] [--calibrate default] [--json OUT] \
        [--threads 2]

A variant is NAME or NAME:key=value,...; ``one_pass`` starts from ``TrackConfig.one_pass()`` (the paper),
every other name from the weights' tracking defaults (``TrackConfig()`` and what the weights store).
Choose defaults on a train-seed folder (validation), never on the test split.
Every variant runs with the same network (the bundled model unless --weights), in the ``auto`` backend with
``--threads`` threads (PyTorch's and the exported backend's). Frames are decoded as they are tracked, so a
long sequence is never held in memory.

``--tracker dcf`` runs the online filter (:class:`bdtrack.tracking.dcf.DCFTracker`) instead: a variant is
NAME or NAME:key=value,... of its keyword arguments (``redetect=false``, ``lost_threshold=0.3``), and
``--calibrate`` fits the state thresholds to its peak ratios (the peak over the running mean peak) in place of
the network's scores.
"""

from __future__ import annotations

import argparse
import functools
import json
import logging
import time
from pathlib import Path

import numpy as np

from bdtrack.config import TrackConfig, apply_overrides, track_config
from bdtrack.data.benchmarks.uav123 import load_uav123
from bdtrack.data.sequence import Sequence
from bdtrack.evaluation.calibration import (
    LOST_IOU,
    calibrate_states,
    lost_precision_recall,
    precision_recall,
    truly_below,
)
from bdtrack.evaluation.metrics import iou, score_sequence
from bdtrack.models.checkpoint import load_model
from bdtrack.tracking import Tracker

log = logging.getLogger("robust_tracking")


def parse_variant(text: str, defaults: dict) -> tuple[str, TrackConfig]:
    """NAME[:k=v,...]: ``one_pass`` names start from the paper's tracker, the others from the weights' own
    tracking defaults (``defaults``, as every tracker built on them), the overrides on top."""
    name, _, rest = text.partition(":")
    base = TrackConfig.one_pass() if name.startswith("one_pass") else track_config(defaults)
    overrides = [item for item in rest.split(",") if item]
    return name, apply_overrides(TrackConfig, base, overrides)


def state_precision_recall(states: list[list[str]], ious: list[np.ndarray]) -> tuple[float, float]:
    """Precision and recall of the ``lost`` state the tracker reported, against IoU < 0.1 or no target
    (first frames left out)."""
    called = np.concatenate([np.asarray(s[1:]) == "lost" for s in states])
    truth = np.concatenate([truly_below(i, LOST_IOU)[1:] for i in ious])
    return precision_recall(called, truth)


def reappearances(gt: np.ndarray, min_gap: int = 5) -> list[int]:
    """Frames where the target is back after at least ``min_gap`` frames without a box (NaN truth)."""
    visible = np.isfinite(gt).all(axis=1)
    out, gap = [], 0
    for t, v in enumerate(visible):
        if not v:
            gap += 1
            continue
        if gap >= min_gap and t > gap:
            out.append(t)
        gap = 0
    return out


def parse_dcf_variant(text: str) -> tuple[str, dict]:
    """NAME[:k=v,...] → (NAME, DCFTracker keyword arguments)."""
    from bdtrack.tracking.dcf import dcf_options

    name, _, rest = text.partition(":")
    return name, dcf_options([i for i in rest.split(",") if i], f"variant {text!r}:")


def run_variant(make, seq: Sequence) -> dict:
    """Tracks ``seq`` with the tracker ``make()`` builds; the DCF's peak ratios beside the scores."""
    gt = seq.boxes
    tracker = make()
    tracker.initialize(seq.frame(0), gt[0])
    boxes, scores, ratios, states, seconds = [tuple(gt[0])], [1.0], [1.0], ["tracked"], []
    for i in range(1, len(seq)):
        frame = seq.frame(i)
        t0 = time.perf_counter()
        res = tracker.track(frame)
        seconds.append(time.perf_counter() - t0)
        boxes.append(res.box)
        scores.append(res.score)
        ratios.append(getattr(tracker, "peak_ratio", res.score))
        states.append(res.state)
    return {
        "boxes": np.array(boxes),
        "scores": np.array(scores),
        "ratios": np.array(ratios),
        "states": states,
        "seconds": seconds,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("root")
    p.add_argument("--variant", action="append", required=True)
    p.add_argument("--sequences", type=int, default=0, help="first N sequences (0: all)")
    p.add_argument("--weights", default=None)
    p.add_argument("--calibrate", default=None, help="variant whose scores calibrate the state thresholds")
    p.add_argument("--json", default=None)
    p.add_argument("--threads", type=int, default=1, help="inference threads (default 1)")
    p.add_argument("--tracker", choices=("bdtrack", "dcf"), default="bdtrack", help="the network or the filter")
    args = p.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    import torch

    torch.set_num_threads(args.threads)
    if args.tracker == "dcf":
        from bdtrack.tracking.dcf import DCFTracker, dcf_defaults

        parsed = [parse_dcf_variant(v) for v in args.variant]
        makers = {n: functools.partial(DCFTracker, threads=args.threads, **kw) for n, kw in parsed}
        options = {n: {**dcf_defaults(), **kw} for n, kw in parsed}  # the lost rule each variant's state follows
        rules = {n: (o["lost_threshold"], o["state_window"]) for n, o in options.items()}
    else:
        net = load_model(args.weights)
        variants = [parse_variant(v, net.track_defaults) for v in args.variant]
        makers = {n: functools.partial(Tracker.from_net, net, cfg, threads=args.threads) for n, cfg in variants}
        rules = {n: (cfg.lost_threshold, cfg.state_window) for n, cfg in variants}
    sequences: list[Sequence] = load_uav123(Path(args.root))
    if args.sequences:
        sequences = sequences[: args.sequences]
    rows: dict[str, dict] = {
        name: {
            "auc": [],
            "ious": [],
            "scores": [],
            "states": [],
            "area": [],
            "recovered": [],
            "seconds": [],
            "foc_ov": [],
        }
        for name in makers
    }
    for seq in sequences:
        gt = seq.boxes
        back = reappearances(gt)
        for name in makers:
            r = run_variant(makers[name], seq)
            row = rows[name]
            score = score_sequence(r["boxes"], gt, name=seq.name)
            row["auc"].append(score.auc)
            ious = iou(r["boxes"], gt)
            ious = np.where(np.isfinite(gt).all(axis=1), ious, np.nan)
            row["ious"].append(ious)
            row["scores"].append(r["ratios"] if args.tracker == "dcf" else r["scores"])
            row["states"].append(r["states"])
            ok = np.isfinite(gt).all(axis=1) & (ious > 0.1)
            area = (r["boxes"][:, 2] * r["boxes"][:, 3]) / np.maximum(gt[:, 2] * gt[:, 3], 1e-9)
            row["area"].extend(area[ok].tolist())
            row["recovered"].extend(bool(np.nanmax(ious[t : t + 30], initial=0.0) > 0.5) for t in back)
            row["seconds"].extend(r["seconds"])
            if seq.attributes.get("FOC") or seq.attributes.get("OV"):
                row["foc_ov"].append(score.auc)
            log.info("%s %s AUC %.3f", seq.name, name, score.auc)
    report = {}
    for name, (lost_threshold, state_window) in rules.items():
        row = rows[name]
        lost_p, lost_r = state_precision_recall(row["states"], row["ious"])
        score_p, score_r = lost_precision_recall(row["scores"], row["ious"], lost_threshold, state_window)
        report[name] = {
            "auc": float(np.mean(row["auc"])),
            "auc_foc_ov": float(np.mean(row["foc_ov"])) if row["foc_ov"] else None,
            "foc_ov_sequences": len(row["foc_ov"]),
            "median_area_ratio": float(np.median(row["area"])) if row["area"] else None,
            "lost_precision": lost_p,
            "lost_recall": lost_r,
            "score_rule_precision": score_p,
            "score_rule_recall": score_r,
            "reappearances": len(row["recovered"]),
            "recovered_within_30": float(np.mean(row["recovered"])) if row["recovered"] else None,
            "ms_per_frame": 1000 * float(np.mean(row["seconds"])),
            "ms_per_frame_p99": 1000 * float(np.percentile(row["seconds"], 99)),
        }
        print(name, json.dumps(report[name]))
    if args.calibrate:
        row = rows[args.calibrate]
        cal = calibrate_states(row["scores"], row["ious"])
        report["calibration"] = {"variant": args.calibrate, **cal.__dict__, "overrides": cal.overrides()}
        print("calibration", json.dumps(report["calibration"]))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()

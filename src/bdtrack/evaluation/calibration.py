"""Calibrating the tracker's target state against the truth (the evaluator's side: it sees ground truth).

The tracker calls a frame ``lost`` while the mean score of its last ``state_window`` frames is below
``lost_threshold`` (:mod:`bdtrack.tracking.tracker`). Here those two values are picked on validation
frames, where a frame is truly lost when the box's IoU with the truth is below 0.1 or the target is not
visible at all (NaN truth). ``uncertain_threshold`` is picked the same way for single-frame scores
against IoU < 0.5. Run with ``redetect=off`` so that every score is a one-pass score (:func:`record_states` does).
``bdtrack calibrate --states`` stores the chosen values with the weights (``BDTrackNet.track_defaults``),
so every tracker built on them starts from them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from bdtrack.config import TrackConfig
    from bdtrack.data.sequence import Sequence as TrackSequence
    from bdtrack.models.bdtrack import BDTrackNet

LOST_IOU = 0.1
UNCERTAIN_IOU = 0.5
DEFAULT_WINDOWS = (1, 2, 3, 5, 8)
DEFAULT_THRESHOLDS = tuple(round(0.02 + 0.01 * i, 2) for i in range(79))  # 0.02 .. 0.80


@dataclass(frozen=True)
class StateCalibration:
    """Chosen thresholds and how the lost state does with them on the calibration frames.

    Attributes:
        lost_threshold: For ``TrackConfig.lost_threshold``.
        state_window: For ``TrackConfig.state_window``.
        uncertain_threshold: For ``TrackConfig.uncertain_threshold``.
        precision: Share of frames called lost that are lost (IoU < 0.1 or no target).
        recall: Share of lost frames called lost.
        frames: Frames scored (every frame after the first of each sequence).
        lost_frames: Of those, truly lost.
    """

    lost_threshold: float
    state_window: int
    uncertain_threshold: float
    precision: float
    recall: float
    frames: int
    lost_frames: int

    def values(self) -> dict[str, float | int]:
        """The TrackConfig values that apply it (as a model's tracking defaults)."""
        return {
            "lost_threshold": self.lost_threshold,
            "state_window": self.state_window,
            "uncertain_threshold": self.uncertain_threshold,
        }

    def overrides(self) -> list[str]:
        """The ``key=value`` TrackConfig overrides that apply it."""
        return [f"{k}={v}" for k, v in self.values().items()]


def history_mean(scores: np.ndarray, window: int) -> np.ndarray:
    """(N,) mean of the last ``window`` scores at every frame (fewer at the start), as the tracker keeps it."""
    scores = np.asarray(scores, dtype=np.float64)
    c = np.concatenate([[0.0], np.cumsum(scores)])
    idx = np.arange(1, len(scores) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def truly_below(ious: np.ndarray, level: float) -> np.ndarray:
    """Frames whose IoU is below ``level``, or whose truth is NaN (no target to be on)."""
    ious = np.asarray(ious, dtype=np.float64)
    return ~(ious >= level)


def precision_recall(called: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Precision and recall of ``called`` against ``truth`` (1.0 where nothing was called / nothing to find)."""
    called, truth = np.asarray(called, bool), np.asarray(truth, bool)
    hits = float((called & truth).sum())
    precision = hits / called.sum() if called.any() else 1.0
    recall = hits / truth.sum() if truth.any() else 1.0
    return precision, recall


def lost_precision_recall(
    scores: Sequence[np.ndarray], ious: Sequence[np.ndarray], threshold: float, window: int
) -> tuple[float, float]:
    """The lost state's precision and recall on sequences of (per-frame score, IoU), first frames left out."""
    called = np.concatenate([history_mean(s, window)[1:] < threshold for s in scores])
    truth = np.concatenate([truly_below(i, LOST_IOU)[1:] for i in ious])
    return precision_recall(called, truth)


def calibrate_states(
    scores: Sequence[np.ndarray],
    ious: Sequence[np.ndarray],
    windows: Sequence[int] = DEFAULT_WINDOWS,
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
) -> StateCalibration:
    """Picks (lost_threshold, state_window) with the largest min(precision, recall) of the lost state
    (ties: the larger F1), and uncertain_threshold with the largest F1 of ``score < t`` against IoU < 0.5.

    Args:
        scores: Per sequence, the tracker's (N,) scores (frame 0, the init frame, is left out).
        ious: Per sequence, (N,) IoU of its boxes with the truth, NaN where the truth is NaN.
    """
    if len(scores) != len(ious) or not scores:
        raise ValueError(f"calibration needs matching score and IoU sequences; got {len(scores)} and {len(ious)}")
    for s, i in zip(scores, ious, strict=True):
        if len(s) != len(i):
            raise ValueError(f"a sequence has {len(s)} scores but {len(i)} IoU values")
    truth = np.concatenate([truly_below(i, LOST_IOU)[1:] for i in ious])
    best, best_key = None, (-1.0, -1.0)
    for window in windows:
        means = np.concatenate([history_mean(s, window)[1:] for s in scores])
        for t in thresholds:
            p, r = precision_recall(means < t, truth)
            f1 = 2 * p * r / (p + r) if p + r > 0 else 0.0
            key = (min(p, r), f1)
            if key > best_key:
                best, best_key = (float(t), int(window), p, r), key
    lost_t, window, p, r = best
    flat = np.concatenate([np.asarray(s, np.float64)[1:] for s in scores])
    weak = np.concatenate([truly_below(i, UNCERTAIN_IOU)[1:] for i in ious])
    unc_t, unc_f1 = lost_t, -1.0
    for t in thresholds:
        if t < lost_t:
            continue
        up, ur = precision_recall(flat < t, weak)
        f1 = 2 * up * ur / (up + ur) if up + ur > 0 else 0.0
        if f1 > unc_f1:
            unc_t, unc_f1 = float(t), f1
    return StateCalibration(lost_t, window, unc_t, p, r, int(truth.size), int(truth.sum()))


def tracking_start(seq: TrackSequence) -> tuple[int, tuple[float, float, float, float]]:
    """The frames a calibration pass over ``seq`` tracks (those with a frame and a row) and its first box;
    a ValueError naming the sequence when it has fewer than two or its first box cannot start a track."""
    from bdtrack.data.sequence import valid_boxes

    n = min(len(seq.frames), len(seq.boxes))
    first = tuple(float(v) for v in seq.boxes[0])
    if n < 2 or not valid_boxes(seq.boxes[:1])[0]:
        raise ValueError(f"sequence {seq.name!r} has {n} frames or a first box {first} it cannot start")
    return n, first


def record_states(
    net: BDTrackNet, sequences: Sequence[TrackSequence], config: TrackConfig, device: str = "cpu"
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Tracks each sequence once with ``config`` and re-detection off (every score a one-pass score) and
    returns, per sequence, the (N,) scores (frame 0: 1.0) and the (N,) IoU with the truth, NaN where the
    truth is not a box or the dataset flags the target absent."""
    from bdtrack.data.sequence import read_frame, valid_boxes
    from bdtrack.evaluation.metrics import iou
    from bdtrack.tracking import Tracker

    tracker = Tracker.from_net(net, dataclasses.replace(config, redetect=False), device=device, backend="torch")
    all_scores, all_ious = [], []
    for seq in sequences:
        n, init = tracking_start(seq)
        tracker.initialize(read_frame(seq.frames[0], seq.name), init)
        boxes, scores = [seq.boxes[0]], [1.0]
        for i in range(1, n):
            result = tracker.track(read_frame(seq.frames[i], seq.name))
            boxes.append(result.box)
            scores.append(result.score)
        gt = np.asarray(seq.boxes[:n], np.float64)
        overlap = iou(np.asarray(boxes, np.float64), gt)
        gone = ~valid_boxes(gt)
        if seq.visible is not None:
            gone |= ~np.asarray(seq.visible[:n], bool)
        overlap[gone] = np.nan
        all_scores.append(np.asarray(scores, np.float64))
        all_ious.append(overlap)
    return all_scores, all_ious


@dataclass(frozen=True)
class StateChoice:
    """State thresholds chosen for a network on some sequences, beside how its current ones did there.

    Attributes:
        chosen: The calibration.
        before: The network's TrackConfig before (the package's defaults with its stored ones on top).
        before_precision: The lost state's precision with ``before``'s thresholds on the same frames.
        before_recall: Its recall.
        sequences: Sequences scored.
    """

    chosen: StateCalibration
    before: TrackConfig
    before_precision: float
    before_recall: float
    sequences: int

    def record(self, source: str) -> dict:
        """How the thresholds were chosen, for the weights' metadata (``source``: the data, e.g. a split)."""
        c, b = self.chosen, self.before
        previous = {"lost_threshold": b.lost_threshold, "state_window": b.state_window}
        return {
            "data": source,
            "sequences": self.sequences,
            "frames": c.frames,
            "lost_frames": c.lost_frames,
            "lost_precision": c.precision,
            "lost_recall": c.recall,
            "previous": {**previous, "uncertain_threshold": b.uncertain_threshold},
        }


def choose_states(net: BDTrackNet, sequences: Sequence[TrackSequence], device: str = "cpu") -> StateChoice:
    """Tracks ``sequences`` once with the network's own TrackConfig, re-detection off (:func:`record_states`),
    and picks the state thresholds on those frames (:func:`calibrate_states`)."""
    from bdtrack.config import track_config

    before = track_config(net.track_defaults)
    scores, ious = record_states(net, sequences, before, device)
    p0, r0 = lost_precision_recall(scores, ious, before.lost_threshold, before.state_window)
    return StateChoice(calibrate_states(scores, ious), before, p0, r0, len(sequences))

"""DEEM's exit threshold chosen on held-out sequences (``bdtrack calibrate``).

One pass over each sequence tracks at full depth and records, for every tracked frame, the exit score of
every gate and the box the head gives at every exit depth (n_enf … depth) of the same search crop. A
threshold θ then picks a depth per frame by the DEEM rule (:func:`bdtrack.models.exits.rule_depths`,
q = λ·Σe ≥ θ); its accuracy is the success AUC (and P@20) of the boxes at those depths, its cost the mean
depth. Open loop: every crop follows the full-depth track, so a threshold's boxes do not move later
crops. Check the chosen threshold with a closed-loop ``bdtrack eval``.

The threshold is stored as ``model.exit_eps = 1 − θ`` in a new weights file, which every backend reads
(the export manifest's exit rule comes from the model config).

The same records say how well each gate tells a safe exit from an unsafe one (:func:`gate_roc`): the gate
in front of block b (b blocks run) is scored against the oracle label of training, exit safe =
IoU_b ≥ IoU_full − δ, by the ROC AUC of its score e over the held-out frames (frames whose ground truth
is invalid or flagged absent left out).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from bdtrack.config import TrackConfig
from bdtrack.data.crops import crop_window
from bdtrack.data.sequence import Sequence, read_frame, valid_boxes
from bdtrack.evaluation.calibration import tracking_start
from bdtrack.evaluation.metrics import Convention, get_convention, iou, score_sequence, summarize
from bdtrack.models.bdtrack import BDTrackNet
from bdtrack.models.exits import rule_depths
from bdtrack.tracking.engine import EngineOutput, TorchEngine
from bdtrack.tracking.tracker import Tracker
from bdtrack.training.config import TrainConfig

log = logging.getLogger(__name__)

# The δ of training's oracle exit target (train.exit_delta), the default label the gates are scored against.
ORACLE_DELTA: float = next(f.default for f in dataclasses.fields(TrainConfig) if f.name == "exit_delta")


@dataclass
class SequenceRecord:
    """What one full-depth pass over a sequence saw.

    Attributes:
        name: Sequence name.
        gt: (N, 4) ground truth.
        absent: (N,) frames the dataset flags absent although their box is a box, or None.
        boxes: (N, D, 4) the box at each exit depth n_enf … depth (frame 0: the init box at every depth).
        scores: (N − 1, G) exit scores of the G gates for the tracked frames.
    """

    name: str
    gt: np.ndarray
    absent: np.ndarray | None
    boxes: np.ndarray
    scores: np.ndarray


@dataclass(frozen=True)
class Candidate:
    """One threshold on the held-out frames: mean blocks run, success AUC and P@20 (fractions)."""

    threshold: float
    mean_depth: float
    auc: float
    precision_20: float


@dataclass(frozen=True)
class GateROC:
    """How well one gate's score separates safe exits from unsafe ones on held-out frames.

    Attributes:
        blocks: Blocks run in front of the gate (it decides whether block ``blocks`` runs, 0-based).
        frames: Frames scored.
        safe: Frames where exiting here is safe (IoU_blocks ≥ IoU_full − δ).
        auc: ROC AUC of the gate's score for the safe label; NaN when every frame has the same label.
    """

    blocks: int
    frames: int
    safe: int
    auc: float


@dataclass
class Calibration:
    """The chosen threshold, the full-depth reference and every candidate tried (by threshold), and each
    gate's ROC AUC against the oracle exit label (``gates``; ``gate_auc`` over every gate's frames pooled)."""

    chosen: Candidate
    full: Candidate
    current: Candidate
    candidates: list[Candidate]
    sequences: int
    frames: int
    criterion: str
    gates: list[GateROC] = dataclasses.field(default_factory=list)
    gate_auc: float = float("nan")
    delta: float = ORACLE_DELTA


def roc_auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve of ``scores`` for the boolean ``labels``: the chance that a random positive
    scores above a random negative, ties counting one half (the Mann–Whitney U over n₊·n₋). NaN when a
    class is empty."""
    scores = np.asarray(scores, np.float64).ravel()
    labels = np.asarray(labels, bool).ravel()
    if scores.shape != labels.shape:
        raise ValueError(f"{scores.size} scores for {labels.size} labels")
    pos, neg = int(labels.sum()), int((~labels).sum())
    if pos == 0 or neg == 0:
        return float("nan")
    # Mid-ranks: tied scores share the mean of the ranks they span.
    _, inverse, counts = np.unique(scores, return_inverse=True, return_counts=True)
    ends = np.cumsum(counts)
    mid = ends - (counts - 1) / 2.0
    ranks = mid[inverse]
    return float((ranks[labels].sum() - pos * (pos + 1) / 2.0) / (pos * neg))


def gate_roc(scores: np.ndarray, ious: np.ndarray, n_enf: int, delta: float) -> tuple[list[GateROC], float]:
    """Each gate's ROC AUC against the oracle exit label, and the AUC of every gate's frames pooled.

    Args:
        scores: (N, G) exit scores of the gates in front of blocks n_enf … n_enf + G − 1.
        ious: (N, G + 1) IoU of the head at depths n_enf … n_enf + G (full depth last); rows with a NaN
            are left out.
        delta: The IoU an exit may lose against full depth (``train.exit_delta``).
    """
    scores = np.asarray(scores, np.float64)
    ious = np.asarray(ious, np.float64)
    if scores.ndim != 2 or ious.shape != (scores.shape[0], scores.shape[1] + 1):
        raise ValueError(f"gate scores {scores.shape} need IoUs of shape (N, G + 1); got {ious.shape}")
    keep = np.isfinite(ious).all(axis=1) & np.isfinite(scores).all(axis=1)
    scores, ious = scores[keep], ious[keep]
    safe = ious[:, :-1] >= ious[:, -1:] - delta
    gates = [
        GateROC(n_enf + j, len(scores), int(safe[:, j].sum()), roc_auc(scores[:, j], safe[:, j]))
        for j in range(scores.shape[1])
    ]
    return gates, roc_auc(scores, safe)


def record_ious(record: SequenceRecord) -> np.ndarray:
    """(N − 1, D) IoU of each tracked frame's box at each exit depth; NaN where the ground truth is invalid
    or flagged absent."""
    gt = np.asarray(record.gt[1 : len(record.boxes)], np.float64)
    out = np.stack([iou(record.boxes[1:, j], gt) for j in range(record.boxes.shape[1])], axis=1)
    bad = ~valid_boxes(gt)
    if record.absent is not None:
        bad |= np.asarray(record.absent[1 : len(record.boxes)], bool)
    out[bad] = np.nan
    return out


class EveryDepthEngine(TorchEngine):
    """A PyTorch engine that answers with full depth and keeps the maps of every exit depth and every
    gate's score of the last search crop (``outputs``, ``scores``)."""

    def __init__(self, net: BDTrackNet, device: torch.device | str = "cpu") -> None:
        super().__init__(net, device, exit_policy="full")
        self.depths = list(range(net.cfg.n_enf, net.cfg.depth + 1))
        self.outputs: list[EngineOutput] = []
        self.scores = np.zeros(0, np.float32)

    @torch.inference_mode()
    def run(self, search: np.ndarray) -> EngineOutput:
        assert self._template is not None, "set_template() first"
        tokens = self.net.tokens_by_depth(self._template, self._tensor(search))
        self.scores = np.array(
            [float(self.net.exit_score(g, tokens[g])[0]) for g in self.net.gated_blocks], dtype=np.float32
        )
        self.outputs = []
        for k in self.depths:
            maps = self.net.head(tokens[k])
            self.outputs.append(
                EngineOutput(
                    score_map=maps["score_map"][0, 0].float().cpu().numpy(),
                    size_map=maps["size_map"][0].float().cpu().numpy(),
                    offset_map=maps["offset_map"][0].float().cpu().numpy(),
                    exit_layer=k,
                )
            )
        return self.outputs[-1]


def record_sequence(tracker: Tracker, engine: EveryDepthEngine, seq: Sequence) -> SequenceRecord:
    """Tracks ``seq`` at full depth with ``tracker`` (built on ``engine``), decoding every depth's maps
    with the tracker's own window and map-back from the same crop."""
    n, init = tracking_start(seq)
    tracker.initialize(read_frame(seq.frames[0], seq.name), init)
    boxes = np.zeros((n, len(engine.depths), 4))
    boxes[0] = init
    scores = np.zeros((n - 1, len(engine.net.gated_blocks)), np.float32)
    cfg = tracker.config
    # The tracker's own crop, window and map-back for every depth: the full-depth answer moves the track,
    # the other depths' maps of the same crop are decoded from the same previous box.
    for i in range(1, n):
        frame = read_frame(seq.frames[i], seq.name)
        win = crop_window(np.asarray(tracker.box), cfg.search_factor, tracker.search_size, cfg.crop_mode)
        before = tracker._box.copy()
        result = tracker.track(frame)
        hw = frame.shape[:2]
        for j, out in enumerate(engine.outputs[:-1]):
            tracker._box = before  # a degenerate box falls back to the previous one, as in track()
            boxes[i, j] = tracker._decode(out, win, hw)[0]
        tracker._box = np.asarray(result.box, dtype=np.float64)
        boxes[i, -1] = result.box
        scores[i - 1] = engine.scores
    absent = None
    if seq.visible is not None:
        flags = valid_boxes(seq.boxes) & ~np.asarray(seq.visible, bool)
        absent = flags if flags.any() else None
    return SequenceRecord(seq.name, seq.boxes, absent, boxes, scores)


def evaluate_threshold(
    records: list[SequenceRecord], threshold: float, n_enf: int, depth: int, exit_lambda: float, conv: Convention
) -> Candidate:
    """Mean depth, AUC and P@20 of the DEEM rule at ``threshold`` on the recorded frames."""
    scored, depths = [], []
    for r in records:
        layer, _ = rule_depths(torch.from_numpy(r.scores).float(), n_enf, depth, exit_lambda, threshold)
        layer = layer.numpy()
        pred = np.concatenate([r.boxes[:1, -1], r.boxes[np.arange(1, len(r.boxes)), layer - n_enf]])
        scored.append(score_sequence(pred, r.gt, conv, r.absent, r.name))
        depths.append(layer)
    summary = summarize(scored, conv)
    return Candidate(threshold, float(np.concatenate(depths).mean()), summary.auc, summary.precision_20)


def candidate_thresholds(records: list[SequenceRecord], exit_lambda: float, count: int = 100) -> list[float]:
    """Thresholds between consecutive distinct cumulative scores q of the recorded frames (so that no q
    sits on a threshold), at most ``count`` of them spread over the quantiles, plus one below every q
    (exit at the first gate) and one above (never exit)."""
    q = np.unique(
        np.concatenate([exit_lambda * np.cumsum(r.scores.astype(np.float32), axis=1).ravel() for r in records])
    )
    if q.size == 0:
        raise ValueError("the recorded frames have no exit scores: the model has no gates to calibrate")
    mids = (q[:-1] + q[1:]) / 2
    if mids.size > count:
        mids = mids[np.unique(np.linspace(0, mids.size - 1, count).round().astype(int))]
    return [float(q[0]) - 1e-3, *map(float, mids), float(q[-1]) + 1e-3]


def calibrate(
    net: BDTrackNet,
    sequences: list[Sequence],
    target_depth: float | None = None,
    max_drop: float | None = None,
    track_config: TrackConfig | None = None,
    device: str = "cpu",
    convention: str | Convention = "bdtrack",
    count: int = 100,
    delta: float = ORACLE_DELTA,
) -> Calibration:
    """Picks the exit threshold on ``sequences`` by one of two criteria, and scores the gates.

    Args:
        target_depth: The most accurate threshold (AUC, then fewer blocks) whose mean depth is at most this.
        max_drop: The threshold of fewest mean blocks whose AUC is at most this many points (percent)
            below full depth's.
        track_config: Crop and window settings (the exit policy is ignored). Default: the paper's
            one-pass decode (:meth:`TrackConfig.one_pass`): every depth's box is decoded from the same
            crop as the argmax cell, which is what the recording can reproduce exactly; the size penalty
            and the score-weighted size update of the default tracker depend on the track's history.
        count: Thresholds tried, at most.
        delta: δ of the oracle exit label the gates' ROC AUC is measured against (default: training's
            ``train.exit_delta`` default).
    """
    if (target_depth is None) == (max_drop is None):
        raise ValueError("give exactly one of target_depth and max_drop")
    if net.exit_gates is None:
        raise ValueError(f"model {net.cfg.name!r} was built without DEEM (model.deem=false): no threshold to pick")
    cfg = net.cfg
    if target_depth is not None and not cfg.n_enf <= target_depth <= cfg.depth:
        raise ValueError(f"target mean depth {target_depth} lies outside [n_enf={cfg.n_enf}, depth={cfg.depth}]")
    if max_drop is not None and max_drop < 0:
        raise ValueError(f"largest AUC drop {max_drop} must not be negative")
    conv = get_convention(convention)
    engine = EveryDepthEngine(net, device)
    track_config = dataclasses.replace(track_config or TrackConfig.one_pass(), exit_policy="full")
    tracker = Tracker(engine, track_config, cfg.template_size, cfg.search_size)
    records = []
    for seq in sequences:
        records.append(record_sequence(tracker, engine, seq))
        log.info("calibration: recorded %s (%d frames)", seq.name, len(records[-1].boxes))
    if not records:
        raise ValueError("no sequences to calibrate on")

    def at(threshold: float) -> Candidate:
        return evaluate_threshold(records, threshold, cfg.n_enf, cfg.depth, cfg.exit_lambda, conv)

    candidates = [at(t) for t in candidate_thresholds(records, cfg.exit_lambda, count)]
    full, current = candidates[-1], at(cfg.exit_threshold)
    if target_depth is not None:
        fits = [c for c in candidates if c.mean_depth <= target_depth]
        if not fits:
            raise ValueError(
                f"no threshold reaches mean depth {target_depth}: the fewest is {candidates[0].mean_depth:.2f}"
            )
        chosen = max(fits, key=lambda c: (c.auc, -c.mean_depth))
        criterion = f"most accurate with mean depth <= {target_depth:g}"
    else:
        fits = [c for c in candidates if c.auc >= full.auc - max_drop / 100]
        chosen = min(fits, key=lambda c: (c.mean_depth, -c.auc))  # full depth always fits
        criterion = f"fewest blocks with AUC >= full depth's - {max_drop:g} points"
    frames = sum(len(r.scores) for r in records)
    gates, pooled = gate_roc(
        np.concatenate([r.scores for r in records]), np.concatenate([record_ious(r) for r in records]), cfg.n_enf, delta
    )
    return Calibration(chosen, full, current, candidates, len(records), frames, criterion, gates, pooled, delta)


def calibrated_copy(net: BDTrackNet, threshold: float) -> BDTrackNet:
    """The same weights under a model config whose exit threshold 1 − ε is ``threshold``."""
    cfg = dataclasses.replace(net.cfg, exit_eps=1.0 - threshold)
    out = BDTrackNet(cfg)
    out.load_state_dict(net.state_dict())
    out.track_defaults = dict(net.track_defaults)
    return out.to(next(net.parameters()).device).eval()


def save_calibrated(
    net: BDTrackNet,
    result: Calibration,
    path: str | Path,
    source: str,
    metadata: dict[str, str] | None = None,
    half: bool = False,
) -> Path:
    """Writes the weights of ``net`` with the chosen threshold, and how it was chosen, to ``path``
    (``half``: float16 tensors, as a shipped file stores them)."""
    import json

    from bdtrack.models.checkpoint import save_model

    c, f = result.chosen, result.full
    record = {
        "criterion": result.criterion,
        "threshold": c.threshold,
        "mean_depth": c.mean_depth,
        "auc": c.auc,
        "precision_20": c.precision_20,
        "full_depth_auc": f.auc,
        "previous_threshold": net.cfg.exit_threshold,
        "sequences": result.sequences,
        "frames": result.frames,
        "gate_roc_auc": result.gate_auc if np.isfinite(result.gate_auc) else None,
        "gate_roc_delta": result.delta,
        "source_weights": source,
        "open_loop": True,
    }
    extra = {**(metadata or {}), "calibration": json.dumps(record)}
    return save_model(calibrated_copy(net, c.threshold), path, half=half, extra_metadata=extra)

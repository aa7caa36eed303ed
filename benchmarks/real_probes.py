"""Four probes of the real-footage splits (``realclips``) that ``bdtrack eval`` does not give.

``correlation``: the training-free correlation tracker at another feature stride and crop size (what
resolution the stem's features allow without any training), or on the features of a DeiT-tiny distilled
from that stem (``--deit``); prints AUC and P@20 over the split's targets, and per target.

``open-loop``: a bdtrack model's raw box on every frame with the search crop centred on the *true*
previous box (the tracker's state reset to the truth before each frame, so errors never compound; argmax
box, full depth): median log ratios of width and height to the truth, and the median centre error over
the true box's side sqrt(w·h). A size head that makes tall targets square shows as a large width ratio.

``components``: which parts of a hybrid (EfficientNet-Lite stem) model help on real footage. The tracker
runs one pass (no re-detection, so that only the box's parts change) with each of its three parts, the
score map, the offset head and the size head, taken from the network or replaced by the training-free
part built on the network's own frozen stem features: the cosine correlation of the template's centre
features over the search crop's (the correlation baseline, on the tracker's own crop, aligned to its
cells), the correlation kernel's geometry for the offset, the previous size for the size. Prints AUC and
P@20 per variant (``bdtrack`` convention). The stem features are computed a second time in PyTorch, so
the variants' speed means nothing.

``headroom``: where a tracker's AUC is lost, position or size. Scores the true centres with the init
box's size held (what a tracker that never measures size could reach), and each results folder given
(``--results DIR``, as ``bdtrack eval`` writes them) with its centres kept and the true size put in (what
that tracker would score with a perfect size estimate). Absent frames keep the last visible true centre
and size.

    python benchmarks/real_probes.py correlation --root CACHE --split real --stride 16 --crop 128
    python benchmarks/real_probes.py correlation --root CACHE --split real --stride 16 --deit RUN/deit_tiny_lite0.pth
    python benchmarks/real_probes.py open-loop --root CACHE --split val --weights model.safetensors
    python benchmarks/real_probes.py components --root CACHE --split real --weights model.safetensors
    python benchmarks/real_probes.py headroom --root CACHE --split real --results results/dcf --results results/csrt
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
import torch.nn.functional as F

from bdtrack.config import TrackConfig
from bdtrack.data.benchmarks.realclips import load_realclips
from bdtrack.data.crops import warp_crop
from bdtrack.evaluation.metrics import score_sequence, summarize
from bdtrack.tracking import Tracker
from bdtrack.tracking.correlation import CorrelationTracker, cell_centred, centre_kernel, cosine_response
from bdtrack.tracking.engine import EngineOutput
from bdtrack.tracking.frames import check_box, to_rgb


def correlation(sequences, stride: int, crop: int, deit: str | None = None, deit_tokens: str = "head") -> None:
    rows = []
    for seq in sequences:
        tracker = CorrelationTracker(stride=stride, crop_size=crop, deit=deit, deit_tokens=deit_tokens)
        tracker.initialize(seq.frame(0), seq.boxes[0])
        boxes = [seq.boxes[0]] + [tracker.track(seq.frame(i)).box for i in range(1, len(seq))]
        rows.append(score_sequence(np.asarray(boxes), seq.boxes, absent=~seq.visible, name=seq.name))
    features = f"deit {deit} ({deit_tokens})" if deit else "lite0"
    s = summarize(rows)
    print(
        f"correlation stride {stride} crop {crop} features {features}: "
        f"AUC {100 * s.auc:.1f} P@20 {100 * s.precision_20:.1f}"
    )
    for row in rows:
        print(f"  {row.name}: {100 * row.auc:.1f} / {100 * row.precision_at_20:.1f}")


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


class PartsTracker(Tracker):
    """The one-pass tracker with its score map fused with the stem correlation (weight ``corr``) and,
    with ``kernel_offsets``, the correlation kernel's offsets in place of the offset head's."""

    corr = 0.0
    kernel_offsets = False

    def prepare(self, stride: int = 16) -> None:
        # The correlation baseline's stem features, kernel and response (bdtrack.tracking.correlation).
        self.stride = stride
        self.correlation = CorrelationTracker(stride=stride)

    def initialize(self, frame: np.ndarray, box: object, where: str = "init box") -> None:
        super().initialize(frame, box, where)
        image = to_rgb(frame, self.config.color, "init frame")
        init = check_box(box, image.shape[:2], where)
        win = self._crop_window(init, self.config.search_factor, self.search_size)
        f = self.correlation.features_of(warp_crop(image, win))
        cell = self.stride * win.side / self.search_size
        self.kernel, (oy, ox) = centre_kernel(f, init[2] / cell, init[3] / cell)
        self.kernel_offset = (ox, oy)  # the target's centre from the kernel's, in cells (x, y)

    def response(self, crop: np.ndarray) -> np.ndarray:
        """Cosine similarity of the kernel at every cell, each value at the kernel centre's cell."""
        r = cell_centred(cosine_response(self.correlation.features_of(crop), self.kernel), self.kernel)
        return r[0, 0].clamp_min(0).numpy()

    def parts(self, out: EngineOutput, search: np.ndarray) -> EngineOutput:
        """The network's maps for ``search`` with the correlation's parts in place of the chosen ones."""
        score, offset = out.score_map, out.offset_map
        if self.corr > 0:
            response = self.response(search)
            if response.shape != score.shape:
                response = F.adaptive_avg_pool2d(torch.from_numpy(response)[None], score.shape).numpy()[0]
            score = (1 - self.corr) * score + self.corr * response
        if self.kernel_offsets:
            ox, oy = self.kernel_offset
            offset = np.stack([np.full(score.shape, 0.5 + ox), np.full(score.shape, 0.5 + oy)]).astype(np.float32)
        return EngineOutput(score, out.size_map, offset, out.exit_layer, out.head_calls)


class PartsEngine:
    """The tracker's engine, its outputs passed through :meth:`PartsTracker.parts` (one-pass frames only)."""

    def __init__(self, engine, tracker: PartsTracker) -> None:
        self.engine, self.tracker = engine, tracker

    def set_template(self, template: np.ndarray) -> None:
        self.engine.set_template(template)

    def run(self, search: np.ndarray) -> EngineOutput:
        return self.tracker.parts(self.engine.run(search), search)


# (name, correlation weight, kernel offsets, overrides) of the components probe.
COMPONENTS = (
    ("network: score, offsets, size", 0.0, False, ()),
    ("network score and offsets, size held", 0.0, False, ("size_lr=0",)),
    ("correlation centre, size held", 1.0, True, ("size_lr=0", "penalty_k=0")),
    ("correlation score + network offsets, size held", 1.0, False, ("size_lr=0", "penalty_k=0")),
    ("correlation centre + network size", 1.0, True, ()),
    ("0.3 network + 0.7 correlation score, size held", 0.7, True, ("size_lr=0", "penalty_k=0")),
)


def components(sequences, weights: str, only: list[int] | None = None) -> None:
    print(f"{weights}: one pass, full depth, no re-detection; {len(sequences)} targets")
    print("| variant | AUC | P@20 |")
    print("|---|---:|---:|")
    for i, (name, corr, kernel_offsets, overrides) in enumerate(COMPONENTS):
        if only and i not in only:
            continue
        tracker = PartsTracker.from_weights(
            weights, backend="torch", overrides=["redetect=false", "exit_policy=full", *overrides]
        )
        tracker.prepare()
        tracker.engine = PartsEngine(tracker.engine, tracker)
        tracker.corr, tracker.kernel_offsets = corr, kernel_offsets
        scores = []
        for seq in sequences:
            tracker.initialize(seq.frame(0), seq.boxes[0])
            boxes = [seq.boxes[0]] + [tracker.track(seq.frame(i)).box for i in range(1, len(seq))]
            scores.append(score_sequence(np.asarray(boxes), seq.boxes, absent=~seq.visible, name=seq.name))
        s = summarize(scores)
        print(f"| {name} | {100 * s.auc:.1f} | {100 * s.precision_20:.1f} |", flush=True)


def headroom(sequences, folders: list[str]) -> None:
    """Prints AUC / P@20 of the true centres at the init size, and of each folder's centres at the true size."""
    from pathlib import Path

    from bdtrack.evaluation.results import find_result, read_result

    def last_visible(seq) -> np.ndarray:
        """(N, 4) true boxes, an absent or invalid frame holding the last visible one."""
        held, last = seq.boxes.copy(), seq.boxes[0]
        for i, box in enumerate(seq.boxes):
            if seq.visible[i] and np.isfinite(box).all():
                last = box
            held[i] = last
        return held

    def row(name: str, boxes: list[np.ndarray]) -> None:
        scores = [
            score_sequence(b, s.boxes, absent=~s.visible, name=s.name) for b, s in zip(boxes, sequences, strict=True)
        ]
        s = summarize(scores)
        print(f"| {name} | {100 * s.auc:.1f} | {100 * s.precision_20:.1f} |", flush=True)

    print("| boxes | AUC | P@20 |\n|---|---:|---:|")
    boxes = []
    for seq in sequences:
        truth = last_visible(seq)
        centre = truth[:, :2] + truth[:, 2:] / 2
        boxes.append(np.concatenate([centre - seq.boxes[0, 2:] / 2, np.tile(seq.boxes[0, 2:], (len(seq), 1))], 1))
    row("true centre, init size held", boxes)
    for folder in folders:
        boxes = []
        for seq in sequences:
            path = find_result(Path(folder), seq.name)
            if path is None:
                raise SystemExit(f"--results {folder}: no result file for {seq.name}")
            pred, truth = read_result(path), last_visible(seq)
            if len(pred) != len(seq):
                raise SystemExit(f"{path}: {len(pred)} boxes for the {len(seq)} frames of {seq.name}")
            centre = pred[:, :2] + pred[:, 2:] / 2
            boxes.append(np.concatenate([centre - truth[:, 2:] / 2, truth[:, 2:]], 1))
        row(f"{folder}: its centre, true size", boxes)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("probe", choices=("correlation", "open-loop", "components", "headroom"))
    p.add_argument("--root", required=True, help="realclips frame cache")
    p.add_argument("--split", default="real", help="realclips split (real, val, animation, all)")
    p.add_argument("--stride", type=int, default=8)
    p.add_argument("--crop", type=int, default=256)
    p.add_argument("--weights", help="bdtrack weights (open-loop)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--deit", help="correlation: a distilled DeiT-tiny (bdtrack distill) in place of the CNN")
    p.add_argument("--deit-tokens", choices=("head", "raw"), default="head", help="correlation: its map or tokens")
    p.add_argument("--variants", help="components: comma-separated row numbers (0-based) to run")
    p.add_argument("--results", action="append", default=[], help="headroom: a results folder (repeatable)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    sequences = load_realclips(args.root, args.split)
    if args.probe == "correlation":
        correlation(sequences, args.stride, args.crop, args.deit, args.deit_tokens)
    elif args.probe == "headroom":
        headroom(sequences, args.results)
    else:
        if not args.weights:
            p.error(f"{args.probe} needs --weights")
        if args.probe == "open-loop":
            open_loop(sequences, args.weights)
        else:
            only = [int(v) for v in args.variants.split(",")] if args.variants else None
            components(sequences, args.weights, only)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

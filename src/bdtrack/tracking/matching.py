"""The matching tracker: the matching head (:mod:`bdtrack.models.matching`) over the frozen ImageNet
EfficientNet-Lite0 stride-8 features, in the correlation baseline's loop.

Frame 1: a template crop of side 2·sqrt(w·h) around the target, resized to 128 px. Every later frame: a
search crop of side 4·sqrt(w·h) around the previous box, resized to 256 px (32 × 32 cells); the head's
score map, blended with a Hann window (``window_influence``), picks the cell; its offset places the
centre inside the cell; its log size change, scaled by ``size_lr`` × the peak's score, updates the size.
The frame's score is the head's peak probability.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from bdtrack.data.crops import clip_box, crop_window, warp_crop
from bdtrack.models.matching import MatchingHead
from bdtrack.tracking.correlation import CorrelationTracker
from bdtrack.tracking.frames import check_box, to_rgb
from bdtrack.tracking.tracker import TrackResult

TEMPLATE_FACTOR, TEMPLATE_SIZE = 2.0, 128
SEARCH_FACTOR, SEARCH_SIZE = 4.0, 256
STRIDE = 8


def load_head(path: str | Path) -> MatchingHead:
    """A :class:`MatchingHead` from a ``matching.pt`` file (``benchmarks/matching_train.py``)."""
    state = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(state, dict) or "head" not in state:
        raise ValueError(f"{path} is not a matching head file (no 'head' entry)")
    scales = tuple(float(v) for v in state.get("scales", (1.0,)))
    head = MatchingHead(parts=int(state.get("parts", 4)), width=int(state.get("width", 48)), scales=scales)
    head.load_state_dict(state["head"])
    return head.eval()


class MatchingTracker:
    """The matching head's tracker.

    Args:
        weights: A matching head file.
        window_influence: Weight of the Hann window in the blend with the score map.
        size_lr: Rate of the size update, times the peak's score (0 keeps the init size).
        offset: Place the centre with the head's sub-cell offset (else at the cell's centre).
        color: Channel order of the frames: ``bgr`` (OpenCV) or ``rgb``.
    """

    def __init__(
        self,
        weights: str | Path,
        window_influence: float = 0.3,
        size_lr: float = 1.0,
        offset: bool = True,
        color: str = "bgr",
    ) -> None:
        if not 0.0 <= window_influence <= 1.0:
            raise ValueError(f"window_influence={window_influence} is not in [0, 1]")
        if not size_lr >= 0.0:
            raise ValueError(f"size_lr={size_lr} must not be negative")
        self.head = load_head(weights)
        self.window_influence, self.size_lr, self.offset, self.color = window_influence, size_lr, bool(offset), color
        # The correlation baseline's stride-8 extractor (weights, normalisation), used for its features only.
        self._features = CorrelationTracker(SEARCH_FACTOR, SEARCH_SIZE, STRIDE, hann=False, color="rgb")
        n = SEARCH_SIZE // STRIDE
        hann = torch.hann_window(n + 2, periodic=False)[1:-1]
        self._window = torch.outer(hann, hann)
        self._kernels: tuple[torch.Tensor, list[list[torch.Tensor]]] | None = None
        self._box: np.ndarray | None = None

    def initialize(self, frame: np.ndarray, box: object, where: str = "init box") -> None:
        """Starts a track on ``frame`` (uint8) with ``box`` = (x, y, w, h)."""
        image = to_rgb(frame, self.color, "init frame")
        init = check_box(box, image.shape[:2], where)
        win = crop_window(init, TEMPLATE_FACTOR, TEMPLATE_SIZE, mode="exact")
        x, y, w, h = init
        box = torch.tensor(
            [[(x - win.x0) / win.side, (y - win.y0) / win.side, w / win.side, h / win.side]], dtype=torch.float32
        )
        with torch.no_grad():
            self._kernels = self.head.template_kernels(self._features.features_of(warp_crop(image, win)), box)
        self._box = init.copy()

    def track(self, frame: np.ndarray) -> TrackResult:
        """The box in the next frame."""
        if self._kernels is None or self._box is None:
            raise RuntimeError("MatchingTracker.track() called before initialize()")
        image = to_rgb(frame, self.color, "frame")
        prev = self._box
        win = crop_window(prev, SEARCH_FACTOR, SEARCH_SIZE, mode="exact")
        search = self._features.features_of(warp_crop(image, win))
        cell = win.side / (SEARCH_SIZE // STRIDE)  # image pixels per search cell
        ref = torch.tensor([[prev[2] / cell, prev[3] / cell]], dtype=torch.float32)
        with torch.no_grad():
            out = self.head(self.head.inputs(search, self._kernels, ref))
        prob = torch.sigmoid(out["score"][0])
        wi = self.window_influence
        blended = (1 - wi) * prob + wi * self._window
        n = blended.shape[-1]
        iy, ix = divmod(int(blended.argmax()), n)
        ox, oy = (float(v) for v in out["offset"][0, :, iy, ix]) if self.offset else (0.5, 0.5)
        score = float(prob[iy, ix])
        cx = win.x0 + (ix + ox) * cell
        cy = win.y0 + (iy + oy) * cell
        rate = self.size_lr * score
        dw, dh = (float(v) for v in out["size"][0, :, iy, ix])
        w = float(prev[2]) * math.exp(rate * dw)
        h = float(prev[3]) * math.exp(rate * dh)
        box = clip_box(np.array([cx - w / 2, cy - h / 2, w, h]), image.shape[:2], margin=min(w, h, 10.0))
        self._box = box
        return TrackResult(tuple(float(v) for v in box), score if math.isfinite(score) else 0.0, 0)

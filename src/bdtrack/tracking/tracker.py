"""The tracker: sees frames only, never ground truth (METHOD.md §6).

Frame 1 gives the template (crop 2·sqrt(wh) → 128) once. Every later frame gives a search crop
(4·sqrt(wh) → 256) around the previous box; the score map is multiplied by a centred Hann window, the
box is read at the argmax cell, mapped back to the image and clipped with a 10 px margin.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from bdtrack.config import TrackConfig
from bdtrack.models.head import hann_window
from bdtrack.tracking.backend import EXPORTED, BackendChoice, build_engine
from bdtrack.tracking.crops import CropWindow, clip_box, crop_window, cxcywh_norm_to_image, warp_crop
from bdtrack.tracking.engine import Engine, EngineOutput
from bdtrack.tracking.frames import check_box, to_rgb

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrackResult:
    """One frame's answer.

    Attributes:
        box: (x, y, w, h) in image pixels, always finite and inside the frame.
        score: The frame's confidence: the top of the (unwindowed) score map, in [0, 1].
        exit_layer: Number of Transformer blocks the network ran for this frame.
        head_calls: Head evaluations of this frame (1, or one per check of the patience and confidence
            exit policies).
    """

    box: tuple[float, float, float, float]
    score: float
    exit_layer: int
    head_calls: int = 1


class Tracker:
    """BDTrack single-object tracker.

    Args:
        engine: What runs the network (see :mod:`bdtrack.tracking.engine`).
        config: Crop, window and exit settings.
        template_size: Template crop side of the network.
        search_size: Search crop side of the network.

    Use :meth:`from_weights` to build one from a checkpoint, or :meth:`from_net` from a network.
    """

    def __init__(
        self, engine: Engine, config: TrackConfig | None = None, template_size: int = 128, search_size: int = 256
    ) -> None:
        self.engine = engine
        # What runs the network and why (set by from_net; a tracker built on an engine names none).
        self.backend: BackendChoice | None = None
        self.config = config or TrackConfig()
        self.template_size = template_size
        self.search_size = search_size
        self._box: np.ndarray | None = None
        self._hw: tuple[int, int] | None = None
        self._search_buf = np.zeros((search_size, search_size, 3), np.uint8)
        self._window: np.ndarray | None = None
        self._warp_buf: np.ndarray | None = None

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_net(
        cls,
        net: torch.nn.Module,
        config: TrackConfig | None = None,
        device: str = "cpu",
        precision: str = "fp32",
        backend: str = "auto",
        export_dir: str | Path | None = None,
        threads: int | None = None,
    ) -> Tracker:
        """A tracker running ``net`` in ``backend``: ``auto`` (OpenVINO on the CPU when it is installed and
        the network exports, else PyTorch; :mod:`bdtrack.tracking.backend`), ``torch``, or
        ``onnxruntime``/``openvino`` on an export of it (written to ``export_dir``, or to the cache, on first
        use; see ``docs/deployment.md``). What runs it, and why, is :attr:`backend`. ``threads`` are the
        exported backend's inference threads (None: its default, all cores); PyTorch's are per process
        (``bdtrack.utils.threads.set_threads``)."""
        config = config or TrackConfig()
        engine, choice = build_engine(net, backend, device, precision, config.exit_policy, export_dir, threads)
        tracker = cls(engine, config, net.cfg.template_size, net.cfg.search_size)
        tracker.backend = choice
        return tracker

    @classmethod
    def from_weights(
        cls,
        weights: str | Path | None = None,
        config: TrackConfig | None = None,
        *,
        model: str = "bdtrack_deit_tiny",
        device: str = "auto",
        precision: str = "fp32",
        trust_pickle: bool = False,
        backend: str = "auto",
        export_dir: str | Path | None = None,
        threads: int | None = None,
    ) -> Tracker:
        """A tracker from a checkpoint file (our ``.safetensors``/``.pt``, or OSTrack-style with
        ``trust_pickle``), or with the bundled model when ``weights`` is None; ``backend``, ``precision``,
        ``export_dir`` and ``threads`` as in :meth:`from_net`. ``device="auto"`` is CUDA when available
        (where ``backend="auto"`` means PyTorch), else the CPU."""
        from bdtrack.models.checkpoint import load_model
        from bdtrack.utils.env import resolve_device

        net = load_model(weights, model=model, trust_pickle=trust_pickle)
        if backend in EXPORTED and device == "auto":
            device = "cpu"
        return cls.from_net(net, config, str(resolve_device(device)), precision, backend, export_dir, threads)

    # ------------------------------------------------------------------ API
    @property
    def box(self) -> tuple[float, float, float, float] | None:
        return None if self._box is None else tuple(float(v) for v in self._box)

    def initialize(self, frame: np.ndarray, box: object, where: str = "init box") -> None:
        """Starts a track on ``frame`` with ``box`` = (x, y, w, h) in pixels."""
        image = to_rgb(frame, self.config.color, "init frame")
        hw = image.shape[:2]
        init = check_box(box, hw, where)
        win = crop_window(init, self.config.template_factor, self.template_size, self.config.crop_mode)
        self.engine.set_template(warp_crop(image, win))
        self._box = init
        self._hw = hw

    def track(self, frame: np.ndarray) -> TrackResult:
        """Finds the target in the next frame."""
        if self._box is None:
            raise RuntimeError("Tracker.track() called before initialize()")
        win = crop_window(self._box, self.config.search_factor, self.search_size, self.config.crop_mode)
        crop, hw = self._search_crop(frame, win)
        out = self.engine.run(crop)
        box, score = self._decode(out, win, hw)
        self._box = box
        self._hw = hw
        return TrackResult(tuple(float(v) for v in box), score, out.exit_layer, out.head_calls)

    def _search_crop(self, frame: np.ndarray, win) -> tuple[np.ndarray, tuple[int, int]]:
        """The RGB search crop (in a reused buffer) and the frame's (H, W).

        A contiguous 3-channel uint8 frame is warped as it is and only the crop's channels are reordered:
        the bilinear warp treats channels independently, so this equals converting the whole frame
        first (``to_rgb``), at a fraction of the cost. Other frames take the general path.
        """
        if (
            isinstance(frame, np.ndarray)
            and frame.dtype == np.uint8
            and frame.ndim == 3
            and frame.shape[2] == 3
            and frame.shape[0] > 0
            and frame.shape[1] > 0
            and frame.flags.c_contiguous
        ):
            if self.config.color == "rgb":
                return warp_crop(frame, win, self._search_buf), frame.shape[:2]
            if self._warp_buf is None:
                self._warp_buf = np.empty_like(self._search_buf)
            warp_crop(frame, win, self._warp_buf)
            return cv2.cvtColor(self._warp_buf, cv2.COLOR_BGR2RGB, dst=self._search_buf), frame.shape[:2]
        image = to_rgb(frame, self.config.color, "frame")
        return warp_crop(image, win, self._search_buf), image.shape[:2]

    def _decode(self, out: EngineOutput, win, hw: tuple[int, int]) -> tuple[np.ndarray, float]:
        score_map = out.score_map
        feat = score_map.shape[-1]
        if self.config.hann_window:
            if self._window is None or self._window.shape != score_map.shape:
                self._window = hann_window(feat).numpy()
            response = score_map * self._window
        else:
            response = score_map
        idx = int(np.argmax(response))
        iy, ix = divmod(idx, feat)
        size, offset = out.size_map, out.offset_map
        # Scalars rather than small arrays (the centre still computed in the maps' dtype): right after the
        # network, with cold caches, every small numpy array costs microseconds.
        pred = (
            float((ix + offset[0, iy, ix]) / feat),
            float((iy + offset[1, iy, ix]) / feat),
            float(size[0, iy, ix]),
            float(size[1, iy, ix]),
        )
        score = float(score_map.max())
        if self.config.map_back == "ostrack":
            # OSTrack's map-back: through cx_prev − side/2, not through the crop's rounded origin.
            x, y, w_prev, h_prev = self._box
            half = 0.5 * win.side
            win = CropWindow(x + 0.5 * w_prev - half, y + 0.5 * h_prev - half, win.side, win.out_size)
        box = cxcywh_norm_to_image(pred, win)
        if not np.all(np.isfinite(box)) or box[2] <= 0 or box[3] <= 0:
            # A degenerate prediction keeps the previous box: the tracker never emits NaN.
            log.debug("non-finite or empty prediction %s; keeping the previous box", box)
            box = self._box.copy()
            score = score if math.isfinite(score) else 0.0
        return clip_box(box, hw, self.config.clip_margin), score

    # ------------------------------------------------------------------ OpenCV-style API
    def init(self, frame: np.ndarray, box: object) -> None:
        """OpenCV ``Tracker.init`` spelling of :meth:`initialize`."""
        self.initialize(frame, box)

    def update(self, frame: np.ndarray) -> tuple[bool, tuple[float, float, float, float]]:
        """OpenCV ``Tracker.update`` spelling: ``(ok, box)``; ok is False below ``lost_threshold``."""
        res = self.track(frame)
        return res.score >= self.config.lost_threshold, res.box

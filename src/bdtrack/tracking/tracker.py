"""The tracker: sees frames only, never ground truth.

Frame 1 gives the template (crop 2·sqrt(wh) → 128) once. Every later frame gives a search crop
(4·sqrt(wh) → 256) around the previous box. With ``box_update=argmax`` (the paper) the score map is
multiplied by a centred Hann window and the box is read at the argmax cell; with ``penalty`` each cell's
score is first multiplied by a penalty on its change of size and aspect against the previous box, mixed
with the window, and the size moves toward the head's at a rate that follows the score. The box is mapped
back to the image and clipped (``clip_margin``).

Every frame also gets a state: ``lost`` while the mean score of the last ``state_window`` frames is below
``lost_threshold``, ``uncertain`` when the frame's score is below ``uncertain_threshold``, else
``tracked``. With ``redetect=on`` a lost track stops moving and searches wider, then the whole frame
(search crops at a few appearance proposals, the default, or tiles of the search crop, in one batch;
``redetect_search``), until a candidate reaches ``redetect_threshold`` (by default ``uncertain_threshold``).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
import torch

from bdtrack.config import TrackConfig, apply_overrides, track_config
from bdtrack.data.crops import CropWindow, clip_box, crop_window, cxcywh_norm_to_image, warp_crop
from bdtrack.models.head import hann_window
from bdtrack.tracking.backend import BackendChoice, build_engine
from bdtrack.tracking.engine import Engine, EngineOutput
from bdtrack.tracking.engines_export import EXPORTED
from bdtrack.tracking.frames import check_box, to_rgb

if TYPE_CHECKING:  # imported on first use: it loads the ImageNet CNN
    from bdtrack.tracking.proposals import AppearanceProposals

log = logging.getLogger(__name__)

STATES = ("tracked", "uncertain", "lost")


@dataclass(frozen=True)
class TrackResult:
    """One frame's answer.

    Attributes:
        box: (x, y, w, h) in image pixels, always finite and inside the frame.
        score: The frame's confidence: the top of the (unwindowed) score map, in [0, 1]; while lost, the
            best re-detection candidate's score.
        exit_layer: Number of Transformer blocks the network ran for this frame (the most over the
            tiles of a whole-frame search).
        state: ``tracked``, ``uncertain`` or ``lost`` (see the module docstring).
        head_calls: Head evaluations of this frame (1, or one per check of the patience and confidence
            exit policies).
    """

    box: tuple[float, float, float, float]
    score: float
    exit_layer: int
    state: str = "tracked"
    head_calls: int = 1


class Tracker:
    """BDTrack single-object tracker.

    Args:
        engine: What runs the network (see :mod:`bdtrack.tracking.engine`).
        config: Crop, window and exit settings; its exit policy must be the engine's (when the engine
            names one, as every engine of this package does).
        template_size: Template crop side of the network.
        search_size: Search crop side of the network.
        backend: What runs the network and why (:meth:`from_net` says); where it is OpenVINO, the
            re-detection proposals' whole-frame features (``redetect_search=proposals``) run there too, at
            its precision. None: they run in PyTorch.
        threads: The exported backend's inference threads (None: its default, all cores).

    Use :meth:`from_weights` to build one from a checkpoint, or :meth:`from_net` from a network.
    """

    def __init__(
        self,
        engine: Engine,
        config: TrackConfig | None = None,
        template_size: int = 128,
        search_size: int = 256,
        *,
        backend: BackendChoice | None = None,
        threads: int | None = None,
    ) -> None:
        self.engine = engine
        # What runs the network and why (from_net names it; a tracker built on an engine may). The
        # proposals' features run where it says (and with the exported backend's ``threads``).
        self.backend = backend
        self._threads = threads
        self.config = config or TrackConfig()
        # The engine runs the policy it was built with; a config naming another would misreport it.
        owned = getattr(engine, "exit_policy", None)
        if owned is not None and owned != self.config.exit_policy:
            raise ValueError(
                f"the engine runs exit policy {str(owned)!r} but the tracker's config says "
                f"{str(self.config.exit_policy)!r}; build the engine with the config's policy (Tracker.from_net does)"
            )
        self.template_size = template_size
        self.search_size = search_size
        self._box: np.ndarray | None = None
        self._hw: tuple[int, int] | None = None
        self._search_buf = np.zeros((search_size, search_size, 3), np.uint8)
        self._window: np.ndarray | None = None
        self._warp_buf: np.ndarray | None = None
        # Crops are sized as if the target's side were at least this (TrackConfig.min_context_side).
        self._min_target = self.config.min_context_side / self.config.search_factor
        self._scores: deque[float] = deque(maxlen=self.config.state_window)
        self._state = "tracked"
        self._anchor: np.ndarray | None = None  # the box of the last tracked frame
        self._lost_frames = 0
        # Whole-frame proposals (redetect_search=proposals), built on the first initialize.
        self._proposals: AppearanceProposals | None = None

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
        (``bdtrack.utils.threads.set_threads``). ``config`` None: the package defaults with the weights' own
        on top (:attr:`BDTrackNet.track_defaults`, :func:`bdtrack.config.track_config`)."""
        config = config or track_config(net.track_defaults)
        engine, choice = build_engine(net, backend, device, precision, config.exit_policy, export_dir, threads)
        return cls(engine, config, net.cfg.template_size, net.cfg.search_size, backend=choice, threads=threads)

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
        overrides: Sequence[str] = (),
    ) -> Tracker:
        """A tracker from a checkpoint file (our ``.safetensors``/``.pt``, or OSTrack-style with
        ``trust_pickle``), or with the bundled model when ``weights`` is None; ``backend``, ``precision``,
        ``export_dir`` and ``threads`` as in :meth:`from_net`. ``device="auto"`` is CUDA when available
        (where ``backend="auto"`` means PyTorch), else the CPU. ``config`` None: the package defaults with
        the weights' stored ones on top; ``overrides`` (``key=value``, as ``-o``) apply last."""
        from bdtrack.models.checkpoint import load_model
        from bdtrack.utils.env import resolve_device

        net = load_model(weights, model=model, trust_pickle=trust_pickle)
        if config is None or overrides:
            config = apply_overrides(TrackConfig, config or track_config(net.track_defaults), list(overrides))
        if backend in EXPORTED and device == "auto":
            device = "cpu"
        return cls.from_net(net, config, str(resolve_device(device)), precision, backend, export_dir, threads)

    # ------------------------------------------------------------------ API
    @property
    def box(self) -> tuple[float, float, float, float] | None:
        return None if self._box is None else tuple(float(v) for v in self._box)

    @property
    def proposals(self) -> AppearanceProposals | None:
        """The whole-frame appearance proposals (:class:`bdtrack.tracking.proposals.AppearanceProposals`)
        when ``redetect_search=proposals`` and a track has started; else None (whole-frame searches tile)."""
        return self._proposals

    @property
    def state(self) -> str:
        """The state of the last frame (``tracked`` right after :meth:`initialize`)."""
        return self._state

    def initialize(self, frame: np.ndarray, box: object, where: str = "init box") -> None:
        """Starts a track on ``frame`` with ``box`` = (x, y, w, h) in pixels."""
        image = to_rgb(frame, self.config.color, "init frame")
        hw = image.shape[:2]
        init = check_box(box, hw, where)
        win = self._crop_window(init, self.config.template_factor, self.template_size)
        self.engine.set_template(warp_crop(image, win))
        self._box = init
        self._hw = hw
        self._anchor = init.copy()
        self._scores.clear()
        self._state = "tracked"
        self._lost_frames = 0
        if self.config.redetect and self.config.redetect_search == "proposals":
            if self._proposals is None:
                from bdtrack.tracking.proposals import AppearanceProposals

                self._proposals = AppearanceProposals(
                    self.config.redetect_proposals, self.config.search_factor, **self._proposal_runtime()
                )
            self._proposals.set_template(image, init)

    def track(self, frame: np.ndarray) -> TrackResult:
        """Finds the target in the next frame."""
        if self._box is None:
            raise RuntimeError("Tracker.track() called before initialize()")
        if self._state == "lost" and self.config.redetect:
            return self._redetect(frame)
        win = self._crop_window(self._box, self.config.search_factor, self.search_size)
        crop, hw = self._search_crop(frame, win)
        out = self.engine.run(crop)
        box, score = self._decode(out, win, hw)
        self._box = box
        self._hw = hw
        state = self._next_state(score)
        if state == "tracked":
            self._anchor = box
        elif state == "lost" and self.config.redetect:
            # The box stops where the target was last seen with confidence, and re-detection starts there.
            self._box = clip_box(self._anchor, hw, self.config.clip_margin)
            self._lost_frames = 0
        return TrackResult(tuple(float(v) for v in self._box), score, out.exit_layer, state, out.head_calls)

    def _next_state(self, score: float) -> str:
        self._scores.append(score)
        if sum(self._scores) / len(self._scores) < self.config.lost_threshold:
            self._state = "lost"
        elif score < self.config.uncertain_threshold:
            self._state = "uncertain"
        else:
            self._state = "tracked"
        return self._state

    def _crop_window(self, box: np.ndarray, factor: float, out_size: int) -> CropWindow:
        return crop_window(box, factor, out_size, self.config.crop_mode, self._min_target)

    # ------------------------------------------------------------------ re-detection
    def _redetect(self, frame: np.ndarray) -> TrackResult:
        """One lost frame: a grown local search, or after ``redetect_grow_frames`` of those a whole-frame one."""
        cfg = self.config
        self._lost_frames += 1
        anchor = self._anchor
        if self._lost_frames <= cfg.redetect_grow_frames:
            factor = cfg.search_factor * cfg.redetect_growth**self._lost_frames
            win = self._crop_window(anchor, factor, self.search_size)
            crop, hw = self._search_crop(frame, win)
            outs, wins = [self.engine.run(crop)], [win]
        else:
            image = to_rgb(frame, cfg.color, "frame")
            hw = image.shape[:2]
            wins = self.whole_frame_windows(image)
            outs = self.engine.run_batch(np.stack([warp_crop(image, w) for w in wins]))
        best_box, best = None, -1.0
        for out, win in zip(outs, wins, strict=True):
            box, cell = self._candidate(out, win, hw, anchor)
            if cell > best:
                best_box, best = box, cell
        layer = max(out.exit_layer for out in outs)
        self._hw = hw
        if best_box is not None and best >= cfg.resume_threshold:
            log.debug("re-detected after %d lost frames at %s (score %.3f)", self._lost_frames, best_box, best)
            self._box = self._anchor = best_box
            self._scores.clear()
            self._scores.append(best)
            self._state = "tracked"
            self._lost_frames = 0
        else:
            self._box = clip_box(anchor, hw, cfg.clip_margin)
        return TrackResult(tuple(float(v) for v in self._box), max(best, 0.0), layer, self._state)

    def _proposal_runtime(self) -> dict[str, object]:
        """Where the proposals' whole-frame features run: in OpenVINO, at the network's precision (int8's
        float parts: fp32) and threads, when OpenVINO runs the network; else in PyTorch."""
        if self.backend is None or self.backend.backend != "openvino":
            return {}
        precision = "bf16" if self.backend.precision == "bf16" else "fp32"
        return {"runtime": "openvino", "precision": precision, "threads": self._threads}

    def whole_frame_windows(self, image: np.ndarray) -> list[CropWindow]:
        """The search windows of one whole-frame search of an RGB frame (after :meth:`initialize`): the
        tiles (:meth:`search_tiles`), or with ``redetect_search=proposals`` search windows of the last
        confident box's size centred on the frame's appearance proposals."""
        if self._proposals is None:
            return self.search_tiles(image.shape[:2])
        anchor = self._anchor
        w, h = float(anchor[2]), float(anchor[3])
        return [
            self._crop_window(np.array([cx - 0.5 * w, cy - 0.5 * h, w, h]), self.config.search_factor, self.search_size)
            for cx, cy, _ in self._proposals(image, anchor)
        ]

    def search_tiles(self, hw: tuple[int, int]) -> list[CropWindow]:
        """The search-crop tiles of a whole-frame search of an (H, W) frame, overlapping by a quarter.

        The tile is the search window of the last confident box; when more than ``redetect_max_tiles``
        would be needed the tiles grow (by 1.25 a step) until they fit.
        """
        h, w = hw
        side = min(self._crop_window(self._anchor, self.config.search_factor, self.search_size).side, max(h, w))

        def counts(side: float) -> tuple[int, int]:
            stride = 0.75 * side
            nx = 1 if side >= w else math.ceil((w - side) / stride) + 1
            ny = 1 if side >= h else math.ceil((h - side) / stride) + 1
            return nx, ny

        nx, ny = counts(side)
        while nx * ny > self.config.redetect_max_tiles:
            side *= 1.25
            nx, ny = counts(side)
        xs = np.linspace(0.0, w - side, nx) if nx > 1 else [0.5 * (w - side)]
        ys = np.linspace(0.0, h - side, ny) if ny > 1 else [0.5 * (h - side)]
        return [CropWindow(float(x), float(y), float(side), self.search_size) for y in ys for x in xs]

    def _candidate(
        self, out: EngineOutput, win: CropWindow, hw: tuple[int, int], prev: np.ndarray
    ) -> tuple[np.ndarray | None, float]:
        """The best box of one re-detection crop (no centre prior) and its cell's score."""
        if self.config.box_update == "penalty":
            box, cell = self._penalized(out, win, prev, window_influence=0.0)
        else:
            idx = int(np.argmax(out.score_map))
            iy, ix = divmod(idx, out.score_map.shape[-1])
            box, cell = self._cell_box(out, win, iy, ix), float(out.score_map[iy, ix])
        if not (np.all(np.isfinite(box)) and box[2] > 0 and box[3] > 0 and math.isfinite(cell)):
            return None, -1.0
        return clip_box(box, hw, self.config.clip_margin), cell

    # ------------------------------------------------------------------ decoding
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

    def _hann(self, feat: int) -> np.ndarray:
        if self._window is None or self._window.shape != (feat, feat):
            self._window = hann_window(feat).numpy()
        return self._window

    def _cell_box(self, out: EngineOutput, win: CropWindow, iy: int, ix: int) -> np.ndarray:
        """The head's box at cell (iy, ix), in image pixels."""
        feat = out.score_map.shape[-1]
        size, offset = out.size_map, out.offset_map
        # Scalars rather than small arrays (the centre still computed in the maps' dtype): right after the
        # network, with cold caches, every small numpy array costs microseconds.
        pred = (
            float((ix + offset[0, iy, ix]) / feat),
            float((iy + offset[1, iy, ix]) / feat),
            float(size[0, iy, ix]),
            float(size[1, iy, ix]),
        )
        return cxcywh_norm_to_image(pred, win)

    def _penalized(
        self, out: EngineOutput, win: CropWindow, prev: np.ndarray, window_influence: float
    ) -> tuple[np.ndarray, float]:
        """The ``penalty`` rule: the box at the best penalised (and windowed) cell, its size moved from
        ``prev`` toward the head's by ``size_lr · penalty · score``; and that cell's score."""
        cfg = self.config
        score_map = out.score_map
        feat = score_map.shape[-1]
        # Sizes in units of the crop side, as the head gives them.
        pw, ph = float(prev[2]) / win.side, float(prev[3]) / win.side
        w = np.maximum(out.size_map[0], 1e-6)
        h = np.maximum(out.size_map[1], 1e-6)

        def padded(w, h):
            pad = 0.5 * (w + h)
            return np.sqrt((w + pad) * (h + pad))

        s = padded(w, h) / padded(pw, ph)
        r = (pw / ph) / (w / h)
        penalty = np.exp(-cfg.penalty_k * (np.maximum(r, 1.0 / r) * np.maximum(s, 1.0 / s) - 1.0))
        pscore = penalty * score_map
        if window_influence > 0:
            pscore = pscore * (1.0 - window_influence) + self._hann(feat) * window_influence
        iy, ix = divmod(int(np.argmax(pscore)), feat)
        cell = float(score_map[iy, ix])
        lr = cfg.size_lr * float(penalty[iy, ix]) * cell
        box = self._cell_box(out, win, iy, ix)
        cx, cy = box[0] + 0.5 * box[2], box[1] + 0.5 * box[3]
        if cfg.aspect_lr is None:
            bw = float(prev[2]) * (1.0 - lr) + box[2] * lr
            bh = float(prev[3]) * (1.0 - lr) + box[3] * lr
        else:
            alr = cfg.aspect_lr * float(penalty[iy, ix]) * cell
            scale = math.sqrt(float(prev[2]) * float(prev[3])) * (1.0 - lr) + math.sqrt(box[2] * box[3]) * lr
            aspect = float(prev[2]) / float(prev[3]) * (1.0 - alr) + box[2] / box[3] * alr
            bw, bh = scale * math.sqrt(aspect), scale / math.sqrt(aspect)
        return np.array([cx - 0.5 * bw, cy - 0.5 * bh, bw, bh]), cell

    def _decode(self, out: EngineOutput, win, hw: tuple[int, int]) -> tuple[np.ndarray, float]:
        score_map = out.score_map
        score = float(score_map.max())
        if self.config.map_back == "ostrack":
            # OSTrack's map-back: through cx_prev − side/2, not through the crop's rounded origin.
            x, y, w_prev, h_prev = self._box
            half = 0.5 * win.side
            win = CropWindow(x + 0.5 * w_prev - half, y + 0.5 * h_prev - half, win.side, win.out_size)
        if self.config.box_update == "penalty":
            influence = self.config.window_influence if self.config.hann_window else 0.0
            box, _ = self._penalized(out, win, self._box, influence)
        else:
            feat = score_map.shape[-1]
            response = score_map * self._hann(feat) if self.config.hann_window else score_map
            iy, ix = divmod(int(np.argmax(response)), feat)
            box = self._cell_box(out, win, iy, ix)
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
        """OpenCV ``Tracker.update`` spelling: ``(ok, box)``; ok is False while the state is ``lost``."""
        res = self.track(frame)
        return res.state != "lost", res.box

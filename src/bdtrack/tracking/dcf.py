"""A correlation filter learned online on ImageNet CNN features: a second peer with no tracking training.

The correlation baseline (:mod:`bdtrack.tracking.correlation`) matches the first frame's features. This
tracker learns, from every frame it tracks, a filter that tells the target from its surroundings, in the
way of MOSSE and DSST (Bolme et al., 2010; Danelljan et al., 2014), with the same ImageNet features in
place of grey values and HOG (as HCF and DeepSRDCF did with VGG layers). Per frame:

- square crops of side ``s·search_factor·sqrt(w·h)`` around the previous box for each relative size s of
  ``scales``, resized to ``crop_size``, the frame's mean colour outside the image (``border``), through
  EfficientNet-Lite0 to stride 8 (block 4, 40 channels); each map scaled to unit mean energy per cell and
  multiplied by a Hann window;
- the response ``R = F⁻¹(Σ_l conj(A_l)·Z_l / (B + λ·mean B))`` of each crop, with ``Z_l`` the 2-D FFT of
  channel l of its features and ``A_l``, ``B`` the filter's numerator and denominator;
- the highest peak over the crops (every scale but 1 multiplied by ``scale_penalty``), refined to a
  fraction of a cell by a parabola through its neighbours, moves the box; its crop's scale moves the size
  ``scale_lr`` of the way. The tracker keeps the whole size and a centre inside the frame; only the box it
  reports is clipped to the frame, so a target half out of view keeps its size for when it comes back;
- if the peak reaches ``update_threshold`` × the mean peak of the updated frames (an exponential average,
  weight 0.1 for the newest), the features ``X_l`` of a crop centred on the new box update the filter:
  ``A_l ← (1−η)·A_l + η·conj(G)·X_l``, ``B ← (1−η)·B + η·Σ_l |X_l|²`` (η = ``learning_rate``; ``G`` the FFT
  of a Gaussian label of width ``sigma_factor·sqrt(w·h)`` in cells). A frame that looks unlike the filter
  (an occluder) is not learned. When the size was kept, the sample is the search crop's spectrum shifted
  so that the new centre is its centre (:func:`shift_spectrum`): one feature pass saved, the same scores on
  the val and real splits, 0.7 AUC less on the synthetic test split (docs/results.md, session 16).

The first frame sets ``A`` and ``B`` alone. The frame's score is the peak, clamped to [0, 1]. Defaults were
chosen on the real validation footage (``realclips --split val``; docs/results.md, session 16).

Target state and re-detection (``redetect``, on by default): each frame's *peak ratio* is its peak over the
running mean peak of the frames that passed ``update_threshold`` (the first tracked frame sets it). A frame
is ``uncertain`` below ``uncertain_threshold``, and the track is ``lost`` while the mean ratio of the last
``state_window`` frames is below ``lost_threshold``. While lost, the box stays where it was, nothing is
learned, and every ``redetect_every``-th frame the whole frame is searched at the target's scale
(:meth:`DCFTracker.frame_response`: the filter's response at every place as one FFT correlation); its best
``redetect_candidates`` peaks are checked in crops of their own, and the track resumes at the best one if
its peak ratio reaches ``redetect_threshold``.
"""

from __future__ import annotations

import functools
import math
import os
from collections import deque
from collections.abc import Sequence

import cv2
import numpy as np
import torch

from bdtrack.data.crops import CropWindow, clip_box, crop_window, warp_crop
from bdtrack.models.efficientnet import LITE_MEAN, LITE_STD, EfficientNetLiteFeatures
from bdtrack.tracking.frames import check_box, to_rgb
from bdtrack.tracking.tracker import TrackResult

STRIDE = 8
BORDERS = ("mean", "zero", "replicate")
RUNTIMES = ("auto", "torch", "openvino")


def gaussian_label(n: int, sigma: float) -> torch.Tensor:
    """(n, n): a Gaussian of width ``sigma`` cells peaking at cell (n//2, n//2)."""
    d = torch.arange(n, dtype=torch.float32) - n // 2
    return torch.exp(-(d[:, None] ** 2 + d[None, :] ** 2) / (2.0 * sigma**2))


def subcell_peak(response: torch.Tensor) -> tuple[float, float, float]:
    """(y, x, value) of the maximum of an (h, w) response, each coordinate refined by the parabola through
    the peak and its two neighbours, taken circularly (as the response of a circular correlation is)."""
    n_y, n_x = response.shape
    iy, ix = divmod(int(response.argmax()), n_x)
    peak = float(response[iy, ix])

    def refine(before: float, after: float) -> float:
        curve = before - 2.0 * peak + after
        return 0.0 if curve >= 0.0 else max(-0.5, min(0.5, 0.5 * (before - after) / curve))

    dy = refine(float(response[(iy - 1) % n_y, ix]), float(response[(iy + 1) % n_y, ix]))
    dx = refine(float(response[iy, (ix - 1) % n_x]), float(response[iy, (ix + 1) % n_x]))
    return iy + dy, ix + dx, peak


def shift_spectrum(spectrum: torch.Tensor, dy: float, dx: float) -> torch.Tensor:
    """The 2-D spectrum (…, n, n) of the map whose content is moved by (−dy, −dx) cells, circularly: what
    sits at cell (n//2 + dy, n//2 + dx) comes to cell (n//2, n//2). Fractions of a cell by the same phase
    ramp (the shift theorem)."""
    n_y, n_x = spectrum.shape[-2:]
    ky = torch.fft.fftfreq(n_y, device=spectrum.device, dtype=torch.float64)
    kx = torch.fft.fftfreq(n_x, device=spectrum.device, dtype=torch.float64)
    ramp = torch.exp(2j * math.pi * (ky[:, None] * dy + kx[None, :] * dx))
    return spectrum * ramp.to(spectrum.dtype)


def lite0_stride8() -> EfficientNetLiteFeatures:
    """The frozen ImageNet EfficientNet-Lite0 stages to stride 8, in eval mode."""
    cnn = EfficientNetLiteFeatures(stride=STRIDE)
    cnn.load_lite0()
    return cnn.eval().requires_grad_(False)


@functools.lru_cache(maxsize=4)
def _openvino_features(precision: str, threads: int | None):
    """One OpenVINO feature module per (precision, threads) in a process: its graphs (one per crop batch
    shape) are converted once, not once per track."""
    from bdtrack.tracking.proposals import OpenVinoFeatures

    return OpenVinoFeatures(lite0_stride8(), precision, threads)


def auto_runtime(device: torch.device) -> str:
    """What ``runtime="auto"`` computes the features with: OpenVINO on the CPU when it is installed, else
    PyTorch; ``BDTRACK_BACKEND`` in the environment (:mod:`bdtrack.tracking.backend`) overrides it, so that
    ``torch`` (and ``onnxruntime``, which has no feature graph here) keeps OpenVINO out of the process."""
    import importlib.util

    from bdtrack.tracking.backend import BACKENDS

    forced = os.environ.get("BDTRACK_BACKEND", "")
    if forced and forced not in BACKENDS[1:]:
        raise ValueError(f"BDTRACK_BACKEND={forced!r} (environment) is not one of {', '.join(BACKENDS[1:])}")
    if device.type != "cpu" or forced in ("torch", "onnxruntime"):
        return "torch"
    return "openvino" if forced == "openvino" or importlib.util.find_spec("openvino") is not None else "torch"


def dcf_defaults() -> dict:
    """Every option of :class:`DCFTracker` with its default (not ``threads``, ``device`` and ``color``, which
    are the caller's)."""
    import inspect

    return {
        k: v.default
        for k, v in inspect.signature(DCFTracker).parameters.items()
        if k not in ("threads", "device", "color")
    }


def dcf_options(overrides: Sequence[str], source: str = "-o") -> dict:
    """``key=value`` strings as :class:`DCFTracker` keyword arguments, each value read as its default's type
    (``true``/``false``/``on``/``off`` for the switches; ``scales`` as ``0.95/1/1.05``); ``source`` names where
    they came from in the errors. Types only: the tracker checks the ranges."""
    defaults = dcf_defaults()
    kinds = {bool: "true/false", int: "an integer", float: "a number", str: "a word", tuple: "numbers like 0.95/1/1.05"}
    out: dict = {}
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or key not in defaults:
            known = ", ".join(defaults)
            raise ValueError(f"{source} {item!r}: not KEY=VALUE with KEY an option of the dcf tracker ({known})")
        default = defaults[key]
        try:
            if isinstance(default, bool):
                if value.lower() not in ("true", "false", "on", "off"):
                    raise ValueError(value)
                out[key] = value.lower() in ("true", "on")
            elif isinstance(default, tuple):
                out[key] = tuple(float(v) for v in value.split("/"))
            else:
                out[key] = type(default)(value)
        except ValueError:
            raise ValueError(f"{source} {item!r}: {value!r} is not {kinds[type(default)]}") from None
    return out


def dcf_option_strings(options: dict) -> tuple[str, ...]:
    """Every option, the defaults with ``options`` on top, as the ``key=value`` strings :func:`dcf_options`
    reads: what a run records, so that a resumed run with other options is told apart."""

    def text(value: object) -> str:
        if isinstance(value, bool):
            return "true" if value else "false"
        if isinstance(value, tuple):
            return "/".join(repr(float(v)) for v in value)
        return str(value)

    return tuple(f"{k}={text(v)}" for k, v in {**dcf_defaults(), **options}.items())


class DCFTracker:
    """A correlation filter learned online on ImageNet EfficientNet-Lite0 features (stride 8).

    Args:
        search_factor: Crop side over sqrt(w·h).
        crop_size: Side the crop is resized to (a multiple of 8, at least 64; 256 → a 32 × 32 map).
        sigma_factor: Width of the Gaussian label over sqrt(w·h), both in cells.
        lam: Regularisation λ, relative to the mean of the denominator.
        learning_rate: η, the weight of each learned frame in the filter (0: the first frame's filter only).
        update_threshold: A frame is learned when its peak reaches this share of the running mean peak.
        scales: Relative crop sides searched for a size change; ``(1.0,)`` keeps the box's size.
        scale_penalty: Factor on the peak of every scale but 1.
        scale_lr: How far the size moves towards the best scale.
        border: What fills the crop outside the image: the frame's ``mean`` colour, ``zero`` or ``replicate``.
        runtime: What computes the features: ``torch``, ``openvino``, or ``auto`` (:func:`auto_runtime`).
        precision: OpenVINO's inference precision (``fp32`` or ``bf16``).
        threads: OpenVINO's threads (None: its default).
        color: Channel order of the frames: ``bgr`` (OpenCV) or ``rgb``.
        device: Torch device of the ``torch`` runtime.
        lost_threshold: The target is ``lost`` while the mean peak ratio (the peak over the running mean
            peak of the learned frames) of the last ``state_window`` frames is below this.
        uncertain_threshold: A frame whose peak ratio is below this (and not lost) is ``uncertain``.
        state_window: Frames of peak-ratio history behind the lost state.
        redetect: While lost, hold the box, learn nothing and search the whole frame for the target
            (:meth:`frame_response`); False: never lost, one local search a frame whatever happens.
        redetect_threshold: The peak ratio a whole-frame candidate must reach, checked in a crop of its
            own, for the track to resume.
        redetect_every: Lost frames between whole-frame searches (1: every lost frame).
        redetect_candidates: Peaks of one whole-frame search checked in a crop of their own.
        max_side: Longest side of the frame rescaled for a whole-frame search (bounds its cost for small
            targets in large frames; past it the target is smaller in cells than the filter's).
        anchor: Weight of the first frame's filter in the one the responses use (0: the learned one alone).
    """

    def __init__(
        self,
        search_factor: float = 4.0,
        crop_size: int = 256,
        sigma_factor: float = 0.2,
        lam: float = 0.1,
        learning_rate: float = 0.02,
        update_threshold: float = 0.7,
        scales: Sequence[float] = (0.95, 1.0, 1.05),
        scale_penalty: float = 0.98,
        scale_lr: float = 0.5,
        border: str = "mean",
        runtime: str = "auto",
        precision: str = "fp32",
        threads: int | None = None,
        color: str = "bgr",
        device: str | torch.device = "cpu",
        lost_threshold: float = 0.4,
        uncertain_threshold: float = 0.6,
        state_window: int = 8,
        redetect: bool = True,
        redetect_threshold: float = 0.6,
        redetect_every: int = 2,
        redetect_candidates: int = 3,
        max_side: int = 1024,
        anchor: float = 0.6,
    ) -> None:
        values = {
            "search_factor": (search_factor, search_factor > 0),
            "sigma_factor": (sigma_factor, sigma_factor > 0),
            "lam": (lam, lam > 0),
            "learning_rate": (learning_rate, 0.0 <= learning_rate <= 1.0),
            "update_threshold": (update_threshold, update_threshold >= 0.0),
            "scale_penalty": (scale_penalty, 0.0 < scale_penalty <= 1.0),
            "scale_lr": (scale_lr, 0.0 <= scale_lr <= 1.0),
            "lost_threshold": (lost_threshold, 0.0 <= lost_threshold <= uncertain_threshold),
            "uncertain_threshold": (uncertain_threshold, uncertain_threshold >= lost_threshold),
            "redetect_threshold": (redetect_threshold, redetect_threshold >= 0.0),
            "anchor": (anchor, 0.0 <= anchor <= 1.0),
        }
        for name, (value, ok) in values.items():
            if not (ok and math.isfinite(value)):
                raise ValueError(f"DCFTracker: {name}={value} is out of range")
        counts = {
            "state_window": state_window,
            "redetect_every": redetect_every,
            "redetect_candidates": redetect_candidates,
        }
        for name, value in counts.items():
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"DCFTracker: {name}={value!r} must be an integer of at least 1")
        if not (isinstance(max_side, int) and max_side >= crop_size):
            raise ValueError(f"DCFTracker: max_side={max_side!r} must be an integer of at least crop_size={crop_size}")
        if crop_size % STRIDE or crop_size < 64:
            raise ValueError(f"DCFTracker: crop_size={crop_size} must be a multiple of {STRIDE}, at least 64")
        scales = tuple(float(s) for s in scales)
        if 1.0 not in scales or not all(s > 0 and math.isfinite(s) for s in scales):
            raise ValueError(f"DCFTracker: scales={scales} must be positive and include 1.0")
        if border not in BORDERS:
            raise ValueError(f"DCFTracker: border={border!r} is not one of {', '.join(BORDERS)}")
        if runtime not in RUNTIMES:
            raise ValueError(f"DCFTracker: runtime={runtime!r} is not one of {', '.join(RUNTIMES)}")
        if runtime == "auto":
            runtime = auto_runtime(torch.device(device))
        self.search_factor, self.crop_size = search_factor, crop_size
        self.sigma_factor, self.lam = sigma_factor, lam
        self.learning_rate, self.update_threshold = learning_rate, update_threshold
        self.scales, self.scale_penalty, self.scale_lr = scales, scale_penalty, scale_lr
        self.border, self.runtime, self.color = border, runtime, color
        self.device = torch.device(device)
        self.lost_threshold, self.uncertain_threshold = lost_threshold, uncertain_threshold
        self.state_window, self.redetect = state_window, bool(redetect)
        self.redetect_threshold, self.redetect_every = redetect_threshold, redetect_every
        self.redetect_candidates, self.max_side = redetect_candidates, max_side
        self.anchor = anchor
        self.features: torch.nn.Module | None = None
        self._openvino = None
        if runtime == "openvino":
            if self.device.type != "cpu":
                raise ValueError(f"DCFTracker: runtime='openvino' computes on the CPU; device={device!r} was asked for")
            self._openvino = _openvino_features(precision, threads)
        else:
            self.features = lite0_stride8().to(self.device)
        self._mean = torch.tensor(LITE_MEAN, device=self.device).view(1, 3, 1, 1)
        self._std = torch.tensor(LITE_STD, device=self.device).view(1, 3, 1, 1)
        n = crop_size // STRIDE
        hann = torch.hann_window(n + 2, periodic=False)[1:-1]
        self._window = torch.outer(hann, hann).to(self.device)
        cells = crop_size / (search_factor * STRIDE)  # sqrt(w·h) in cells
        self._label_fft = torch.fft.fft2(gaussian_label(n, sigma_factor * cells).to(self.device))
        self._num: torch.Tensor | None = None
        self._den: torch.Tensor | None = None
        self._first: tuple[torch.Tensor, torch.Tensor] | None = None
        self._peak_mean: float | None = None
        self._box: np.ndarray | None = None
        self._ratios: deque[float] = deque(maxlen=state_window)
        self._lost_frames = 0  # frames since the track was lost (0: not lost)
        self.peak_ratio = 1.0  # the last frame's peak over the running mean peak

    def _crops(self, image: np.ndarray, wins: Sequence[CropWindow]) -> np.ndarray:
        """(S, out, out, 3): each window resized, bilinear, the outside filled as ``border`` says."""
        mode, value = cv2.BORDER_CONSTANT, (0.0, 0.0, 0.0, 0.0)
        if self.border == "replicate":
            mode = cv2.BORDER_REPLICATE
        elif self.border == "mean":
            value = cv2.mean(image)
        return np.stack([warp_crop(image, w, border_mode=mode, border_value=value) for w in wins])

    def _spectra(self, image: np.ndarray, box: np.ndarray, factors: Sequence[float]) -> tuple[torch.Tensor, list]:
        """(S, C, n, n) FFTs of the windowed, energy-normalised features of crops of side ``factor ×
        search_factor·sqrt(w·h)`` around ``box``, and their windows."""
        wins = [crop_window(box, self.search_factor * f, self.crop_size, mode="exact") for f in factors]
        f = self._features(self._crops(image, wins))
        f = f / f.pow(2).sum(1, keepdim=True).mean((2, 3), keepdim=True).clamp_min(1e-12).sqrt()
        return torch.fft.fft2(f * self._window), wins

    def _features(self, crops: np.ndarray) -> torch.Tensor:
        """(S, C, H/8, W/8) stride-8 features of (S, H, W, 3) RGB uint8 images."""
        x = torch.from_numpy(np.ascontiguousarray(crops)).to(self.device).permute(0, 3, 1, 2).float() / 255.0
        x = (x - self._mean) / self._std
        if self._openvino is not None:
            return self._openvino(x.contiguous())
        with torch.no_grad():
            return self.features(x)

    def frame_response(self, image: np.ndarray, size: tuple[float, float]) -> tuple[torch.Tensor, float, int]:
        """The filter's response at every place of a whole RGB frame, for a target of ``size`` = (w, h).

        The frame is rescaled so that the target spans as many cells as in the tracker's crops (at most
        ``max_side`` px long) and padded by half a crop (filled as ``border`` says). The value at a cell is
        the response at the centre of a crop centred there, computed as one convolution: the crop's Hann
        window folds into the kernel, and each crop's energy normalisation is a sliding mean.

        Returns:
            (rows, cols) responses, the image px per resized px, and the padding in resized px: cell (i, j)
            is the crop whose top-left cell is (i − n//2, j − n//2), centred at image px
            ``(((j − n//2)·8 + crop_size/2 − pad) · px, …)`` (n = crop_size / 8; ``(j·8 − pad) · px`` when n is
            even).
        """
        if self._num is None or self._den is None:
            raise RuntimeError("DCFTracker.frame_response() called before initialize()")
        n = self.crop_size // STRIDE
        rate = self.crop_size / (self.search_factor * math.sqrt(size[0] * size[1]))
        h, w = image.shape[:2]
        rate = min(rate, self.max_side / max(h, w))
        out_w, out_h = max(1, round(w * rate)), max(1, round(h * rate))
        resized = cv2.resize(image, (out_w, out_h), interpolation=cv2.INTER_LINEAR if rate > 1 else cv2.INTER_AREA)
        pad = self.crop_size // 2
        bottom, right = pad + (-(out_h + 2 * pad)) % STRIDE, pad + (-(out_w + 2 * pad)) % STRIDE
        value = cv2.mean(image) if self.border == "mean" else (0.0, 0.0, 0.0, 0.0)
        mode = cv2.BORDER_REPLICATE if self.border == "replicate" else cv2.BORDER_CONSTANT
        padded = cv2.copyMakeBorder(resized, pad, bottom, pad, right, mode, value=value)
        f = self._features(padded[None])  # (1, C, H, W)
        # The response at a crop's centre cell c0 = n//2: sum over cells q of w((c0 − q) mod n) · z(q), w the
        # filter in space; the window multiplies z(q) before it.
        spatial = torch.fft.ifft2(self._filter()).real
        c0 = n // 2
        index = (c0 - torch.arange(n, device=spatial.device)) % n
        kernel = spatial[:, index][:, :, index] * self._window
        # out(t) = Σ_q kernel(q)·f(t + q), as an FFT correlation (a 32 × 32 convolution costs ten times more);
        # the valid outputs, t + q inside the map, are the top-left ones.
        rows, cols = f.shape[-2:]
        spectrum = torch.fft.rfft2(f[0].double()) * torch.fft.rfft2(kernel.double(), s=(rows, cols)).conj()
        response = torch.fft.irfft2(spectrum.sum(0), s=(rows, cols))[: rows - n + 1, : cols - n + 1].to(f.dtype)
        energy = torch.nn.functional.avg_pool2d(f.pow(2).sum(1, keepdim=True), n, stride=1)[0, 0]
        response = response / energy.clamp_min(1e-12).sqrt()
        # Output (i, j) is the crop whose top-left cell is (i, j): its centre cell is (i + c0, j + c0).
        full = torch.full(f.shape[-2:], float("-inf"), dtype=response.dtype, device=response.device)
        full[c0 : c0 + response.shape[0], c0 : c0 + response.shape[1]] = response
        return full, 1.0 / rate, pad

    def frame_candidates(self, image: np.ndarray) -> list[tuple[float, float]]:
        """Image-px centres of the best ``redetect_candidates`` local maxima of :meth:`frame_response` of an RGB
        frame, for the tracked box's size: what one whole-frame search of re-detection checks."""
        size = (float(self._box[2]), float(self._box[3]))
        response, px, pad = self.frame_response(image, size)
        peaks = torch.nn.functional.max_pool2d(response[None, None], 5, stride=1, padding=2)[0, 0]
        flat = torch.where((response == peaks) & torch.isfinite(response), response, float("-inf")).flatten()
        order = torch.argsort(flat, descending=True)[: self.redetect_candidates]
        half, c0 = self.crop_size / 2 - pad, self.crop_size // STRIDE // 2
        out = []
        for index in order.tolist():
            if not math.isfinite(float(flat[index])):
                break
            i, j = divmod(index, response.shape[1])
            out.append((((j - c0) * STRIDE + half) * px, ((i - c0) * STRIDE + half) * px))
        return out

    def _filter(self) -> torch.Tensor:
        """(C, n, n) spectrum ``conj(A_l) / (B + λ·mean B)`` of the filter the responses use: the learned one,
        ``anchor`` of the way towards the first frame's."""
        num, den = self._num, self._den
        if self.anchor > 0.0:
            num = (1.0 - self.anchor) * num + self.anchor * self._first[0]
            den = (1.0 - self.anchor) * den + self.anchor * self._first[1]
        return num.conj() / (den + self.lam * den.mean())

    def _learn(self, spectra: torch.Tensor, rate: float) -> None:
        num = self._label_fft.conj() * spectra
        den = spectra.abs().pow(2).sum(0)
        if self._num is None or self._den is None:
            self._num, self._den = num, den
            self._first = (num, den)
        else:
            self._num = (1.0 - rate) * self._num + rate * num
            self._den = (1.0 - rate) * self._den + rate * den

    def initialize(self, frame: np.ndarray, box: object, where: str = "init box") -> None:
        """Starts a track on ``frame`` (uint8) with ``box`` = (x, y, w, h)."""
        image = to_rgb(frame, self.color, "init frame")
        init = check_box(box, image.shape[:2], where)
        self._num = self._den = None
        self._peak_mean = None
        self._ratios.clear()
        self._lost_frames = 0
        self.peak_ratio = 1.0
        spectra, _ = self._spectra(image, init, (1.0,))
        self._learn(spectra[0], 1.0)
        self._box = init.copy()

    def track(self, frame: np.ndarray) -> TrackResult:
        """The box in the next frame."""
        if self._num is None or self._den is None or self._box is None:
            raise RuntimeError("DCFTracker.track() called before initialize()")
        image = to_rgb(frame, self.color, "frame")
        if self._lost_frames:
            return self._redetect(image)
        spectra, wins = self._spectra(image, self._box, self.scales)
        responses = torch.fft.ifft2((self._filter()[None] * spectra).sum(1)).real
        best = None
        for s, (factor, win, response) in enumerate(zip(self.scales, wins, responses, strict=True)):
            y, x, peak = subcell_peak(response)
            weighted = peak if factor == 1.0 else peak * self.scale_penalty
            if best is None or weighted > best[0]:
                best = (weighted, s, factor, win, y, x, peak)
        _, s, factor, win, y, x, peak = best
        hw = image.shape[:2]
        if not math.isfinite(peak):  # a broken response moves nothing and teaches nothing
            self.peak_ratio = 0.0
            state = self._state(0.0)
            self._lost_frames = 1 if state == "lost" else 0
            box = clip_box(self._box, hw, margin=self._margin())
            return TrackResult(tuple(float(v) for v in box), 0.0, 0, state=state)
        dy, dx, cx, cy = self._peak_centre(win, y, x)
        size = 1.0 + self.scale_lr * (factor - 1.0)
        w, h = float(self._box[2]) * size, float(self._box[3]) * size
        # The state keeps the whole size and a centre inside the frame; only the reported box is clipped, so
        # a target that leaves the frame in part keeps its size for when it comes back.
        cx, cy = min(max(cx, 0.0), float(hw[1])), min(max(cy, 0.0), float(hw[0]))
        self.peak_ratio = 1.0 if self._peak_mean is None else peak / self._peak_mean
        state = self._state(self.peak_ratio)
        if state == "lost":  # the box stays; nothing learned; the next frames search the whole frame
            self._lost_frames = 1
        else:
            self._box = np.array([cx - w / 2, cy - h / 2, w, h])
            if self._peak_mean is None or peak >= self.update_threshold * self._peak_mean:
                if self.learning_rate > 0:
                    if factor == 1.0:
                        # The same crop's spectrum, shifted so that the new centre is the crop's centre.
                        sample = shift_spectrum(spectra[s], dy, dx)
                    else:
                        sample = self._spectra(image, self._box, (1.0,))[0][0]
                    self._learn(sample, self.learning_rate)
                self._peak_mean = peak if self._peak_mean is None else 0.9 * self._peak_mean + 0.1 * peak
        box = clip_box(self._box, hw, margin=self._margin())
        return TrackResult(tuple(float(v) for v in box), min(1.0, max(0.0, peak)), 0, state=state)

    def _peak_centre(self, win: CropWindow, y: float, x: float) -> tuple[float, float, float, float]:
        """(dy, dx) cells from the label's peak to a response peak at (y, x) of ``win``'s crop, and the image
        px (cx, cy) it puts the centre at. The label peaks at cell n//2; the shift is wrapped, as the
        response is circular."""
        n = self.crop_size // STRIDE
        dy, dx = (y - n // 2 + n / 2) % n - n / 2, (x - n // 2 + n / 2) % n - n / 2
        cell = STRIDE * win.side / self.crop_size  # image px per cell of that crop
        return dy, dx, win.x0 + win.side / 2 + dx * cell, win.y0 + win.side / 2 + dy * cell

    def _state(self, ratio: float) -> str:
        """This frame's state from its peak ratio and the recent ones (``lost`` only with ``redetect``)."""
        self._ratios.append(ratio)
        if self.redetect and sum(self._ratios) / len(self._ratios) < self.lost_threshold:
            return "lost"
        return "uncertain" if ratio < self.uncertain_threshold else "tracked"

    def _redetect(self, image: np.ndarray) -> TrackResult:
        """A lost frame: the box held, a whole-frame search every ``redetect_every`` frames, each candidate
        checked in a crop of its own; the track resumes at the best one if its peak ratio reaches
        ``redetect_threshold``."""
        hw = image.shape[:2]
        held = clip_box(self._box, hw, margin=self._margin())
        searched = (self._lost_frames - 1) % self.redetect_every == 0
        self._lost_frames += 1
        best = (0.0, None)
        if searched and self._peak_mean:
            w, h = float(self._box[2]), float(self._box[3])
            spectral = self._filter()
            for cx, cy in self.frame_candidates(image):
                box = np.array([cx - w / 2, cy - h / 2, w, h])
                spectra, wins = self._spectra(image, box, (1.0,))
                response = torch.fft.ifft2((spectral * spectra[0]).sum(0)).real
                y, x, peak = subcell_peak(response)
                if math.isfinite(peak) and peak > best[0]:
                    best = (peak, self._peak_centre(wins[0], y, x)[2:])
        peak, centre = best
        self.peak_ratio = peak / self._peak_mean if self._peak_mean else 0.0
        score = min(1.0, max(0.0, peak))
        if centre is None or self.peak_ratio < self.redetect_threshold:
            return TrackResult(tuple(float(v) for v in held), score, 0, state="lost")
        w, h = float(self._box[2]), float(self._box[3])
        cx, cy = min(max(centre[0], 0.0), float(hw[1])), min(max(centre[1], 0.0), float(hw[0]))
        self._box = np.array([cx - w / 2, cy - h / 2, w, h])
        self._lost_frames = 0
        self._ratios.clear()
        self._ratios.append(self.peak_ratio)
        state = "uncertain" if self.peak_ratio < self.uncertain_threshold else "tracked"
        box = clip_box(self._box, hw, margin=self._margin())
        return TrackResult(tuple(float(v) for v in box), score, 0, state=state)

    def _margin(self) -> float:
        """``clip_box``'s margin: 2 px, or the box's side if smaller (tiny targets stay tiny)."""
        return min(float(self._box[2]), float(self._box[3]), 2.0)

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
"""

from __future__ import annotations

import functools
import math
import os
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
    ) -> None:
        values = {
            "search_factor": (search_factor, search_factor > 0),
            "sigma_factor": (sigma_factor, sigma_factor > 0),
            "lam": (lam, lam > 0),
            "learning_rate": (learning_rate, 0.0 <= learning_rate <= 1.0),
            "update_threshold": (update_threshold, update_threshold >= 0.0),
            "scale_penalty": (scale_penalty, 0.0 < scale_penalty <= 1.0),
            "scale_lr": (scale_lr, 0.0 <= scale_lr <= 1.0),
        }
        for name, (value, ok) in values.items():
            if not (ok and math.isfinite(value)):
                raise ValueError(f"DCFTracker: {name}={value} is out of range")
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
        self._peak_mean: float | None = None
        self._box: np.ndarray | None = None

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
        crops = self._crops(image, wins)
        x = torch.from_numpy(crops).to(self.device).permute(0, 3, 1, 2).float() / 255.0
        x = (x - self._mean) / self._std
        if self._openvino is not None:
            f = self._openvino(x.contiguous())
        else:
            with torch.no_grad():
                f = self.features(x)
        f = f / f.pow(2).sum(1, keepdim=True).mean((2, 3), keepdim=True).clamp_min(1e-12).sqrt()
        return torch.fft.fft2(f * self._window), wins

    def _learn(self, spectra: torch.Tensor, rate: float) -> None:
        num = self._label_fft.conj() * spectra
        den = spectra.abs().pow(2).sum(0)
        if self._num is None or self._den is None:
            self._num, self._den = num, den
        else:
            self._num = (1.0 - rate) * self._num + rate * num
            self._den = (1.0 - rate) * self._den + rate * den

    def initialize(self, frame: np.ndarray, box: object, where: str = "init box") -> None:
        """Starts a track on ``frame`` (uint8) with ``box`` = (x, y, w, h)."""
        image = to_rgb(frame, self.color, "init frame")
        init = check_box(box, image.shape[:2], where)
        self._num = self._den = None
        self._peak_mean = None
        spectra, _ = self._spectra(image, init, (1.0,))
        self._learn(spectra[0], 1.0)
        self._box = init.copy()

    def track(self, frame: np.ndarray) -> TrackResult:
        """The box in the next frame."""
        if self._num is None or self._den is None or self._box is None:
            raise RuntimeError("DCFTracker.track() called before initialize()")
        image = to_rgb(frame, self.color, "frame")
        spectra, wins = self._spectra(image, self._box, self.scales)
        den = self._den + self.lam * self._den.mean()
        responses = torch.fft.ifft2((self._num.conj()[None] * spectra).sum(1) / den).real
        best = None
        for s, (factor, win, response) in enumerate(zip(self.scales, wins, responses, strict=True)):
            y, x, peak = subcell_peak(response)
            weighted = peak if factor == 1.0 else peak * self.scale_penalty
            if best is None or weighted > best[0]:
                best = (weighted, s, factor, win, y, x, peak)
        _, s, factor, win, y, x, peak = best
        hw = image.shape[:2]
        if not math.isfinite(peak):  # a broken response moves nothing and teaches nothing
            return TrackResult(tuple(float(v) for v in clip_box(self._box, hw, margin=self._margin())), 0.0, 0)
        n = self.crop_size // STRIDE
        # The label peaks at cell n//2: the shift is from there, wrapped (the response is circular).
        dy, dx = (y - n // 2 + n / 2) % n - n / 2, (x - n // 2 + n / 2) % n - n / 2
        cell = STRIDE * win.side / self.crop_size  # image px per cell of that crop
        cx, cy = win.x0 + win.side / 2 + dx * cell, win.y0 + win.side / 2 + dy * cell
        size = 1.0 + self.scale_lr * (factor - 1.0)
        w, h = float(self._box[2]) * size, float(self._box[3]) * size
        # The state keeps the whole size and a centre inside the frame; only the reported box is clipped, so
        # a target that leaves the frame in part keeps its size for when it comes back.
        cx, cy = min(max(cx, 0.0), float(hw[1])), min(max(cy, 0.0), float(hw[0]))
        self._box = np.array([cx - w / 2, cy - h / 2, w, h])
        if self.learning_rate > 0 and (self._peak_mean is None or peak >= self.update_threshold * self._peak_mean):
            if factor == 1.0:
                # The same crop's spectrum, shifted so that the new centre is the crop's centre.
                sample = shift_spectrum(spectra[s], dy, dx)
            else:
                sample = self._spectra(image, self._box, (1.0,))[0][0]
            self._learn(sample, self.learning_rate)
            self._peak_mean = peak if self._peak_mean is None else 0.9 * self._peak_mean + 0.1 * peak
        box = clip_box(self._box, hw, margin=self._margin())
        return TrackResult(tuple(float(v) for v in box), min(1.0, max(0.0, peak)), 0)

    def _margin(self) -> float:
        """``clip_box``'s margin: 2 px, or the box's side if smaller (tiny targets stay tiny)."""
        return min(float(self._box[2]), float(self._box[3]), 2.0)

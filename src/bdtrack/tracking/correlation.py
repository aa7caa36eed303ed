"""A tracker with no tracking training: ImageNet CNN features and cross-correlation.

It shows, in every table, what training for tracking adds to features that were only trained to
classify ImageNet. Frame 1: a crop of side ``search_factor·sqrt(w·h)`` around the target, resized to
``crop_size``, through EfficientNet-Lite0 to stride 8 (:mod:`bdtrack.models.efficientnet`); the feature
cells that cover the target's centre (the target's extent in cells, at least one) are the kernel.
Every later frame: the same crop around the previous box, its features cross-correlated with the kernel
(cosine similarity of each window with the kernel), multiplied by a Hann window over the response, and
the argmax moves the box. The box size never changes: this baseline locates, it does not measure.

With ``deit=PATH`` the features are those of a DeiT-tiny distilled from that CNN (``bdtrack distill``,
stride 16): the same tracker measures how much of the teacher's real-image features the student holds.

The frame's score is the cosine similarity at the peak, clamped to [0, 1].
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from bdtrack.data.crops import clip_box, crop_window, warp_crop
from bdtrack.models.efficientnet import LITE_MEAN, LITE_STD, EfficientNetLiteFeatures
from bdtrack.tracking.frames import check_box, to_rgb
from bdtrack.tracking.tracker import TrackResult


def centre_kernel(features: torch.Tensor, w_cells: float, h_cells: float) -> tuple[torch.Tensor, tuple[float, float]]:
    """The unit-norm kernel of the feature cells that cover a target of ``w_cells`` × ``h_cells`` cells at the
    centre of a (1, C, n, n) map (at least one cell), and where the target's centre lies from the kernel's
    centre, (y, x) in cells (−½ for an odd kernel side)."""
    n = features.shape[-1]
    kw = max(1, min(n, round(w_cells)))
    kh = max(1, min(n, round(h_cells)))
    top, left = (n - kh) // 2, (n - kw) // 2
    kernel = features[:, :, top : top + kh, left : left + kw]
    return kernel / kernel.norm().clamp_min(1e-6), (n / 2.0 - (top + kh / 2.0), n / 2.0 - (left + kw / 2.0))


def cosine_response(features: torch.Tensor, kernel: torch.Tensor) -> torch.Tensor:
    """(1, 1, H', W'): the cosine similarity of ``kernel`` with every window of ``features`` (padding
    ``k // 2``, so output cell (i, j) is the window from input cell (i − kh//2, j − kw//2))."""
    kh, kw = kernel.shape[-2:]
    num = F.conv2d(features, kernel, padding=(kh // 2, kw // 2))
    ones = features.new_ones(1, 1, kh, kw)
    energy = F.conv2d(features.pow(2).sum(1, keepdim=True), ones, padding=(kh // 2, kw // 2))
    return num / energy.clamp_min(1e-12).sqrt()


def cell_centred(response: torch.Tensor, kernel: torch.Tensor) -> torch.Tensor:
    """:func:`cosine_response` of ``kernel`` with one value per input cell, at the cell where the kernel's
    centre lies: an even kernel side puts the outputs on cell borders, so two neighbours are averaged."""
    kh, kw = kernel.shape[-2:]
    if kh % 2 == 0:
        response = 0.5 * (response[:, :, :-1] + response[:, :, 1:])
    if kw % 2 == 0:
        response = 0.5 * (response[:, :, :, :-1] + response[:, :, :, 1:])
    return response


def peak_cells(iy: int, ix: int, kernel: torch.Tensor, offset: tuple[float, float]) -> tuple[float, float]:
    """Where the target's centre lies, (y, x) in input cells, for a peak at output cell (iy, ix) of
    :func:`cosine_response` with ``kernel`` and the kernel's ``offset`` from :func:`centre_kernel`."""
    kh, kw = kernel.shape[-2:]
    # The window centred on output cell (iy, ix) covers input cells iy − kh//2 … (padding kh//2).
    return iy - kh // 2 + kh / 2.0 + offset[0], ix - kw // 2 + kw / 2.0 + offset[1]


class _Projected(torch.nn.Module):
    """A distilled student as a feature map: its head's teacher-space channels, or its raw tokens."""

    def __init__(self, student: torch.nn.Module, project: bool) -> None:
        super().__init__()
        self.student, self.project = student, project

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.student(x, project=self.project)


class CorrelationTracker:
    """Cross-correlation of ImageNet EfficientNet-Lite0 features (stride 8 or 16), fixed box size.

    Args:
        search_factor: Crop side over sqrt(w·h) (4, as the trackers' search region).
        crop_size: Side the crop is resized to (256 → a 32×32 feature map at stride 8).
        stride: Feature stride of the EfficientNet-Lite0 stem: 8 (block 4, 40 channels) or 16 (block 10,
            112 channels, what the bundled model's tokens are made of).
        hann: Multiply the response by a Hann window.
        color: Channel order of the frames: ``bgr`` (OpenCV) or ``rgb``.
        device: Torch device.
        deit: A distilled DeiT-tiny file (:class:`bdtrack.models.deit_features.DeitFeatures`) whose features
            replace the CNN's; stride 16 only.
        deit_tokens: ``head`` (the student's map onto the teacher's 112 channels) or ``raw`` (its 192-wide
            final tokens).
    """

    def __init__(
        self,
        search_factor: float = 4.0,
        crop_size: int = 256,
        stride: int = 8,
        hann: bool = True,
        color: str = "bgr",
        device: str | torch.device = "cpu",
        deit: str | None = None,
        deit_tokens: str = "head",
    ) -> None:
        if deit is not None and stride != 16:
            raise ValueError(f"stride={stride}: a distilled DeiT-tiny ({deit}) gives features at stride 16 only")
        if deit_tokens not in ("head", "raw"):
            raise ValueError(f"deit_tokens={deit_tokens!r} is not 'head' or 'raw'")
        if stride not in (8, 16):
            raise ValueError(f"stride={stride}: the EfficientNet-Lite0 stem gives features at stride 8 or 16")
        if not search_factor > 0 or crop_size % stride:
            raise ValueError(
                f"search_factor={search_factor} must be > 0 and crop_size={crop_size} a multiple of {stride}"
            )
        self.stride = stride
        self.search_factor = search_factor
        self.crop_size = crop_size
        self.hann = hann
        self.color = color
        self.device = torch.device(device)
        mean, std = LITE_MEAN, LITE_STD
        if deit is None:
            self.features: torch.nn.Module = EfficientNetLiteFeatures(stride=stride)
            self.features.load_lite0()
        else:
            from bdtrack.models.deit_features import DeitFeatures
            from bdtrack.models.preprocess import IMAGENET_MEAN, IMAGENET_STD

            student = DeitFeatures.from_file(deit)
            project = deit_tokens == "head"
            self.features = _Projected(student, project)
            mean, std = IMAGENET_MEAN, IMAGENET_STD
        self.features = self.features.eval().to(self.device)
        self.features.requires_grad_(False)
        self._mean = torch.tensor(mean, device=self.device).view(1, 3, 1, 1)
        self._std = torch.tensor(std, device=self.device).view(1, 3, 1, 1)
        self._kernel: torch.Tensor | None = None
        self._offset = (0.0, 0.0)
        self._box: np.ndarray | None = None

    def normalised(self, crop: np.ndarray) -> torch.Tensor:
        """(1, 3, H, W): an RGB uint8 crop as the feature module's input."""
        x = torch.from_numpy(np.ascontiguousarray(crop)).to(self.device).permute(2, 0, 1)[None].float() / 255.0
        return (x - self._mean) / self._std

    def features_of(self, crop: np.ndarray) -> torch.Tensor:
        """(1, C, n, n) features of an RGB uint8 crop."""
        with torch.no_grad():
            return self.features(self.normalised(crop))

    def _feature_map(self, image: np.ndarray, box: np.ndarray) -> tuple[torch.Tensor, float, float, float]:
        """Features of the crop around ``box`` and the crop's (x0, y0, image px per crop px)."""
        win = crop_window(box, self.search_factor, self.crop_size, mode="exact")
        return self.features_of(warp_crop(image, win)), win.x0, win.y0, win.side / self.crop_size

    def initialize(self, frame: np.ndarray, box: object, where: str = "init box") -> None:
        """Starts a track on ``frame`` (uint8) with ``box`` = (x, y, w, h)."""
        image = to_rgb(frame, self.color, "init frame")
        init = check_box(box, image.shape[:2], where)
        f, _, _, px = self._feature_map(image, init)
        cells = self.stride * px  # image pixels per feature cell
        self._kernel, self._offset = centre_kernel(f, init[2] / cells, init[3] / cells)
        self._box = init.copy()

    def track(self, frame: np.ndarray) -> TrackResult:
        """The box in the next frame (same size as the init box)."""
        if self._kernel is None or self._box is None:
            raise RuntimeError("CorrelationTracker.track() called before initialize()")
        image = to_rgb(frame, self.color, "frame")
        f, x0, y0, px = self._feature_map(image, self._box)
        response = cosine_response(f, self._kernel)[0, 0]
        rh, rw = response.shape
        windowed = response
        if self.hann:
            wy = torch.hann_window(rh + 2, periodic=False, device=f.device)[1:-1]
            wx = torch.hann_window(rw + 2, periodic=False, device=f.device)[1:-1]
            windowed = response * torch.outer(wy, wx)
        idx = int(windowed.argmax())
        iy, ix = divmod(idx, rw)
        cy_cells, cx_cells = peak_cells(iy, ix, self._kernel, self._offset)
        cx = x0 + cx_cells * self.stride * px
        cy = y0 + cy_cells * self.stride * px
        w, h = float(self._box[2]), float(self._box[3])
        # The state keeps the init size and a centre inside the frame; only the reported box is clipped. With
        # the clipped box as the state, a target at the frame's edge shrank the box for good.
        hw = image.shape[:2]
        cx, cy = min(max(cx, 0.0), float(hw[1])), min(max(cy, 0.0), float(hw[0]))
        self._box = np.array([cx - w / 2, cy - h / 2, w, h])
        box = clip_box(self._box, hw, margin=min(w, h, 10.0))
        score = float(response[iy, ix])
        return TrackResult(tuple(float(v) for v in box), min(1.0, max(0.0, score)) if math.isfinite(score) else 0.0, 0)

"""Whole-frame re-detection proposals from ImageNet features (``TrackConfig.redetect_search=proposals``).

A whole-frame search in tiles runs the network once per tile (up to ``redetect_max_tiles``, 24): a second or
more a frame on a 2-core CPU. Proposals replace the tiles by a few places worth a look. At the first frame
the cells of EfficientNet-Lite0's stride-8 features (ImageNet weights of the PyPI wheel, the features of the
correlation baseline, :mod:`bdtrack.tracking.correlation`) that cover the target are the kernel. On a lost
frame the whole frame is resized so that the last confident box has the kernel's scale (never beyond
``max_side`` pixels), its features are cross-correlated with the kernel (cosine), and the ``count`` best
peaks, each at least a kernel apart, are where the network's search crops go.

The whole-frame feature pass is the proposals' cost: in PyTorch eager it takes about as long as the network
on the tiles it saves. With ``runtime="openvino"`` (what the tracker asks for when OpenVINO runs its
network) it runs in OpenVINO, converted once per resized-frame shape (the shape stays the same while a
target is lost: the frame's and the last confident box's sizes fix it) and cached.
"""

from __future__ import annotations

import math
import warnings

import cv2
import numpy as np
import torch

from bdtrack.tracking.correlation import CorrelationTracker, centre_kernel, cosine_response, peak_cells

STRIDE = 8
CROP = 256
RUNTIMES = ("torch", "openvino")
# Compiled OpenVINO feature graphs kept per tracker (one per resized-frame shape, least recently used dropped).
_CACHED_SHAPES = 4


class OpenVinoFeatures:
    """The stride-8 feature module in OpenVINO, one compiled graph per input shape (its ``same`` padding
    is fixed at conversion, so a graph serves one shape)."""

    def __init__(self, module: torch.nn.Module, precision: str, threads: int | None) -> None:
        from bdtrack.export import require
        from bdtrack.export.openvino import compile_config

        self._ov = require("openvino", "the stem's features in OpenVINO (re-detection proposals, the dcf tracker)")
        self._module = module
        self._config = compile_config(precision, threads)
        self._core = self._ov.Core()
        self._requests: dict[tuple[int, ...], object] = {}

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        key = tuple(x.shape)
        request = self._requests.pop(key, None)  # re-inserted last: the least recently used goes first
        if request is None:
            with warnings.catch_warnings():  # the tracer's notes on the module's shape arithmetic
                warnings.simplefilter("ignore", torch.jit.TracerWarning)
                graph = self._ov.convert_model(self._module, example_input=x)
            request = self._core.compile_model(graph, "CPU", self._config).create_infer_request()
            if len(self._requests) >= _CACHED_SHAPES:
                self._requests.pop(next(iter(self._requests)))
        self._requests[key] = request
        return torch.from_numpy(np.array(request.infer({0: x.numpy()})[0]))


class AppearanceProposals:
    """Places in a whole frame that look like the first frame's target.

    Args:
        count: Proposals per frame.
        search_factor: The template crop's side over sqrt(w·h), resized to 256 px (as the correlation
            baseline's crop: the target's side is then 64 px, 8 feature cells).
        max_side: Longest side of the resized frame (bounds the cost for tiny targets, whose frame would
            otherwise be enlarged many times).
        device: Torch device of the features.
        runtime: What computes the whole frame's features: ``torch`` or ``openvino`` (the template's always
            run in PyTorch: once per track).
        precision: OpenVINO's inference precision for them, ``fp32`` or ``bf16``.
        threads: OpenVINO's inference threads (None: all cores).
    """

    def __init__(
        self,
        count: int = 3,
        search_factor: float = 4.0,
        max_side: int = 1024,
        device: str = "cpu",
        runtime: str = "torch",
        precision: str = "fp32",
        threads: int | None = None,
    ) -> None:
        if count < 1 or max_side < 2 * STRIDE:
            raise ValueError(f"count={count} must be at least 1 and max_side={max_side} at least {2 * STRIDE}")
        if runtime not in RUNTIMES:
            raise ValueError(f"runtime={runtime!r} is not one of {', '.join(RUNTIMES)}")
        if precision not in ("fp32", "bf16"):
            raise ValueError(f"precision={precision!r} of the proposals' features is not fp32 or bf16")
        if runtime == "openvino" and torch.device(device).type != "cpu":
            raise ValueError(f"runtime='openvino' computes on the CPU; device={device!r} was asked for")
        self.count = count
        self.max_side = max_side
        self.search_factor = search_factor
        # The correlation baseline's feature extractor (weights, normalisation, crops), used for its features only.
        self._features = CorrelationTracker(search_factor, CROP, STRIDE, hann=False, color="rgb", device=device)
        self._kernel: torch.Tensor | None = None
        self._offset = (0.0, 0.0)
        self.runtime = runtime
        self._frame_features: OpenVinoFeatures | None = None
        if runtime == "openvino":
            self._frame_features = OpenVinoFeatures(self._features.features, precision, threads)

    def _whole_frame_features(self, small: np.ndarray) -> torch.Tensor:
        """(1, C, h/8, w/8) features of the resized RGB frame, in :attr:`runtime`."""
        if self._frame_features is None:
            return self._features.features_of(small)
        return self._frame_features(self._features.normalised(small))

    def set_template(self, image: np.ndarray, box: np.ndarray) -> None:
        """The kernel from an RGB uint8 frame and the target's (x, y, w, h) box in it."""
        feats, _, _, px = self._features._feature_map(image, np.asarray(box, np.float64))
        cells = STRIDE * px  # image pixels per feature cell
        self._kernel, self._offset = centre_kernel(feats, box[2] / cells, box[3] / cells)

    def scale_for(self, hw: tuple[int, int], box: np.ndarray) -> float:
        """Resized pixels per frame pixel for a frame of (H, W) whose target is ``box``."""
        scale = CROP / (self.search_factor * math.sqrt(float(box[2]) * float(box[3])))
        return min(scale, self.max_side / max(hw))

    def __call__(self, image: np.ndarray, box: np.ndarray) -> list[tuple[float, float, float]]:
        """The proposals in an RGB uint8 frame for a target of ``box``'s size: (cx, cy, cosine) in frame
        pixels, best first."""
        if self._kernel is None:
            raise RuntimeError("AppearanceProposals called before set_template()")
        h, w = image.shape[:2]
        scale = self.scale_for((h, w), box)
        nw = max(2 * STRIDE, round(w * scale / STRIDE) * STRIDE)
        nh = max(2 * STRIDE, round(h * scale / STRIDE) * STRIDE)
        small = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
        response = cosine_response(self._whole_frame_features(small), self._kernel)[0, 0].clone()
        kh, kw = self._kernel.shape[-2:]
        sx, sy = w / nw, h / nh
        out = []
        for _ in range(self.count):
            iy, ix = divmod(int(response.argmax()), response.shape[1])
            value = float(response[iy, ix])
            if not value > -1.5:  # every cell already taken by a better peak
                break
            cy_cells, cx_cells = peak_cells(iy, ix, self._kernel, self._offset)
            out.append((cx_cells * STRIDE * sx, cy_cells * STRIDE * sy, value))
            response[max(0, iy - kh) : iy + kh + 1, max(0, ix - kw) : ix + kw + 1] = -2.0
        return out

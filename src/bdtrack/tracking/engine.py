"""What runs the network for the tracker: one template, then one search crop per frame.

An engine takes uint8 RGB crops and returns the head's maps as numpy arrays plus the number of blocks it
ran. :class:`TorchEngine` runs :class:`~bdtrack.models.bdtrack.BDTrackNet` in PyTorch; exported
runtimes provide the same two methods, so the tracker's crops, window and map-back are shared by all.

The exported runtimes' side is here too, without importing any runtime: :class:`GraphRuntime` (what a
runtime of :mod:`bdtrack.tracking.engines_onnx` or :mod:`bdtrack.tracking.engines_openvino` offers the
host loop of :class:`~bdtrack.tracking.engines_export.ExportedEngine`) and the :class:`Maps` and
:class:`DepthResult` it returns.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn

from bdtrack.config import DYNAMIC, ExitPolicy, parse_exit_policy
from bdtrack.models.preprocess import Normalize
from bdtrack.utils.env import TORCH_NO_BF16, torch_cpu_bf16

log = logging.getLogger(__name__)


@dataclass
class EngineOutput:
    """Head outputs for one search crop: (H, W) score, (2, H, W) size and offset maps, blocks run, and the
    head evaluations it cost (more than 1 for the patience and confidence policies)."""

    score_map: np.ndarray
    size_map: np.ndarray
    offset_map: np.ndarray
    exit_layer: int
    head_calls: int = 1


class Engine(Protocol):
    """Runs the network for a tracker. An engine that has an ``exit_policy`` attribute (an
    :class:`~bdtrack.config.ExitPolicy`) owns the policy: the tracker's config must name the same one."""

    def set_template(self, template: np.ndarray) -> None: ...

    def run(self, search: np.ndarray) -> EngineOutput: ...

    def run_batch(self, searches: np.ndarray) -> list[EngineOutput]:
        """(B, H, W, 3) search crops against the one template (re-detection tiles)."""
        ...


@dataclass
class Maps:
    """Head outputs of one request, as the graphs give them: (1,1,H,W), (1,2,H,W), (1,2,H,W)."""

    score: np.ndarray
    size: np.ndarray
    offset: np.ndarray


@dataclass
class DepthResult:
    """A ``depth_k`` request: maps at depth k, exit scores by gate, and the tokens at depth j on demand."""

    maps: Maps
    scores: dict[int, np.float32]
    tokens: Callable[[int], Any]


def token_feeds(state: Any) -> dict[str, Any]:
    """A token handle as the inputs of the next graph: ``{"tokens": ...}``, or under candidate elimination
    (where a runtime hands on ``{"tokens", "keep"}``) both, tokens first."""
    return dict(state) if isinstance(state, dict) else {"tokens": state}


class GraphRuntime(Protocol):
    """What a runtime offers the host loop. Token handles are opaque (numpy arrays, OpenVINO tensors)."""

    def set_template(self, template: np.ndarray) -> None: ...

    def depth(self, k: int, search: np.ndarray) -> DepthResult: ...

    def maps(self, k: int, search: np.ndarray) -> Maps: ...

    def stem(self, search: np.ndarray) -> tuple[Any, np.float32 | None]: ...

    def block(self, b: int, tokens: Any) -> tuple[Any, np.float32 | None]: ...

    def head(self, tokens: Any) -> Maps: ...

    def compile(self, graphs: list[str]) -> None: ...


class TorchEngine:
    """Runs the PyTorch network at batch 1.

    Args:
        net: The network (put in eval mode here).
        device: Where to run it.
        exit_policy: An exit policy (:class:`~bdtrack.config.ExitPolicy`, or its text).
        precision: ``fp32`` or ``bf16`` (autocast).
    """

    def __init__(
        self,
        net: nn.Module,
        device: torch.device | str = "cpu",
        exit_policy: ExitPolicy | str = DYNAMIC,
        precision: str = "fp32",
    ) -> None:
        if precision not in ("fp32", "bf16", "fp16"):
            raise ValueError(f"precision {precision!r} is not one of fp32, bf16, fp16")
        self.device = torch.device(device)
        self.net = net.to(self.device).eval()
        self.normalize = Normalize().to(self.device)
        self.exit_policy = parse_exit_policy(exit_policy)
        self.precision = precision
        self._template: torch.Tensor | None = None
        if precision == "bf16" and self.device.type == "cpu" and not torch_cpu_bf16():
            log.warning("precision bf16: %s; use precision='fp32' on this CPU", TORCH_NO_BF16)

    def _tensor(self, image: np.ndarray) -> torch.Tensor:
        return self.normalize(torch.from_numpy(image).unsqueeze(0).to(self.device))

    def set_template(self, template: np.ndarray) -> None:
        self._template = self._tensor(template)

    @torch.inference_mode()
    def run(self, search: np.ndarray) -> EngineOutput:
        return self._forward(self._tensor(search))[0]

    @torch.inference_mode()
    def run_batch(self, searches: np.ndarray) -> list[EngineOutput]:
        """One batch through the network: the cached template tensor repeated, each crop exiting on its
        own under the exit policy (``dynamic`` included)."""
        return self._forward(self.normalize(torch.from_numpy(np.ascontiguousarray(searches)).to(self.device)))

    def _forward(self, x: torch.Tensor) -> list[EngineOutput]:
        assert self._template is not None, "set_template() first"
        template = self._template.expand(x.shape[0], -1, -1, -1)
        dtype = {"bf16": torch.bfloat16, "fp16": torch.float16}.get(self.precision)
        with torch.autocast(self.device.type, dtype=dtype, enabled=dtype is not None):
            tok = self.net.forward_tokens(template, x, self.exit_policy)
            maps = tok["head_maps"] if "head_maps" in tok else self.net.head(tok["tokens"])
        score = maps["score_map"][:, 0].float().cpu().numpy()
        size = maps["size_map"].float().cpu().numpy()
        offset = maps["offset_map"].float().cpu().numpy()
        layers = tok["exit_layer"].tolist()
        calls = tok["head_calls"].tolist()
        return [EngineOutput(score[i], size[i], offset[i], int(layers[i]), int(calls[i])) for i in range(x.shape[0])]

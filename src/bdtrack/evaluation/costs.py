"""What one tracked frame costs the network, in multiply-accumulates, from what the result files record.

A frame that ran L blocks, called the head H times and read G exit gates costs

    MACs = embed + L·block + H·head + G·gate

(under candidate elimination the L blocks are summed one by one: each costs less than the one before
the tokens were dropped)

with each stage counted once at batch 1 by ``torch.utils.flop_counter`` on the math attention path, the
``macs`` convention of ``bdtrack profile`` (:func:`bdtrack.models.profile.macs_at_depth`): ``fixed:k``
gives that function's number for k blocks. The costs depend on the model config only, not on the weights.
Only the network is counted: the crop, the window and the map-back are not.

G counts the gates the exit policy reads: under ``dynamic`` the gates in front of blocks n_enf … L (all
of them when the frame ran every block), under the other policies none. (The PyTorch forward also scores
the gates under the other policies, as a by-product: K multiply-accumulates each, 320 for the DeiT-tiny
crops, a millionth of a block.)
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from bdtrack.config import ModelConfig, parse_exit_policy


@dataclass(frozen=True)
class StageMacs:
    """MACs of each stage at batch 1.

    Attributes:
        embed: Patch embedding and position embeddings of template and search.
        block: One Transformer block on every token.
        gate: One exit gate (0 for a model without DEEM).
        head: One head call: the final norm and the centre head.
        blocks: Under candidate elimination (``model.ce_blocks``), each block's own MACs, which fall as
            tokens are dropped; empty: every block costs ``block``.
    """

    embed: int
    block: int
    gate: int
    head: int
    blocks: tuple[int, ...] = ()

    def blocks_macs(self, exit_layer: float) -> float:
        """MACs of the first ``exit_layer`` blocks (a fractional count interpolates between its neighbours)."""
        if not self.blocks:
            return self.block * exit_layer
        lo = int(np.floor(exit_layer))
        done = float(sum(self.blocks[:lo]))
        return done + (exit_layer - lo) * self.blocks[lo] if lo < len(self.blocks) else done

    def frame(self, exit_layer: float, head_calls: float = 1, gates: float = 0) -> float:
        """MACs of a frame (or, given means over frames, the mean MACs per frame: linear in all but the
        blocks under candidate elimination, whose mean :func:`mean_frame_macs` takes over the histogram)."""
        return self.embed + self.blocks_macs(exit_layer) + self.head * head_calls + self.gate * gates


def _count(fn, out: list | None = None) -> int:
    """MACs of one call of ``fn`` (its result appended to ``out`` when given)."""
    import torch
    from torch.nn.attention import SDPBackend, sdpa_kernel
    from torch.utils.flop_counter import FlopCounterMode

    with torch.inference_mode(), sdpa_kernel(SDPBackend.MATH), FlopCounterMode(display=False) as counter:
        result = fn()
    if out is not None:
        out.append(result)
    return counter.get_total_flops() // 2


@functools.lru_cache(maxsize=8)
def stage_macs(cfg: ModelConfig) -> StageMacs:
    """Counts each stage of the network ``cfg`` describes (built here, on the CPU, untrained)."""
    import torch

    from bdtrack.models.bdtrack import BDTrackNet

    net = BDTrackNet(cfg).eval()
    z = torch.zeros(1, 3, cfg.template_size, cfg.template_size)
    x = torch.zeros(1, 3, cfg.search_size, cfg.search_size)
    with torch.inference_mode():
        tokens = net.backbone.embed(z, x)
    gate = _count(lambda: net.exit_score(cfg.n_enf, tokens)) if net.exit_gates is not None else 0
    blocks: list[int] = []
    if net.eliminates:
        state: list = [(tokens, None)]
        for b in range(cfg.depth):  # each block counted on what the one before left running
            blocks.append(_count(lambda b=b, t_keep=state[-1]: net.step(b, *t_keep), state))
    return StageMacs(
        embed=_count(lambda: net.backbone.embed(z, x)),
        block=_count(lambda: net.run_block(0, tokens)),
        gate=gate,
        head=_count(lambda: net.head(tokens)),
        blocks=tuple(blocks),
    )


def gates_read(policy: str, exit_layer: np.ndarray | int, cfg: ModelConfig) -> np.ndarray:
    """Exit gates the policy reads on frames that ran ``exit_layer`` blocks (see the module docstring)."""
    kind, _ = parse_exit_policy(policy)
    layers = np.asarray(exit_layer)
    if kind != "dynamic" or not cfg.deem:
        return np.zeros_like(layers)
    return np.clip(np.minimum(layers + 1, cfg.depth) - cfg.n_enf, 0, None)


def frame_macs(cfg: ModelConfig, exit_layer: float, head_calls: float = 1, gates: float = 0) -> float:
    """MACs of one frame of the network ``cfg`` that ran ``exit_layer`` blocks, called the head
    ``head_calls`` times and read ``gates`` exit gates."""
    return stage_macs(cfg).frame(exit_layer, head_calls, gates)


def mean_frame_macs(cfg: ModelConfig, policy: str, histogram: Mapping[int, int], mean_head_calls: float = 1.0) -> float:
    """Mean MACs per tracked frame of a run under ``policy``, from its histogram of executed blocks and its
    mean head calls per frame."""
    layers = np.array(sorted(histogram), dtype=np.int64)
    counts = np.array([histogram[int(k)] for k in layers], dtype=np.float64)
    if counts.sum() <= 0:
        raise ValueError("the exit histogram holds no frames")
    weights = counts / counts.sum()
    stages = stage_macs(cfg)
    mean_blocks = float(sum(w * stages.blocks_macs(int(k)) for k, w in zip(layers, weights, strict=True)))
    mean_gates = float((gates_read(policy, layers, cfg) * weights).sum())
    return stages.embed + mean_blocks + stages.head * mean_head_calls + stages.gate * mean_gates

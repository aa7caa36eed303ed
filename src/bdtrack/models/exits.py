"""DEEM: the dynamic early exit module (the paper's §3.3).

Before block ``b`` (0-based; layer i = b + 1 in the paper's numbering) for every ``b ≥ n_enf``, an exit
gate reads the first channel of every token output by the previous block (``t[:, :, 0]``, K values) and
gives e = sigmoid(Linear(K, 1)). The cumulative score q = Σ λ·e; when q ≥ 1 − ε the forward exits and
block ``b`` and all later blocks are skipped. The rule lives in :func:`exit_update` so every backend
(PyTorch, ONNX Runtime, OpenVINO) applies the same one.

For training the gates on what the deeper blocks buy (``train.exit_loss=oracle``): :func:`rule_depths`
(the rule over the scores of every gate), :func:`soft_depth` (its differentiable stand-in, for a budget
on the batch's mean depth) and :func:`oracle_targets` (per-sample exit targets from the IoU per depth).
"""

from __future__ import annotations

import torch
from torch import nn


class ExitGate(nn.Module):
    """e = sigmoid(l(b)), b = first channel of every token (B, K) → (B,)."""

    def __init__(self, num_tokens: int) -> None:
        super().__init__()
        self.fc = nn.Linear(num_tokens, 1)
        nn.init.trunc_normal_(self.fc.weight, std=0.02)
        nn.init.zeros_(self.fc.bias)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.fc(tokens[:, :, 0])).squeeze(1)


def exit_update(q, e, exit_lambda: float, threshold: float):
    """One step of the cumulative rule: returns (q + λ·e, q + λ·e ≥ threshold).

    Works on floats, numpy arrays and tensors alike.
    """
    q = q + exit_lambda * e
    return q, q >= threshold


def rule_depths(
    exit_scores: torch.Tensor, n_enf: int, depth: int, exit_lambda: float, threshold: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """The DEEM rule applied to the scores of every gate at once (a sample that ran all blocks).

    Args:
        exit_scores: (B, G) scores of the gates in front of blocks n_enf, …, n_enf + G − 1.

    Returns:
        (blocks run (B,) long, examined gates (B, G) bool): the depth the rule exits at and the gates it
        reads up to there, as :meth:`BDTrackNet.forward_tokens` would under ``dynamic``.
    """
    b, g = exit_scores.shape
    q = exit_scores.new_zeros(b)
    running = torch.ones(b, dtype=torch.bool, device=exit_scores.device)
    layer = torch.full((b,), depth, dtype=torch.long, device=exit_scores.device)
    examined = torch.zeros((b, g), dtype=torch.bool, device=exit_scores.device)
    for j in range(g):
        examined[:, j] = running
        q, leave = exit_update(q, exit_scores[:, j], exit_lambda, threshold)
        leave = leave & running
        layer = torch.where(leave, torch.full_like(layer, n_enf + j), layer)
        running = running & ~leave
    return layer, examined


def soft_depth(
    exit_scores: torch.Tensor, n_enf: int, exit_lambda: float, threshold: float, temperature: float = 0.05
) -> torch.Tensor:
    """A differentiable stand-in for the rule's depth: n_enf + Σ_j sigmoid((threshold − q_j) / T), (B,).

    q_j = λ·(e_0 + … + e_j) is the cumulative score at gate j; the rule still runs block n_enf + j exactly
    when q_j < threshold (q only grows), so as T → 0 this is the depth of :func:`rule_depths`.
    """
    q = exit_lambda * exit_scores.float().cumsum(dim=1)
    return n_enf + torch.sigmoid((threshold - q) / temperature).sum(dim=1)


def oracle_targets(
    ious: dict[int, torch.Tensor], gated_blocks: range | list[int], full_depth: int, delta: float
) -> torch.Tensor:
    """Per-sample exit targets of the gates, (B, G) float: is exiting in front of block b safe?

    The gate in front of block b (0-based; b blocks have run) gets 1 when the IoU of the head at depth b
    is within ``delta`` of the IoU at full depth: 1[IoU_b ≥ IoU_full − δ]. A gate whose depth has no
    head (a deep-supervision weight of 0) gets 0: the rule should not exit where nothing was trained.

    Args:
        ious: {depth: per-sample IoU (B,)} of the supervised depths; must hold ``full_depth``.
    """
    if full_depth not in ious:
        raise ValueError(f"oracle exit targets need the IoU at full depth {full_depth}; have depths {sorted(ious)}")
    ref = ious[full_depth].detach()
    zero = torch.zeros_like(ref)
    cols = [(ious[g].detach() >= ref - delta).float() if g in ious else zero for g in gated_blocks]
    return torch.stack(cols, dim=1) if cols else ref.new_zeros((ref.shape[0], 0))

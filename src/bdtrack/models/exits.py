"""DEEM: the dynamic early exit module (METHOD.md §2).

Before block ``b`` (0-based; layer i = b + 1 in the paper's numbering) for every ``b ≥ n_enf``, an exit
gate reads the first channel of every token output by the previous block (``t[:, :, 0]``, K values) and
gives e = sigmoid(Linear(K, 1)). The cumulative score q = Σ λ·e; when q ≥ 1 − ε the forward exits and
block ``b`` and all later blocks are skipped. The rule lives in :func:`exit_update` so every backend
(PyTorch, ONNX Runtime, OpenVINO) applies the same one.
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

"""PyTorch's bf16 check: a bool from PyTorch, and True (no skip, no warning) when PyTorch cannot tell."""

from __future__ import annotations

import pytest
import torch

from bdtrack.utils.env import torch_cpu_bf16


def test_torch_cpu_bf16_is_pytorchs_answer() -> None:
    assert torch_cpu_bf16() is bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


@pytest.mark.parametrize("error", [AttributeError, RuntimeError])
def test_torch_cpu_bf16_without_an_answer(monkeypatch, error) -> None:
    def no_answer() -> bool:
        raise error("no such operator")

    monkeypatch.setattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", no_answer)
    assert torch_cpu_bf16() is True

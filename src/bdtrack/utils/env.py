"""What a run was made with: package, Python, torch, devices. Written into run directories and reports."""

from __future__ import annotations

import os
import platform
import sys
from typing import Any


def environment_info() -> dict[str, Any]:
    import cv2
    import numpy as np
    import torch

    from bdtrack._version import __version__

    info: dict[str, Any] = {
        "bdtrack": __version__,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "cuda_available": torch.cuda.is_available(),
    }
    if torch.cuda.is_available():
        info["cuda"] = torch.version.cuda
        info["gpus"] = [torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count())]
    return info


# Why bf16 is slow in PyTorch where torch_cpu_bf16() is False; the warnings and the bench's skip reason say it.
TORCH_NO_BF16 = (
    "PyTorch has no fast bf16 kernels for this CPU (oneDNN needs AVX-512, AVX2-VNNI-2 or AMX) and emulates bf16, "
    "far slower than fp32"
)


def torch_cpu_bf16() -> bool:
    """Whether PyTorch has fast bf16 kernels on this CPU (oneDNN's, on AVX-512, AVX2-VNNI-2 or AMX).

    Without them bf16 matrix products take a reference path: one 2048³ matmul took 59 s against 0.10 s in
    fp32 on a 2-core AVX2 EPYC (docs/deployment.md). Asks PyTorch's own check (a private op); True when it
    cannot tell.
    """
    import torch

    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return True


def resolve_device(device: str | None) -> torch.device:  # noqa: F821
    """``auto`` → CUDA when available, else CPU; otherwise the named device."""
    import torch

    if device in (None, "", "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} was asked for but CUDA is not available")
    return dev

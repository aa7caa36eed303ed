"""What a run was made with: package, Python, torch, devices. Written into run directories and reports."""

from __future__ import annotations

import os
import platform
import re
import sys
from typing import Any


def environment_info() -> dict[str, Any]:
    import cv2
    import numpy as np
    import torch

    import bdtrack

    info: dict[str, Any] = {
        "bdtrack": bdtrack.__version__,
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


def cpu_flags(cpuinfo: str = "/proc/cpuinfo") -> set[str]:
    """The CPU's feature flags from ``cpuinfo`` (``flags`` on x86, ``Features`` on Arm); empty elsewhere."""
    try:
        with open(cpuinfo) as f:
            text = f.read()
    except OSError:
        return set()
    found = re.search(r"^(?:flags|Features)\s*:\s*(.+)$", text, re.M)
    return set(found.group(1).split()) if found else set()


def cpu_has_bf16_units(flags: set[str] | None = None) -> bool:
    """Whether the CPU multiplies bf16 in hardware: AVX512-BF16 or AMX-BF16 on x86, BF16 on Arm.

    Without them PyTorch emulates bf16 matrix products, hundreds of times slower than fp32 (docs/deployment.md),
    and OpenVINO runs a bf16 request as f32.
    """
    return bool((cpu_flags() if flags is None else flags) & {"avx512_bf16", "amx_bf16", "bf16"})


def resolve_device(device: str | None) -> torch.device:  # noqa: F821
    """``auto`` → CUDA when available, else CPU; otherwise the named device."""
    import torch

    if device in (None, "", "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} was asked for but CUDA is not available")
    return dev

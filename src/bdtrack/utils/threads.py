"""How many CPU threads a tracking process uses, and setting them in every library that runs the network.

PyTorch's OpenMP threads wait for each other at every operator: when another process holds one of the
cores, each wait lasts a scheduler slice. On a 2-core VM the bundled model's track() ran at 61 FPS with
two threads and 46 with one when idle, but at 8.0 against 31 beside one busy process, and at 2.4 against
20.5 under a load average of 10 (README "Track"). The default therefore leaves half of the cores to the
rest of the machine.
"""

from __future__ import annotations

import os

# Batch-1 tracking of a DeiT-tiny network gains little beyond this many threads, and every further one is
# one more thread that can be descheduled at an operator barrier.
MAX_DEFAULT_THREADS = 4


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity), else ``os.cpu_count()``."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def default_threads(workers: int = 1) -> int:
    """Threads per tracking process: half the usable cores shared among ``workers``, at most 4, at least 1."""
    return max(1, min(MAX_DEFAULT_THREADS, usable_cores() // 2 // max(1, workers)))


def resolve_threads(value: int | str, workers: int = 1) -> int:
    """``auto`` → :func:`default_threads`, ``all`` → :func:`usable_cores` shared among ``workers``, else the
    number itself (at least 1)."""
    if value == "auto":
        return default_threads(workers)
    if value == "all":
        return max(1, usable_cores() // max(1, workers))
    n = int(value)
    if n < 1:
        raise ValueError(f"threads {value!r} must be at least 1, 'auto' or 'all'")
    return n


def set_threads(threads: int) -> None:
    """Sets PyTorch's intra-op threads and OpenCV's threads of this process to ``threads``.

    ONNX Runtime and OpenVINO take theirs when a session is made (``Tracker.from_weights(threads=...)``).
    """
    import cv2
    import torch

    torch.set_num_threads(threads)
    cv2.setNumThreads(threads)

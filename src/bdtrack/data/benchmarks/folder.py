"""The generic layout for one's own clips, ``<root>/<seq>/groundtruth.txt`` plus the frames, as a benchmark.

The loader is the training adapter's (:mod:`bdtrack.data.datasets.folder`, one implementation for both
registries), in its evaluation mode: frame counts are reported by ``data check`` and the runner rather
than refused at load time. Frames are the images in ``<seq>/img/`` when that folder exists, else in
``<seq>/``, in natural order. ``groundtruth.txt`` holds one ``x,y,w,h`` per frame (commas, tabs or spaces;
NaN or ``0,0,0,0`` where the target is absent); ``groundtruth_rect.txt`` is accepted too. Optional:
``<seq>/absence.label`` (one 0/1 per frame, 1 = absent: scored as invalid frames) and
``<seq>/attributes.txt`` (``NAME 0|1`` lines, for per-attribute scores).
"""

from __future__ import annotations

from bdtrack.data.datasets import folder
from bdtrack.data.registry import DatasetSpec

SPECS = (
    DatasetSpec(
        "folder",
        folder.load_benchmark,
        "folder",
        ("",),
        None,
        "generic layout: <root>/<seq>/groundtruth.txt with frames in <seq>/ or <seq>/img/",
    ),
)

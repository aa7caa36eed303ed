"""Benchmark loaders, one module per dataset family, all registered in :data:`BENCHMARKS`.

Each entry is a :class:`~bdtrack.data.registry.DatasetSpec` whose ``load(root, split)`` returns
:class:`~bdtrack.data.sequence.Sequence` objects (frame paths, boxes with NaN/zero rows kept and counted,
attributes) and whose ``check`` compares a tree with the official sequence lengths or counts.
"""

from __future__ import annotations

from bdtrack.data.benchmarks import (
    dtb70,
    folder,
    got10k,
    lasot,
    otb,
    realclips,
    uav123,
    uavdt,
    uavtrack112,
    visdrone,
)
from bdtrack.data.registry import DatasetSpec

BENCHMARKS: dict[str, DatasetSpec] = {
    spec.name: spec
    for module in (uav123, uavdt, visdrone, dtb70, uavtrack112, otb, lasot, got10k, realclips, folder)
    for spec in module.SPECS
}

__all__ = ["BENCHMARKS"]

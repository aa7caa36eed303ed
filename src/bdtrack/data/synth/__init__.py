"""The synthetic UAV tracking benchmark: real photographs from installed packages, a virtual UAV camera over
a ground plane, motion blur that follows the motion, exact ground truth, UAV123 layout.

Entry points: :func:`generate_sequence` (one sequence in memory) and :func:`write_benchmark` (a split on
disk, resumable, ``bdtrack data synth`` on the command line). See docs/synthetic.md.
"""

from bdtrack.data.synth.attributes import ATTRIBUTES, UAV123_ATTRIBUTES, AttributeThresholds, compute_attributes
from bdtrack.data.synth.sources import SourceError, source_pool
from bdtrack.data.synth.writer import (
    DEFAULT_FRAMES,
    DEFAULT_SEEDS,
    DEFAULT_SIZE,
    GENERATOR_VERSION,
    BenchmarkReport,
    SynthError,
    SynthSequence,
    generate_sequence,
    write_benchmark,
)

__all__ = [
    "ATTRIBUTES",
    "DEFAULT_FRAMES",
    "DEFAULT_SEEDS",
    "DEFAULT_SIZE",
    "GENERATOR_VERSION",
    "UAV123_ATTRIBUTES",
    "AttributeThresholds",
    "BenchmarkReport",
    "SourceError",
    "SynthError",
    "SynthSequence",
    "compute_attributes",
    "generate_sequence",
    "source_pool",
    "write_benchmark",
]

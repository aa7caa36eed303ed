"""BDTrack: motion-blur robust Vision Transformers with dynamic early exit for real-time UAV tracking.

``from bdtrack import Tracker`` is the Python entry point (README "Track"); ``evaluate`` runs a tracker over
a benchmark as ``bdtrack eval`` does. The names load on first use, so that ``import bdtrack`` (and
``bdtrack --help``) does not import torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from bdtrack._version import __version__
from bdtrack.utils.lazy import lazy_exports

# name → module that defines it
_LAZY = {
    "Tracker": "bdtrack.tracking.tracker",
    "TrackResult": "bdtrack.tracking.tracker",
    "TrackConfig": "bdtrack.config",
    "TrackerSpec": "bdtrack.evaluation.runner",
    "evaluate": "bdtrack.evaluation.runner",
    "load_dataset": "bdtrack.data.catalog",
}

__all__ = ["TrackConfig", "TrackResult", "Tracker", "TrackerSpec", "__version__", "evaluate", "load_dataset"]

if TYPE_CHECKING:
    from bdtrack.config import TrackConfig
    from bdtrack.data.catalog import load_dataset
    from bdtrack.evaluation.runner import TrackerSpec, evaluate
    from bdtrack.tracking.tracker import Tracker, TrackResult


__getattr__, __dir__ = lazy_exports("bdtrack", _LAZY, globals())

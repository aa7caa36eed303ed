"""BDTrack: motion-blur robust Vision Transformers with dynamic early exit for real-time UAV tracking."""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]

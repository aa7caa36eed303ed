"""Deployment: the network as ONNX / OpenVINO graphs that a host loop drives with the early exit intact.

* :mod:`bdtrack.export.graphs`: the graphs as PyTorch modules (stem, gated blocks, head, per-depth
  graphs, a full-depth graph, the ``cv2.TrackerVit`` graph).
* :mod:`bdtrack.export.onnx` / :mod:`bdtrack.export.openvino`: writing them, with ``manifest.json``
  (:mod:`bdtrack.export.manifest`).
* :mod:`bdtrack.export.quantize`: int8 graphs for ONNX Runtime.

This package only writes graphs and imports nothing of :mod:`bdtrack.tracking`. The runtimes that run an
export are engines in :mod:`bdtrack.tracking.engines_export`; the speed benchmark behind ``bdtrack bench``
is :mod:`bdtrack.evaluation.speed`.
"""

from __future__ import annotations

import importlib
from types import ModuleType

INSTALL_HINT = "pip install 'bdtrack[export]'"


class MissingDependencyError(RuntimeError):
    """An optional package needed for export or an exported runtime is not installed.

    Attributes:
        module: The package's module name (``onnx``, ``onnxruntime``, ``openvino``).
    """

    def __init__(self, message: str, module: str = "") -> None:
        super().__init__(message)
        self.module = module


def require(module: str, what: str) -> ModuleType:
    """Imports ``module`` or raises :class:`MissingDependencyError` with the install command.

    Args:
        module: Module to import (``onnx``, ``onnxruntime``, ``openvino``).
        what: What needs it, for the message (``"the onnxruntime backend"``).
    """
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise MissingDependencyError(
            f"{what} needs the Python package {module!r}, which is not installed ({err}); "
            f"install the export extras: {INSTALL_HINT}",
            module,
        ) from None


__all__ = ["INSTALL_HINT", "MissingDependencyError", "require"]

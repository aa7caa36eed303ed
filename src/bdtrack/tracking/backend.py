"""Which runtime runs the network: a backend by name, or ``auto``, the fastest one installed.

``auto`` (the default of :class:`~bdtrack.tracking.Tracker` and the CLIs) runs OpenVINO on the CPU when it
is installed and the network exports, and PyTorch otherwise: on a CPU OpenVINO's fp32 is 1.9 to 2.3 times
PyTorch's for these networks (``bdtrack bench``; docs/deployment.md). It keeps PyTorch for what only
PyTorch runs: a CUDA device, fp16, and the exit policies that run the head at every depth; int8 runs in
OpenVINO when NNCF is installed, else in ONNX Runtime. Every choice
carries its reason, which the library logs and the CLIs print. The export goes to the cache
(:func:`~bdtrack.tracking.engines_export.cache_root`), keyed by the hash of the config and weights, so
later runs of the same network reuse it; the precision is chosen when the graphs are compiled.

``precision="auto"`` (the default of ``bdtrack track`` and ``bdtrack demo``) is the fastest precision this
CPU computes well: bf16 where it has bf16 units (AMX or AVX-512-bf16: OpenVINO bf16 runs the bundled model
at 2.6 times its fp32 on the AMX Xeon), int8 where it has none but has int8 dot products (VNNI, AMX-int8)
and a quantiser is installed (OpenVINO with NNCF, or ONNX Runtime), fp32 otherwise and on a GPU (on an AVX2
CPU without VNNI, OpenVINO int8 measured slower than its fp32: docs/deployment.md). Both agree with fp32
to about 0.90 box IoU on the bench clip (docs/deployment.md); ``bdtrack eval`` keeps fp32 unless told, so
that scores do not depend on the CPU.

The environment variable ``BDTRACK_BACKEND`` (``torch``, ``onnxruntime`` or ``openvino``) makes ``auto``
pick that backend instead, with the reason saying so: for a machine where a runtime misbehaves, and for
the test process of the training tests (OpenVINO loaded there beside PyTorch's training ends in a
segfault, Makefile).
"""

from __future__ import annotations

import importlib.util
import logging
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch

from bdtrack.config import DYNAMIC, ExitPolicy, parse_exit_policy
from bdtrack.export import INSTALL_HINT, MissingDependencyError
from bdtrack.tracking.engine import Engine, TorchEngine
from bdtrack.tracking.engines_export import build_export_engine

log = logging.getLogger(__name__)

# The names Tracker.from_net takes; ``auto`` first because it is the default.
BACKENDS = ("auto", "torch", "onnxruntime", "openvino")
# The precisions build_engine takes; ``auto`` resolves to one of the others (auto_precision).
PRECISIONS = ("auto", "fp32", "bf16", "fp16", "int8")


@dataclass(frozen=True)
class BackendChoice:
    """What runs the network and why.

    Attributes:
        backend: ``torch``, ``onnxruntime`` or ``openvino``.
        requested: What was asked for (``auto`` or one of the above).
        reason: Why ``backend`` runs it (for ``auto``), or ``"asked for"``.
        precision: The precision the network runs in (never ``auto``).
        precision_reason: Why, when ``auto`` was asked for; else empty.
    """

    backend: str
    requested: str
    reason: str
    precision: str = "fp32"
    precision_reason: str = ""

    def describe(self) -> str:
        """One line for the CLIs: ``backend openvino (auto: ...)``."""
        if self.requested == "auto":
            return f"backend {self.backend} (auto: {self.reason})"
        return f"backend {self.backend}"

    def describe_precision(self) -> str:
        """``precision bf16 (auto: ...)``, or ``precision fp32`` when it was asked for."""
        why = f" (auto: {self.precision_reason})" if self.precision_reason else ""
        return f"precision {self.precision}{why}"


def auto_precision(device: torch.device, backend: str = "auto") -> tuple[str, str]:
    """The precision ``auto`` stands for with ``backend`` on ``device``, and why."""
    if device.type != "cpu":
        return "fp32", f"the network runs on {device}"
    installed = {m: importlib.util.find_spec(m) is not None for m in ("openvino", "nncf", "onnxruntime")}
    if backend in ("auto", "openvino") and installed["openvino"]:
        from bdtrack.export.openvino import cpu_bf16

        bf16 = cpu_bf16()
    elif backend in ("auto", "torch"):
        from bdtrack.utils.env import torch_cpu_bf16

        bf16 = torch_cpu_bf16()
    else:
        bf16 = False  # ONNX Runtime's CPU provider has no bf16 kernels for these graphs
    if bf16:
        return "bf16", "this CPU has bf16 units (AMX or AVX-512-bf16)"
    from bdtrack.export.quantize import cpu_has_vnni

    if not cpu_has_vnni():
        # On a 2-core AVX2 EPYC without VNNI (docs/deployment.md) OpenVINO's int8 ran the full network 1.25-1.34x
        # slower than its fp32, and ONNX Runtime's (7-bit weights there) between 1.12x faster and 1.02x slower
        # than its own fp32, both slower than OpenVINO fp32.
        return "fp32", "this CPU has neither bf16 units nor int8 dot products (VNNI, AMX-int8): int8 is not faster"
    int8 = {
        "auto": (installed["openvino"] and installed["nncf"]) or installed["onnxruntime"],
        "openvino": installed["openvino"] and installed["nncf"],
        "onnxruntime": installed["onnxruntime"],
    }.get(backend, False)
    if int8:
        return "int8", "this CPU has int8 dot products but no bf16 units, and a quantiser is installed"
    if backend == "torch":
        return "fp32", "this CPU has no bf16 units, and PyTorch runs no int8 here"
    return "fp32", "this CPU has no bf16 units, and neither NNCF with OpenVINO nor ONNX Runtime is installed"


def _torch_only(device: torch.device, precision: str, exit_policy: ExitPolicy) -> str | None:
    """Why ``auto`` must stay with PyTorch before trying an export, or None."""
    if device.type != "cpu":
        return f"the network runs on {device}; the exported backends run on the CPU"
    if precision == "fp16":
        return "precision fp16 runs in PyTorch only"
    if exit_policy.head_per_depth:
        return f"exit policy {str(exit_policy)!r} runs the head at every depth, which only PyTorch offers"
    return None


def build_engine(
    net: Any,
    backend: str = "auto",
    device: str | torch.device = "cpu",
    precision: str = "fp32",
    exit_policy: ExitPolicy | str = DYNAMIC,
    export_dir: str | Path | None = None,
    threads: int | None = None,
) -> tuple[Engine, BackendChoice]:
    """The engine that runs ``net`` in ``backend`` at ``precision``, and what was chosen and why.

    Args:
        net: The network.
        backend: ``auto``, ``torch``, ``onnxruntime`` or ``openvino``. ``auto``: OpenVINO on the CPU when it
            is installed and ``net`` exports (the failure is logged as a warning), else PyTorch. ``int8``
            runs in the exported backends only: ``auto`` picks OpenVINO when NNCF (its quantiser) is
            installed too, else ONNX Runtime.
        device: Where PyTorch runs the network; the exported backends need the CPU.
        precision: ``fp32``, ``bf16``, ``fp16`` (PyTorch), ``int8`` (OpenVINO, ONNX Runtime), or ``auto``
            (:func:`auto_precision`; if the export it needs fails, PyTorch runs fp32).
        exit_policy: The exit policy (:class:`~bdtrack.config.ExitPolicy`, or its text).
        export_dir: Export folder of an exported backend (None: the cache).
        threads: Inference threads of an exported backend (None: its default).
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend {backend!r} is not one of {', '.join(BACKENDS)}")
    if precision not in PRECISIONS:
        raise ValueError(f"precision {precision!r} is not one of {', '.join(PRECISIONS)}")
    exit_policy = parse_exit_policy(exit_policy)
    device = torch.device(device)
    why = ""
    if precision == "auto":
        forced = os.environ.get("BDTRACK_BACKEND", "") if backend == "auto" else ""
        precision, why = auto_precision(device, forced if forced in BACKENDS[1:] else backend)
    engine, choice = _build(net, backend, device, precision, exit_policy, export_dir, threads, fallback=bool(why))
    ran = engine_precision(engine)
    if ran != precision:
        why = f"{why}; {precision} needs an export, which could not run: PyTorch runs {ran}"
    return engine, replace(choice, precision=ran, precision_reason=why)


def engine_precision(engine: Engine) -> str:
    """The precision an engine runs in (PyTorch's engine, or an exported engine's runtime, holds it)."""
    holder = engine.runtime if hasattr(engine, "runtime") else engine
    return str(holder.precision)


def _build(
    net: Any,
    backend: str,
    device: torch.device,
    precision: str,
    exit_policy: ExitPolicy,
    export_dir: str | Path | None,
    threads: int | None,
    fallback: bool,
) -> tuple[Engine, BackendChoice]:
    """build_engine's choice of backend; ``fallback``: PyTorch runs fp32 where the chosen precision is
    int8 and no export could run it (``precision="auto"``)."""
    if backend == "torch":
        return TorchEngine(net, device, exit_policy, precision), BackendChoice("torch", "torch", "asked for")
    if backend != "auto":
        if device.type != "cpu":
            raise ValueError(f"backend {backend!r} runs on the CPU; device {str(device)!r} was asked for")
        engine = build_export_engine(net, backend, precision, exit_policy, export_dir, threads=threads)
        return engine, BackendChoice(backend, backend, "asked for")

    forced = os.environ.get("BDTRACK_BACKEND", "")
    if forced:
        if forced not in BACKENDS[1:]:
            raise ValueError(f"BDTRACK_BACKEND={forced!r} (environment) is not one of {', '.join(BACKENDS[1:])}")
        why = f"BDTRACK_BACKEND={forced} in the environment"
        if forced == "torch":
            choice = BackendChoice("torch", "auto", why)
            return TorchEngine(net, device, exit_policy, precision), choice
        engine = build_export_engine(net, forced, precision, exit_policy, export_dir, threads=threads)
        return engine, BackendChoice(forced, "auto", why)
    reason = _torch_only(device, precision, exit_policy)
    if reason is None:
        target = _int8_backend() if precision == "int8" else "openvino"
        engine, reason = _try_export(net, target, precision, exit_policy, export_dir, threads)
        if engine is not None:
            choice = BackendChoice(target, "auto", reason)
            log.info("%s", choice.describe())
            return engine, choice
    choice = BackendChoice("torch", "auto", reason)
    log.info("%s", choice.describe())
    if fallback and precision == "int8":
        precision = "fp32"
    return TorchEngine(net, device, exit_policy, precision), choice


def _int8_backend() -> str:
    """OpenVINO when it and NNCF (its quantiser) are installed, else ONNX Runtime."""
    return "openvino" if all(importlib.util.find_spec(m) for m in ("openvino", "nncf")) else "onnxruntime"


def _try_export(
    net: Any, backend: str, precision: str, exit_policy: ExitPolicy, export_dir: str | Path | None, threads: int | None
) -> tuple[Engine | None, str]:
    """An engine of ``backend`` and why it was chosen, or None and why not."""
    started = time.time()
    try:
        engine = build_export_engine(net, backend, precision, exit_policy, export_dir, threads=threads)
        # Reading and compiling the first graph is where a runtime that cannot run the export fails.
        engine.runtime.compile(["template"])
    except MissingDependencyError as err:
        return None, f"the Python package {err.module!r} is not installed (for {backend}: {INSTALL_HINT})"
    except RuntimeError as err:  # the exporter's and the runtimes' errors (ExportError, a ValueError, is raised)
        log.warning("backend auto: %s cannot run this network, PyTorch runs it: %s", backend, err)
        return None, f"{backend} could not export or compile the network ({type(err).__name__}; see the warning)"
    why = (
        {
            "openvino": "OpenVINO and NNCF are installed: OpenVINO runs int8",
            "onnxruntime": "NNCF is not installed: ONNX Runtime runs int8",
        }[backend]
        if precision == "int8"
        else "OpenVINO is installed, the fastest CPU backend"
    )
    # A manifest older than this call: the export (or its int8 graphs) came from the cache.
    reused = (engine.manifest.root / "manifest.json").stat().st_mtime < started
    return engine, f"{why}; {'export reused from' if reused else 'exported the network to'} {engine.manifest.root}"

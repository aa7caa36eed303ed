"""The staged export as OpenVINO IR (``.xml`` + ``.bin``), and the OpenVINO compile settings we use.

The IR is converted from the ONNX graphs of :mod:`bdtrack.export.onnx` and keeps fp32 weights; bf16 is a
compile-time choice (``INFERENCE_PRECISION_HINT``), so one export serves both precisions. The
``cv2.TrackerVit`` file stays ONNX (it is for OpenCV).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from bdtrack.export import require
from bdtrack.export.manifest import Manifest
from bdtrack.export.onnx import OPSET, export_onnx
from bdtrack.models.bdtrack import BDTrackNet

log = logging.getLogger(__name__)

# Inference precision hint per precision; int8 graphs (FakeQuantize nodes, bdtrack.export.quantize) run their
# quantised operations in int8 and the rest in f32.
PRECISIONS = {"fp32": "f32", "bf16": "bf16", "int8": "f32"}


def compile_config(precision: str = "fp32", threads: int | None = None) -> dict[str, Any]:
    """OpenVINO CPU properties for batch-1 tracking: latency hint, one stream, ``threads`` threads.

    With fewer threads than the machine has cores, OpenVINO's CPU pinning is turned off. Pinned, every
    process that asks for one thread binds its inference thread to the same first core: two ``--threads 1``
    jobs side by side then share one core and each runs at half speed, while the other cores idle
    (measured on the 2-core EPYC 26/2, docs/results.md, session 15). A process alone runs as fast either
    way.

    Args:
        precision: ``fp32``, ``bf16`` (bf16 runs matmuls and convolutions on AMX/AVX512-bf16 where the
            CPU has them; OpenVINO falls back to fp32 where it has not: :func:`cpu_bf16`) or ``int8`` (for
            int8 graphs: f32 outside their quantised operations).
        threads: Inference threads; None: OpenVINO's default (all cores).
    """
    if precision not in PRECISIONS:
        raise ValueError(f"OpenVINO precision {precision!r} is not one of {', '.join(PRECISIONS)}")
    conf: dict[str, Any] = {
        "INFERENCE_PRECISION_HINT": PRECISIONS[precision],
        "PERFORMANCE_HINT": "LATENCY",
        "NUM_STREAMS": 1,
    }
    if threads:
        conf["INFERENCE_NUM_THREADS"] = int(threads)
        if int(threads) < (os.cpu_count() or 1):
            conf["ENABLE_CPU_PINNING"] = False
    return conf


def cpu_bf16(core: Any = None) -> bool:
    """Whether OpenVINO's CPU plugin computes in bf16 here (``BF16`` among its optimisation capabilities).

    Where it does not (x86 CPUs without AVX-512 or AMX, and Arm) it compiles a bf16 request as f32.
    """
    ov = require("openvino", "OpenVINO")
    return "BF16" in (core or ov.Core()).get_property("CPU", "OPTIMIZATION_CAPABILITIES")


def export_openvino(net: BDTrackNet, out_dir: str | Path, opset: int = OPSET) -> Manifest:
    """Writes every graph as ``<name>.xml``/``.bin`` (and ``trackervit.onnx``) plus ``manifest.json``."""
    require("openvino", "OpenVINO export")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".onnx-", dir=out) as tmp:
        return onnx_to_openvino(export_onnx(net, tmp, opset), out)


def onnx_to_openvino(onnx_manifest: Manifest, out_dir: str | Path) -> Manifest:
    """Converts an ONNX export (see :func:`bdtrack.export.onnx.export_onnx`) to OpenVINO IR in ``out_dir``."""
    ov = require("openvino", "OpenVINO export")
    if onnx_manifest.runtime_format != "onnx":
        raise ValueError(f"export {onnx_manifest.root} is {onnx_manifest.runtime_format}, not onnx")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    core = ov.Core()
    graphs = {}
    for name, spec in onnx_manifest.graphs.items():
        src = onnx_manifest.path(name)
        if name == "trackervit":
            shutil.copyfile(src, out / spec.file)
            graphs[name] = spec
            continue
        model = core.read_model(str(src))  # the ONNX frontend; several times faster than convert_model
        xml = out / f"{name}.xml"
        part = out / f".{name}.part.xml"
        ov.save_model(model, str(part), compress_to_fp16=False)
        # The .xml finds its weights by name: move the .bin first, then the .xml.
        os.replace(part.with_suffix(".bin"), xml.with_suffix(".bin"))
        os.replace(part, xml)
        graphs[name] = dataclasses.replace(spec, file=xml.name)
        log.info("converted %s", xml)
    manifest = dataclasses.replace(onnx_manifest, runtime_format="openvino", graphs=graphs, data_files=(), root=out)
    manifest.write(out)
    return manifest

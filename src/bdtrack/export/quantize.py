"""int8 graphs: static post-training quantisation of the staged ONNX export, for ONNX Runtime or OpenVINO.

For CPUs without bf16 units. **OpenVINO** (:func:`quantize_openvino`): NNCF's ``nncf.quantize`` (transformer
preset: SmoothQuant, fast bias correction) rewrites the graphs the engine runs into OpenVINO IR with
FakeQuantize nodes on the Transformer blocks' linear layers and matrix products; the patch embedding (the
EfficientNet-Lite stem of the hybrid models, the patch convolution of DeiT), the head and the exit gates stay
float. Measured on the bundled hybrid model (``docs/deployment.md``): with the stem quantised the score maps
differ from fp32 by 0.039 on average at their worst cell and the peak moves on 21 % of crops (stem float:
0.004, never); with the head quantised the size maps lose precision (synthetic test subset: AUC −3.0, P@20
unchanged; head float: +0.1).

**ONNX Runtime** (:func:`quantize_export`): ``onnxruntime.quantization.quantize_static`` rewrites each graph the ONNX
Runtime engine runs (``template``, ``stem``, ``block_b``, ``head``, ``depth_k``) in QDQ form: per-channel
int8 weights and uint8 activations for the matrix products and convolutions (``MatMul``, ``Gemm``,
``Conv``) of the Transformer blocks, whose ranges come from calibration crops; everything else stays float,
the patch embedding and the head too, for the reasons above, and candidate elimination's scores, which
choose the tokens dropped (``FLOAT_PARTS``). The exit gates stay float
too (``keep_gates_float``): each is one small linear layer whose score the exit rule compares with a
threshold, so its error would move exits for no speed. On CPUs without VNNI (AVX2 only) the weights use 7
bits (``reduce_range``): their u8×s8 products saturate in 16 bits otherwise.

The calibration crops (:class:`CalibrationCrops`) are cut as the tracker cuts them, by
:mod:`bdtrack.tracking.int8_calibration` (this module writes graphs and imports nothing of the tracker): the
default set is generated from the synthetic *train* split, so no data is needed, and
:func:`~bdtrack.tracking.int8_calibration.calibration_crops` takes any sequences. The int8 graphs go into a
subfolder of the fp32 export named by the calibration set and settings, with a manifest of their own, so a
cache folder is reused across runs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bdtrack.export import require
from bdtrack.export.manifest import ExportError, Manifest, read_manifest
from bdtrack.utils.io import atomic_path

log = logging.getLogger(__name__)

# The operators quantised (the matrix products and convolutions: nearly all of the time).
QUANTIZED_OPS = ("MatMul", "Gemm", "Conv")
# Modules left float in both runtimes: the patch embedding (the CNN stem of the hybrid models), the head and
# candidate elimination's scores (bdtrack.models.vit.QueryWeights), which choose the tokens dropped.
FLOAT_PARTS = ("patch_embed", "box_head", "ce_scores")


@dataclass(frozen=True)
class CalibrationCrops:
    """Crops to calibrate with: one template per sequence, and its search crops.

    Attributes:
        templates: uint8 RGB template crops, one per sequence.
        searches: Per sequence, uint8 RGB search crops.
        source: What they were cut from (part of the int8 folder's key).
    """

    templates: tuple[np.ndarray, ...]
    searches: tuple[tuple[np.ndarray, ...], ...]
    source: str

    def digest(self) -> str:
        h = hashlib.sha256(self.source.encode())
        for z, xs in zip(self.templates, self.searches, strict=True):
            h.update(z.tobytes())
            for x in xs:
                h.update(x.tobytes())
        return h.hexdigest()


@dataclass(frozen=True)
class DeferredCrops:
    """Calibration crops made only when the int8 graphs are not there yet; their name is the int8 key.

    Attributes:
        source: The set's name (the same for every call that would make the same crops).
        make: Makes the crops.
    """

    source: str
    make: Callable[[], CalibrationCrops]


def cpu_has_vnni() -> bool:
    """Whether the CPU has int8 dot-product instructions (AVX-512 VNNI, AVX-VNNI or AMX-int8)."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line for line in f if line.startswith("flags")), "").split()
    except OSError:
        return False
    return bool({"avx512_vnni", "avx_vnni", "amx_int8"} & set(flags))


# ---------------------------------------------------------------------- calibration inputs per graph
class _Reader:
    """An ``onnxruntime.quantization.CalibrationDataReader`` over a list of feeds."""

    def __init__(self, feeds: list[dict[str, np.ndarray]]) -> None:
        self._feeds = iter(feeds)

    def get_next(self) -> dict[str, np.ndarray] | None:
        return next(self._feeds, None)


def graph_feeds(manifest: Manifest, crops: CalibrationCrops) -> dict[str, list[dict[str, np.ndarray]]]:
    """The inputs of every graph to quantise, computed with the fp32 graphs of ``manifest``."""
    ort = require("onnxruntime", "int8 quantisation")
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1

    def session(name: str) -> Any:
        return ort.InferenceSession(str(manifest.path(name)), options, providers=["CPUExecutionProvider"])

    template, stem = session("template"), session("stem")
    blocks = {b: session(f"block_{b}") for b in range(manifest.n_enf, manifest.depth)}
    depths = [int(n.split("_")[1]) for n in manifest.graphs if n.startswith("depth_")]
    feeds: dict[str, list[dict[str, np.ndarray]]] = {"template": [], "stem": [], "head": []}
    feeds.update({f"block_{b}": [] for b in blocks})
    feeds.update({f"depth_{k}": [] for k in depths})
    for z, xs in zip(crops.templates, crops.searches, strict=True):
        feeds["template"].append({"template": z[None]})
        (tokens_z,) = template.run(["template_tokens"], {"template": z[None]})
        for x in xs:
            frame = {"template_tokens": tokens_z, "search": x[None]}
            feeds["stem"].append(frame)
            for k in depths:
                feeds[f"depth_{k}"].append(frame)
            # Under candidate elimination the tokens travel with the indices of the running ones (keep).
            names = ["tokens", "keep"] if "keep" in manifest.graphs["stem"].outputs else ["tokens"]
            state = _state(names, stem.run(names, frame))
            feeds["head"].append({"tokens": state["tokens"]})
            for b, sess in blocks.items():
                feeds[f"block_{b}"].append(state)
                state = _state(names, sess.run([f"{n}_out" for n in names], state))
                feeds["head"].append({"tokens": state["tokens"]})
    return feeds


def _state(names: list[str], arrays: list[np.ndarray]) -> dict[str, np.ndarray]:
    """Tokens (and ``keep``) as the next graph's feeds. ONNX Runtime returns int64 as numpy's ``longlong``,
    which OpenVINO's Python API (NNCF's calibration) refuses: made plain int64 here."""
    return {n: a.astype(np.int64) if a.dtype.kind == "i" else a for n, a in zip(names, arrays, strict=True)}


# ---------------------------------------------------------------------- the int8 export
def int8_key(calibration: str, keep_gates_float: bool, reduce_range: bool) -> str:
    """The ONNX Runtime int8 folder's key: the calibration set (its name for the default set, else its
    pixels' hash) and the settings."""
    settings = {
        "ops": QUANTIZED_OPS,
        "float": FLOAT_PARTS,
        "gates_float": keep_gates_float,
        "reduce_range": reduce_range,
        "v": 2,
    }
    return _key(calibration, settings)


def _key(calibration: str, settings: dict[str, Any]) -> str:
    h = hashlib.sha256((calibration + json.dumps(settings, sort_keys=True)).encode())
    return h.hexdigest()[:16]


def _calibration_name(crops: CalibrationCrops | DeferredCrops) -> str:
    return crops.source if isinstance(crops, DeferredCrops) else crops.digest()


def quantize_export(
    manifest: Manifest,
    crops: CalibrationCrops | DeferredCrops,
    out_dir: str | Path | None = None,
    keep_gates_float: bool = True,
    reduce_range: bool | None = None,
) -> Manifest:
    """Writes the int8 graphs of an ONNX export (reused when ``out_dir`` already holds them).

    Args:
        manifest: An fp32 ONNX export (:func:`bdtrack.export.onnx.export_onnx`).
        crops: The calibration crops, or crops to make only when the int8 folder is not there yet (the
            synthetic set of :func:`bdtrack.tracking.int8_calibration.default_calibration`).
        out_dir: Target folder; None: ``<export>/int8-<key>`` (key: calibration set and settings).
        keep_gates_float: Leave the exit gates' layers unquantised.
        reduce_range: 7-bit weights; None: when the CPU has no VNNI (:func:`cpu_has_vnni`).

    Returns:
        The int8 export's manifest (``quantization`` says how it was made).
    """
    if manifest.runtime_format != "onnx" or manifest.quantization:
        raise ExportError(f"export {manifest.root} is not an fp32 ONNX export; int8 quantises one")
    reduce_range = not cpu_has_vnni() if reduce_range is None else reduce_range
    key = int8_key(_calibration_name(crops), keep_gates_float, reduce_range)
    assert manifest.root is not None
    out = Path(out_dir) if out_dir is not None else manifest.root / f"int8-{key}"
    cached = _cached_int8(out, key, manifest)
    if cached is not None:
        return cached
    if isinstance(crops, DeferredCrops):
        crops = crops.make()
    quant = require("onnxruntime.quantization", "int8 quantisation")
    onnx = require("onnx", "int8 quantisation")
    out.mkdir(parents=True, exist_ok=True)
    names = [n for n in manifest.graphs if n not in ("full", "trackervit")]  # the ONNX Runtime engine's graphs
    log.info("int8: calibrating %d graphs on %s", len(names), crops.source)
    feeds = graph_feeds(manifest, crops)
    quiet = _DropAdvice()
    logging.getLogger().addFilter(quiet)
    try:
        graphs = _quantize_graphs(quant, onnx, manifest, names, feeds, out, keep_gates_float, reduce_range)
    finally:
        logging.getLogger().removeFilter(quiet)
    int8 = dataclasses.replace(
        manifest,
        graphs=graphs,
        data_files=(),
        root=out,
        quantization={
            "key": key,
            "method": "onnxruntime.quantization.quantize_static, QDQ, MinMax calibration",
            "ops": list(QUANTIZED_OPS),
            "weights": "int8 per channel" + (" (7-bit range)" if reduce_range else ""),
            "activations": "uint8 per tensor",
            "float": list(FLOAT_PARTS),
            "exit_gates": "float" if keep_gates_float else "int8",
            "calibration": crops.source,
            "calibration_crops": sum(len(xs) for xs in crops.searches),
        },
    )
    int8.write(out)
    return int8


def _cached_int8(out: Path, key: str, manifest: Manifest) -> Manifest | None:
    """The int8 export in ``out`` when it was made with ``key`` from the same weights, else None."""
    if not (out / "manifest.json").is_file():
        return None
    cached = read_manifest(out)
    if (cached.quantization or {}).get("key") == key and cached.weights_sha256 == manifest.weights_sha256:
        return cached
    return None


class _DropAdvice(logging.Filter):
    """Drops onnxruntime.quantization's advice to pre-process, logged on the root logger once per graph."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "pre-processing before quantization" not in record.getMessage()


def _quantize_graphs(
    quant: Any,
    onnx: Any,
    manifest: Manifest,
    names: list[str],
    feeds: dict[str, list[dict[str, np.ndarray]]],
    out: Path,
    keep_gates_float: bool,
    reduce_range: bool,
) -> dict[str, Any]:
    graphs = {}
    for name in names:
        src = manifest.path(name)
        model = onnx.load(str(src), load_external_data=False)
        parts = (*FLOAT_PARTS, "exit_gates") if keep_gates_float else FLOAT_PARTS
        exclude = [n.name for n in model.graph.node if any(part in n.name for part in parts)]
        file = f"{name}.onnx"
        with atomic_path(out / file) as tmp:
            quant.quantize_static(
                str(src),
                str(tmp),
                _Reader(feeds[name]),
                quant_format=quant.QuantFormat.QDQ,
                op_types_to_quantize=list(QUANTIZED_OPS),
                per_channel=True,
                reduce_range=reduce_range,
                activation_type=quant.QuantType.QUInt8,
                weight_type=quant.QuantType.QInt8,
                nodes_to_exclude=exclude,
                calibrate_method=quant.CalibrationMethod.MinMax,
            )
        graphs[name] = dataclasses.replace(manifest.graphs[name], file=file)
        log.info("int8: quantised %s", out / file)
    return graphs


# ---------------------------------------------------------------------- OpenVINO (NNCF)
# Nodes NNCF leaves float: the patch embedding (the CNN stem of the hybrid models), the head and the exit gates.
OPENVINO_FLOAT_NODES = tuple(f".*{part}.*" for part in (*FLOAT_PARTS, "exit_gates"))
# Graphs with nothing worth quantising (the template graph is the patch embedding alone): kept float.
OPENVINO_FLOAT_GRAPHS = ("template",)


def quantize_openvino(
    manifest: Manifest,
    crops: CalibrationCrops | DeferredCrops,
    graphs: list[str] | None = None,
    out_dir: str | Path | None = None,
) -> Manifest:
    """Writes OpenVINO int8 IR of the graphs of an fp32 ONNX export, with NNCF; reused across runs.

    Args:
        manifest: An fp32 ONNX export (:func:`bdtrack.export.onnx.export_onnx`).
        crops: The calibration crops, or crops to make only when graphs are missing.
        graphs: The graphs to have (default: every graph the exported engine can run); a folder that
            already holds some of them gets only the missing ones.
        out_dir: Target folder; None: ``<export>/int8-openvino-<key>`` (key: calibration set and settings).

    Returns:
        The int8 export's manifest (``quantization`` says how it was made).
    """
    if manifest.runtime_format != "onnx" or manifest.quantization:
        raise ExportError(f"export {manifest.root} is not an fp32 ONNX export; int8 quantises one")
    settings = {"method": "nncf", "preset": "transformer", "float": OPENVINO_FLOAT_NODES, "v": 1}
    key = _key(_calibration_name(crops), settings)
    assert manifest.root is not None
    out = Path(out_dir) if out_dir is not None else manifest.root / f"int8-openvino-{key}"
    wanted = [n for n in (graphs or manifest.graphs) if n not in ("full", "trackervit")]
    cached = _cached_int8(out, key, manifest)
    if cached is not None and all(n in cached.graphs for n in wanted):
        return cached
    have: dict[str, Any] = dict(cached.graphs) if cached is not None else {}
    if isinstance(crops, DeferredCrops):
        crops = crops.make()
    missing = [n for n in wanted if n not in have]
    log.info("int8 (OpenVINO): calibrating %d graphs on %s", len(missing), crops.source)
    feeds = graph_feeds(manifest, crops)
    out.mkdir(parents=True, exist_ok=True)
    for name in missing:
        have[name] = _quantize_openvino_graph(manifest, name, feeds[name], out)
    int8 = dataclasses.replace(
        manifest,
        runtime_format="openvino",
        graphs=have,
        data_files=(),
        root=out,
        quantization={
            "key": key,
            "method": "nncf.quantize, transformer preset (SmoothQuant, fast bias correction)",
            "quantized": "the Transformer blocks' linear layers and matrix products",
            "weights": "int8 per channel",
            "activations": "int8 per tensor",
            "float": list(OPENVINO_FLOAT_NODES),
            "float_graphs": [n for n in have if n in OPENVINO_FLOAT_GRAPHS],
            "exit_gates": "float",
            "calibration": crops.source,
            "calibration_crops": sum(len(xs) for xs in crops.searches),
        },
    )
    int8.write(out)
    return int8


def _quantize_openvino_graph(manifest: Manifest, name: str, feeds: list[dict[str, np.ndarray]], out: Path) -> Any:
    """One graph as int8 IR (``<name>.xml``/``.bin``, float weights where it stays float)."""
    ov = require("openvino", "int8 quantisation for OpenVINO")
    model = ov.Core().read_model(str(manifest.path(name)))
    if name not in OPENVINO_FLOAT_GRAPHS:
        nncf = require("nncf", "int8 quantisation for OpenVINO")
        # NNCF logs every node it leaves float at INFO: hundreds of lines for the CNN stem.
        nncf_log = logging.getLogger("nncf")
        level = nncf_log.level
        nncf_log.setLevel(logging.WARNING)
        try:
            model = nncf.quantize(
                model,
                nncf.Dataset(feeds),
                model_type=nncf.ModelType.TRANSFORMER,
                subset_size=len(feeds),
                ignored_scope=nncf.IgnoredScope(patterns=list(OPENVINO_FLOAT_NODES), validate=False),
            )
        finally:
            nncf_log.setLevel(level)
    file = f"{name}.xml"
    # Written in a temporary folder, then moved in (.bin first); the manifest, written last, lists it.
    with tempfile.TemporaryDirectory(prefix=f".{name}-", dir=out) as tmp:
        ov.save_model(model, str(Path(tmp) / file), compress_to_fp16=False)
        os.replace(Path(tmp) / f"{name}.bin", out / f"{name}.bin")
        os.replace(Path(tmp) / file, out / file)
    log.info("int8 (OpenVINO): quantised %s", out / file)
    return dataclasses.replace(manifest.graphs[name], file=file)

"""Writing the staged ONNX export: every graph of :mod:`bdtrack.export.graphs` plus ``manifest.json``.

Graphs are traced with the TorchScript-based exporter (``dynamo=False``, opset 17): its files run in
ONNX Runtime, OpenVINO and OpenCV's DNN module, while the dynamo exporter's files crash OpenCV 5's DNN
engine (a segfault, seen with OpenCV 5.1). Batch size and crop sizes are fixed.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import logging
import warnings
from collections.abc import Iterator
from pathlib import Path

import torch
from torch import nn

from bdtrack.config import to_dict
from bdtrack.export import require
from bdtrack.export.graphs import (
    MAP_OUTPUTS,
    TRACKERVIT_SEARCH,
    TRACKERVIT_TEMPLATE,
    BlockGraph,
    DepthGraph,
    FullGraph,
    HeadGraph,
    StemGraph,
    TemplateGraph,
    TrackerVitGraph,
    trackervit_scales,
)
from bdtrack.export.manifest import (
    GraphSpec,
    Manifest,
    TensorSpec,
    exit_rule,
    preprocessing,
    weights_sha256,
)
from bdtrack.models.bdtrack import BDTrackNet
from bdtrack.utils.io import atomic_path

log = logging.getLogger(__name__)

OPSET = 17
TRACKERVIT_FILE = "trackervit.onnx"
WEIGHTS_FILE = "weights.bin"


def _spec(t: torch.Tensor) -> TensorSpec:
    return TensorSpec(tuple(t.shape), str(t.dtype).replace("torch.", ""))


@contextlib.contextmanager
def _cpu_eval(net: BDTrackNet) -> Iterator[BDTrackNet]:
    """The network in eval mode on the CPU, traced with one thread; the caller's module and thread count
    are left as they were. (Tracing runs each op once: threads only add synchronisation, which costs
    milliseconds per op on a loaded machine.)"""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    was_training = net.training
    on_cpu = next(net.parameters()).device.type == "cpu"
    try:
        if on_cpu:
            net.eval()
            yield net
        else:
            yield copy.deepcopy(net).cpu().eval()
    finally:
        torch.set_num_threads(threads)
        if on_cpu:
            net.train(was_training)


def graph_plan(
    net: BDTrackNet,
) -> list[tuple[str, nn.Module, tuple[torch.Tensor, ...], list[str], list[str], tuple | None]]:
    """(name, module, example inputs, input names, output names, blocks run) of every graph to write."""
    cfg = net.cfg
    gated = list(net.gated_blocks)
    template = torch.randint(0, 256, (1, cfg.template_size, cfg.template_size, 3), dtype=torch.uint8)
    search = torch.randint(0, 256, (1, cfg.search_size, cfg.search_size, 3), dtype=torch.uint8)
    with torch.no_grad():
        z_tokens = TemplateGraph(net)(template)
        tokens = torch.randn(1, cfg.num_tokens, cfg.embed_dim)
    gate_out = ["exit_score"] if gated else []
    keep_out = ["keep"] if net.eliminates else []
    plan = [
        ("template", TemplateGraph(net), (template,), ["template"], ["template_tokens"], None),
        (
            "stem",
            StemGraph(net),
            (z_tokens, search),
            ["template_tokens", "search"],
            ["tokens", *keep_out, *gate_out] if cfg.n_enf in gated else ["tokens", *keep_out],
            (0, cfg.n_enf),
        ),
    ]
    for b in range(cfg.n_enf, cfg.depth):
        outs = ["tokens_out"] + (["keep_out"] if net.eliminates else []) + (["exit_score"] if b + 1 in gated else [])
        if net.eliminates:  # the running search tokens of this depth: any ascending indices of its width
            keep = torch.arange(cfg.search_tokens_after(b)).unsqueeze(0)
            plan.append((f"block_{b}", BlockGraph(net, b), (tokens, keep), ["tokens", "keep"], outs, (b, b + 1)))
        else:
            plan.append((f"block_{b}", BlockGraph(net, b), (tokens,), ["tokens"], outs, (b, b + 1)))
    plan.append(("head", HeadGraph(net), (tokens,), ["tokens"], list(MAP_OUTPUTS), None))
    for k in range(cfg.n_enf, cfg.depth + 1) if gated else [cfg.depth]:
        g = DepthGraph(net, k)
        plan.append((f"depth_{k}", g, (z_tokens, search), ["template_tokens", "search"], g.output_names(), (0, k)))
    plan.append(("full", FullGraph(net), (template, search), ["template", "search"], list(MAP_OUTPUTS), (0, cfg.depth)))
    if trackervit_scales(cfg) is None:
        log.warning(
            "no %s: cv2.TrackerVit feeds 128/256 px blobs and reads 16x16 maps, which model %r's %d/%d px and "
            "%dx%d maps do not divide (the other graphs are written)",
            TRACKERVIT_FILE,
            cfg.name,
            cfg.template_size,
            cfg.search_size,
            cfg.feat_size,
            cfg.feat_size,
        )
    else:
        blob_z = torch.randn(1, 3, TRACKERVIT_TEMPLATE, TRACKERVIT_TEMPLATE)
        blob_x = torch.randn(1, 3, TRACKERVIT_SEARCH, TRACKERVIT_SEARCH)
        plan.append(
            (
                "trackervit",
                TrackerVitGraph(net),
                (blob_z, blob_x),
                ["template", "search"],
                ["output1", "output2", "output3"],
                (0, cfg.depth),
            )
        )
    return plan


_NOTES = {
    "template": "once per track: template crop -> template tokens",
    "stem": "patch embedding and the first n_enf blocks, with the exit score of the first gate "
    "(and keep, the running search tokens, under candidate elimination)",
    "head": "final norm and the center head",
    "full": "full depth, no host loop: template and search crops -> maps",
    "trackervit": "full depth in cv2.TrackerVit's interface (OpenCV blobs, BGR)",
}


def export_graph(
    module: nn.Module,
    args: tuple[torch.Tensor, ...],
    path: Path,
    input_names: list[str],
    output_names: list[str],
    opset: int = OPSET,
) -> None:
    """Traces one graph to ``path`` (atomically) with the TorchScript-based exporter."""
    with atomic_path(path) as tmp, torch.no_grad(), warnings.catch_warnings():
        # The exporter warns that dynamo=False is deprecated; it is the one OpenCV can run.
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module,
            args,
            str(tmp),
            dynamo=False,
            opset_version=opset,
            input_names=input_names,
            output_names=output_names,
            do_constant_folding=True,
        )


def export_onnx(net: BDTrackNet, out_dir: str | Path, opset: int = OPSET) -> Manifest:
    """Writes every graph as ``<name>.onnx`` and ``manifest.json`` into ``out_dir``.

    Args:
        net: The network (any device; exported from a CPU copy).
        out_dir: Target folder (created).
        opset: ONNX opset.

    Returns:
        The manifest (also written to ``out_dir/manifest.json``, last).
    """
    require("onnx", "ONNX export")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with _cpu_eval(net) as cpu_net:
        graphs: dict[str, GraphSpec] = {}
        for name, module, args, in_names, out_names, blocks in graph_plan(cpu_net):
            module.eval()
            with torch.no_grad():
                result = module(*args)
            result = result if isinstance(result, tuple) else (result,)
            if len(result) != len(out_names):
                raise AssertionError(f"graph {name}: {len(result)} outputs but {len(out_names)} names")
            file = TRACKERVIT_FILE if name == "trackervit" else f"{name}.onnx"
            export_graph(module, args, out / file, in_names, out_names, opset)
            note = _NOTES.get(
                name,
                f"block {name.split('_')[1]} with the next gate's exit score"
                if name.startswith("block_")
                else "stem, blocks and head to this depth, with every exit score and the tokens at every gated depth",
            )
            graphs[name] = GraphSpec(
                file,
                {n: _spec(a) for n, a in zip(in_names, args, strict=True)},
                {n: _spec(r) for n, r in zip(out_names, result, strict=True)},
                blocks,
                note,
            )
            log.info("exported %s", out / file)
        data = share_weights(out, [spec.file for name, spec in graphs.items() if name != "trackervit"])
        manifest = Manifest(
            runtime_format="onnx",
            model=to_dict(cpu_net.cfg),
            weights_sha256=weights_sha256(cpu_net),
            exit_rule=exit_rule(cpu_net),
            preprocessing=preprocessing(cpu_net),
            graphs=graphs,
            data_files=(data,),
            root=out,
        )
    manifest.write(out)
    return manifest


def share_weights(folder: Path, files: list[str], data_file: str = WEIGHTS_FILE, min_bytes: int = 1024) -> str:
    """Moves the weights of ``files`` into one external-data file that every graph reads from.

    The graphs repeat most weights (each ``depth_k`` holds the stem's, the full graph all of them); stored
    once, an export takes about the size of one full network instead of eight. Tensors are matched by
    content (the exporter names folded constants differently in every graph) and aligned to 4 KiB.
    ``trackervit.onnx`` keeps its weights inside: OpenCV reads it alone.

    Returns:
        The data file's name (in ``folder``).
    """
    onnx = require("onnx", "ONNX export")
    from onnx import external_data_helper, numpy_helper

    models = {f: onnx.load(str(folder / f)) for f in files}
    offsets: dict[bytes, tuple[int, int]] = {}
    with atomic_path(folder / data_file) as tmp, open(tmp, "wb") as blob:
        for model in models.values():
            for tensor in model.graph.initializer:
                raw = numpy_helper.to_array(tensor).tobytes()
                if len(raw) < min_bytes:
                    continue
                key = hashlib.sha256(raw + str((tensor.data_type, tuple(tensor.dims))).encode()).digest()
                if key not in offsets:
                    pad = -blob.tell() % 4096
                    blob.write(b"\0" * pad)
                    offsets[key] = (blob.tell(), len(raw))
                    blob.write(raw)
                offset, length = offsets[key]
                for field in ("float_data", "int32_data", "int64_data", "double_data"):
                    tensor.ClearField(field)
                tensor.raw_data = raw  # the helper insists on raw_data before it points elsewhere
                external_data_helper.set_external_data(tensor, data_file, offset, length)
                tensor.ClearField("raw_data")
                tensor.data_location = onnx.TensorProto.EXTERNAL
    for f, model in models.items():
        with atomic_path(folder / f) as tmp:
            onnx.save(model, str(tmp))
    return data_file


def export_trackervit(net: BDTrackNet, path: str | Path, opset: int = OPSET) -> Path:
    """Only the ``cv2.TrackerVit`` ONNX file, at ``path``."""
    with _cpu_eval(net) as cpu_net:  # TrackerVitGraph raises, saying why, for sizes cv2.TrackerVit cannot take
        blob_z = torch.randn(1, 3, TRACKERVIT_TEMPLATE, TRACKERVIT_TEMPLATE)
        blob_x = torch.randn(1, 3, TRACKERVIT_SEARCH, TRACKERVIT_SEARCH)
        export_graph(
            TrackerVitGraph(cpu_net).eval(),
            (blob_z, blob_x),
            Path(path),
            ["template", "search"],
            ["output1", "output2", "output3"],
            opset,
        )
    return Path(path)

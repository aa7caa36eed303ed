"""Where the time of one OpenVINO request goes: per-operation totals from the CPU plugin's perf counters.

Exports the network (random ``bdtrack_deit_tiny`` weights unless ``--weights``) to the export cache that
``Tracker(..., backend="openvino")`` uses, or reuses the export there, compiles one graph of the
staged export (``full`` by default, or ``depth_k``) with the settings the tracker uses plus
``PERF_COUNT``, runs it on fixed crops and prints, per executed operation kind, the ms per request and
its share of the counted total. Operations are grouped by what they compute: the attention core (the
fused MatMul-Softmax-MatMul subgraph, or its parts when fusion is off), the linear layers, the head's
convolutions, LayerNorm (MVN) and the rest. ``--no-snippets`` compiles with ``SNIPPETS_MODE=DISABLE``
so that the attention core shows as separate MatMul and Softmax nodes.

``--precision int8`` profiles the int8 IR of the tracker's int8 path (the blocks quantised by NNCF, the
stem and head float: :func:`bdtrack.export.quantize.quantize_openvino`, default calibration set, made on
first use); it has no ``full`` graph, so the default graph there is the deepest ``depth_k``.

Usage: ``python benchmarks/openvino_profile.py [--precision bf16|fp32|int8] [--graph full] [--requests 200]
[--threads 2] [--no-snippets] [--weights FILE]``.
"""

from __future__ import annotations

import argparse
import collections
import statistics
import time

import numpy as np

from bdtrack.cli.export import load_net
from bdtrack.export import require
from bdtrack.export.openvino import compile_config
from bdtrack.tracking.engines_export import ensure_export


def group(node_type: str, layers: str) -> str:
    """A readable group for one executed node of the compiled model."""
    if node_type == "Subgraph" and "Softmax" in layers:
        return "attention core (fused MatMul-Softmax-MatMul)"
    if node_type == "MatMul" and "/attn/" in layers:
        return "attention core: MatMul"
    if node_type == "Softmax":
        return "attention core: Softmax"
    if node_type == "FullyConnected":
        return "linear layers (qkv, proj, fc1+GELU, fc2)"
    if node_type.startswith("FullyConnectedQuantized"):
        return "linear layers in int8"
    if node_type in ("Convolution", "GroupConvolution"):
        return "convolutions (patch embedding, head)"
    if node_type == "FakeQuantize":
        return "int8 (de)quantisation (FakeQuantize)"
    if node_type == "MVN":
        return "LayerNorm (MVN)"
    if node_type in ("Transpose", "Reshape", "Reorder", "Split", "Concat", "Slice", "Convert"):
        return "layout (transpose, reshape, reorder, convert)"
    return f"element-wise and other ({node_type})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--precision", default="bf16", choices=("fp32", "bf16", "int8"))
    ap.add_argument("--graph", help="graph of the export: full or depth_k (default: full; int8: the deepest depth_k)")
    ap.add_argument("--requests", type=int, default=200, help="timed requests (default: 200)")
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--threads", type=int, default=0, help="inference threads (default: all cores)")
    ap.add_argument("--no-snippets", action="store_true", help="compile with SNIPPETS_MODE=DISABLE")
    ap.add_argument("--weights", help="weights file (default: random bdtrack_deit_tiny weights)")
    args = ap.parse_args()
    if args.requests < 1 or args.warmup < 0:
        raise SystemExit(f"--requests {args.requests} must be >= 1 and --warmup {args.warmup} >= 0")
    ov = require("openvino", "this benchmark")

    net = load_net(args.weights, "bdtrack_deit_tiny").eval()
    cfg = net.cfg
    rng = np.random.default_rng(0)
    template = rng.integers(0, 256, (1, cfg.template_size, cfg.template_size, 3), dtype=np.uint8)
    search = rng.integers(0, 256, (1, cfg.search_size, cfg.search_size, 3), dtype=np.uint8)
    core = ov.Core()
    conf = compile_config(args.precision, args.threads or None)
    if args.precision == "int8":
        from bdtrack.export.quantize import quantize_openvino
        from bdtrack.tracking.int8_calibration import default_calibration

        args.graph = args.graph or f"depth_{cfg.depth}"
        calibration = default_calibration(cfg.template_size, cfg.search_size)
        manifest = quantize_openvino(ensure_export(net), calibration, ["template", args.graph])
    else:
        args.graph = args.graph or "full"
        manifest = ensure_export(net, runtime_format="openvino")
    graphs = sorted(g for g in manifest.graphs if g == "full" or g.startswith("depth_"))
    if args.graph not in graphs:
        raise SystemExit(f"--graph {args.graph!r} is not one of {', '.join(graphs)}")
    if args.graph == "full":
        inputs = {"template": template, "search": search}
    else:  # depth_k reads the template tokens that the template graph computes once per track
        tokens = core.compile_model(core.read_model(str(manifest.path("template"))), "CPU", conf)
        inputs = {"template_tokens": tokens({"template": template})["template_tokens"], "search": search}
    conf["PERF_COUNT"] = True
    if args.no_snippets:
        conf["SNIPPETS_MODE"] = "DISABLE"
    compiled = core.compile_model(core.read_model(str(manifest.path(args.graph))), "CPU", conf)
    req = compiled.create_infer_request()

    for _ in range(args.warmup):
        req.infer(inputs)
    runtime = compiled.get_runtime_model().get_ordered_ops()
    layers = {op.get_friendly_name(): op.get_rt_info()["originalLayersNames"].astype(str) for op in runtime}
    totals: collections.Counter[str] = collections.Counter()
    counts: collections.Counter[str] = collections.Counter()
    wall = []
    for _ in range(args.requests):
        t0 = time.perf_counter()
        req.infer(inputs)
        wall.append((time.perf_counter() - t0) * 1e3)
        for p in req.profiling_info:
            if p.status != p.Status.EXECUTED:
                continue
            g = group(p.node_type, layers.get(p.node_name, ""))
            totals[g] += p.real_time.total_seconds() * 1e3 / args.requests
            counts[g] += 1
    counted = sum(totals.values())
    snippets = "off" if args.no_snippets else "on"
    print(f"graph {args.graph}, {args.precision}, {args.threads or 'all'} threads, snippets {snippets}")
    med, p10 = statistics.median(wall), np.percentile(wall, 10)
    print(f"request wall ms: median {med:.2f}, p10 {p10:.2f}, min {min(wall):.2f}")
    print(f"counted per request: {counted:.2f} ms\n")
    print(f"{'operations':48s} {'ms':>6s} {'share':>6s} {'nodes':>6s}")
    for g, ms in totals.most_common():
        print(f"{g:48s} {ms:6.2f} {100 * ms / counted:5.1f}% {counts[g] // args.requests:6d}")


if __name__ == "__main__":
    main()

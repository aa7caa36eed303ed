"""``bdtrack export onnx|openvino WEIGHTS --out DIR``: the network as staged graphs with a manifest."""

from __future__ import annotations

import argparse

from bdtrack.cli.options import add_command, add_model_argument, add_trust_pickle_argument


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "export",
        help="write the network as ONNX or OpenVINO graphs (stages, per-depth graphs, full depth, cv2.TrackerVit)",
        description="Writes the stem, every gated block, the head, one graph per exit depth, a full-depth "
        "graph and the cv2.TrackerVit ONNX file, with manifest.json (see docs/deployment.md).",
        examples=[
            "bdtrack export onnx model.safetensors --out export_onnx/",
            "bdtrack export openvino none --out export_ov/      # random weights, for speed only",
        ],
    )
    p.add_argument("format", choices=("onnx", "openvino"), help="file format of the graphs")
    p.add_argument(
        "weights",
        help="checkpoint (.safetensors/.pt, or OSTrack .pth.tar with --trust-pickle); "
        "'none' or 'random' for a network of --model with random weights (seed 0)",
    )
    p.add_argument("--out", required=True, help="output folder (created)")
    add_model_argument(p, help="preset for random weights or config-less files")
    add_trust_pickle_argument(p)
    p.set_defaults(func=run)


def load_net(weights: str | None, model: str, trust_pickle: bool = False):
    """The network of ``weights``; ``None``, ``none`` or ``random``: random weights of ``model`` (seed 0)."""
    import torch

    from bdtrack.models import build_model
    from bdtrack.models.checkpoint import load_model

    if weights is None or weights.lower() in ("none", "random"):
        torch.manual_seed(0)
        return build_model(model).eval()
    return load_model(weights, model=model, trust_pickle=trust_pickle)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    net = load_net(args.weights, args.model, args.trust_pickle)
    if args.format == "onnx":
        from bdtrack.export.onnx import export_onnx as export
    else:
        from bdtrack.export.openvino import export_openvino as export
    manifest = export(net, args.out)
    out = Path(args.out)
    total = 0
    for spec in manifest.graphs.values():
        files = [out / spec.file] + ([(out / spec.file).with_suffix(".bin")] if spec.file.endswith(".xml") else [])
        size = sum(f.stat().st_size for f in files)
        total += size
        blocks = (
            f"blocks {spec.blocks[0]}-{spec.blocks[1] - 1}" if spec.blocks and spec.blocks[1] > spec.blocks[0] else ""
        )
        print(f"{spec.file:22s} {size / 1e6:7.1f} MB  {blocks:12s} {spec.note}")
    for name in manifest.data_files:
        size = (out / name).stat().st_size
        total += size
        print(f"{name:22s} {size / 1e6:7.1f} MB  {'':12s} weights shared by the graphs above")
    rule = manifest.exit_rule
    print(f"exit rule: n_enf={rule['n_enf']}, lambda={rule['lambda']}, eps={rule['eps']} (q >= {rule['threshold']:g})")
    print(f"wrote {len(manifest.graphs)} graphs ({total / 1e6:.0f} MB) and {out / 'manifest.json'}")
    return 0

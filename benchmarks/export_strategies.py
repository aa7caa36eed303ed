"""How to run the early exit on an exported network: one graph, a host loop of stages, or speculation.

Interleaves, in one process and on the same crops, the ways an OpenVINO host can run BDTrack at a given
exit depth k, so that their ratios are comparable on a shared machine:

* ``full``: the single full-depth graph (no early exit possible; the floor for depth 12);
* ``depth_k``: the graph of exactly depth k (what a correct speculative guess costs);
* ``loop_k``: stem, one request per block, head (the plain host loop);
* ``early_k``: ``depth_{k+1}``, then the head on the tokens at depth k (a guess one too deep);
* ``late_k``: ``depth_{k-1}``, then block k-1 and the head (a guess one too shallow);
* ``hot_path``: ``Tracker.track`` around an engine that returns at once (crop, window, map-back).

Usage: ``python benchmarks/export_strategies.py [--precision bf16] [--rounds 100] [--depths 7,9,12]``.
Prints min / p10 / median ms per strategy. Random weights: speed does not depend on them.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
import torch

from bdtrack.config import TrackConfig
from bdtrack.export.onnx import export_onnx
from bdtrack.models import build_model
from bdtrack.tracking import Tracker
from bdtrack.tracking.engine import EngineOutput
from bdtrack.tracking.engines_openvino import OpenVinoGraphs


class _NullEngine:
    def __init__(self) -> None:
        rng = np.random.default_rng(0)
        self.out = EngineOutput(
            rng.random((16, 16), np.float32),
            0.2 * rng.random((2, 16, 16), np.float32),
            rng.random((2, 16, 16), np.float32),
            12,
        )

    def set_template(self, template: np.ndarray) -> None:
        pass

    def run(self, search: np.ndarray) -> EngineOutput:
        return self.out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--precision", default="bf16", choices=("fp32", "bf16"))
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=100)
    ap.add_argument("--depths", default="7,9,12")
    args = ap.parse_args()
    torch.manual_seed(0)
    net = build_model("bdtrack_deit_tiny").eval()
    depths = [int(k) for k in args.depths.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        manifest = export_onnx(net, tmp)
        g = OpenVinoGraphs(manifest, args.precision, args.threads or None)
        g.compile([n for n in manifest.graphs if n != "trackervit"])
        full = g.request("full")
        rng = np.random.default_rng(0)
        template = rng.integers(0, 256, (128, 128, 3), dtype=np.uint8)
        search = rng.integers(0, 256, (256, 256, 3), dtype=np.uint8)
        full.get_tensor("template").data[...] = template[None]
        full.get_tensor("search").data[...] = search[None]
        g.set_template(template)
        n_enf, depth = manifest.n_enf, manifest.depth

        def loop(k: int) -> None:
            tokens, _ = g.stem(search)
            for b in range(n_enf, k):
                tokens, _ = g.block(b, tokens)
            g.head(tokens)

        def early(k: int) -> None:
            g.head(g.depth(k + 1, search).tokens(k))

        def late(k: int) -> None:
            tokens, _ = g.block(k - 1, g.depth(k - 1, search).tokens(k - 1))
            g.head(tokens)

        fns = {"full": full.infer}
        for k in depths:
            fns[f"depth_{k}"] = lambda k=k: g.depth(k, search)
            fns[f"loop_{k}"] = lambda k=k: loop(k)
            if k < depth:
                fns[f"early_{k}"] = lambda k=k: early(k)
            if k > n_enf:
                fns[f"late_{k}"] = lambda k=k: late(k)
        clip_frame = rng.integers(0, 256, (720, 1280, 3), dtype=np.uint8)
        hot = Tracker(_NullEngine(), TrackConfig())
        hot.initialize(clip_frame, (600, 320, 64, 48))

        def hot_path() -> None:
            hot._box = np.array([600.0, 320.0, 64.0, 48.0])
            hot.track(clip_frame)

        fns["hot_path"] = hot_path
        times = {name: [] for name in fns}
        for fn in fns.values():
            for _ in range(3):
                fn()
        for _ in range(args.rounds):
            for name, fn in fns.items():
                t0 = time.perf_counter()
                fn()
                times[name].append((time.perf_counter() - t0) * 1e3)
    print(f"OpenVINO {args.precision}, {args.rounds} interleaved rounds; ms min / p10 / median")
    for name, t in times.items():
        a = np.asarray(t)
        print(f"{name:10s} {a.min():7.2f} {np.percentile(a, 10):7.2f} {np.median(a):7.2f}")


if __name__ == "__main__":
    main()

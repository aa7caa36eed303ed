"""Engines that run an exported network (ONNX Runtime, OpenVINO) with the early exit decided on the host.

The exit rule is :func:`bdtrack.models.exits.exit_update`, applied here to the exit scores the graphs
return, in float32 as in PyTorch, so every backend exits by the same rule.

Policies ``full`` and ``fixed:k`` run one graph (``depth_k``, fetching only its maps). ``dynamic`` runs, by default, one
*speculative* request: the ``depth_k`` graph for the depth the previous frame exited at, which returns
the maps at depth k together with every exit score up to k and the tokens at every depth. The host
then applies the rule to those scores:

* the rule exits at k: the maps are the answer (one request, the usual case);
* it exits earlier, at j < k: the head runs on the tokens at depth j (one more request);
* it does not exit by k: the blocks after k run one request each, each with the next gate, then the head.

So the answer is always the one the plain host loop gives (``speculate=False``: stem, then one request
per block until the rule exits, then the head); speculation only saves requests, which cost a fixed
overhead each on two cores (see ``docs/deployment.md``).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

from bdtrack.config import DYNAMIC, ExitPolicy, parse_exit_policy
from bdtrack.export.manifest import LAYOUT_VERSION, ExportError, Manifest, read_manifest, weights_sha256
from bdtrack.models.exits import exit_update
from bdtrack.tracking.engine import EngineOutput, GraphRuntime, Maps

log = logging.getLogger(__name__)

# The backends that run an export (bdtrack.tracking.backend offers them beside torch).
EXPORTED = ("onnxruntime", "openvino")


class ExportedEngine:
    """The :class:`~bdtrack.tracking.engine.Engine` protocol over an exported network.

    Args:
        runtime: The graphs, compiled for one runtime.
        manifest: The export's manifest (exit-rule parameters, depths).
        exit_policy: ``dynamic``, ``full`` or ``fixed:k`` (n_enf ≤ k; larger k runs full depth).
        speculate: For ``dynamic``: one request at the previous frame's depth, then fix up (default);
            False: the plain stage-by-stage host loop.
    """

    def __init__(
        self,
        runtime: GraphRuntime,
        manifest: Manifest,
        exit_policy: ExitPolicy | str = DYNAMIC,
        speculate: bool = True,
    ) -> None:
        self.runtime = runtime
        self.manifest = manifest
        self.exit_policy = _graph_policy(exit_policy)
        self.speculate = speculate
        rule = manifest.exit_rule
        self._lambda = float(rule["lambda"])
        self._threshold = float(rule["threshold"])
        self._gated = set(manifest.gated_blocks)
        self._depth = manifest.depth
        kind, k = self.exit_policy.on_network(bool(self._gated))
        if kind == "full":
            kind, k = "fixed", self._depth
        self._fixed = None if kind == "dynamic" else min(int(k), self._depth)
        if self._fixed is not None and f"depth_{self._fixed}" not in manifest.graphs:
            have = sorted(int(n.split("_")[1]) for n in manifest.graphs if n.startswith("depth_"))
            raise ExportError(
                f"exit policy {str(self.exit_policy)!r} needs a graph of depth {self._fixed}; the export "
                f"{manifest.root} has depths {have} (fixed:k needs k >= n_enf={manifest.n_enf})"
            )
        search = manifest.preprocessing["search"]["size"]
        template = manifest.preprocessing["template"]["size"]
        self._search_shape = (search, search, 3)
        self._template_shape = (template, template, 3)
        self._guess = manifest.n_enf if self._gated else self._depth
        self.stats = {"frames": 0, "requests": 0, "hits": 0, "early": 0, "late": 0}

    def graphs_used(self) -> list[str]:
        """The graphs this policy can run (``compile`` them before timing)."""
        if self._fixed is not None:
            return ["template", f"depth_{self._fixed}:maps"]
        stages = ["stem", *(f"block_{b}" for b in range(self.manifest.n_enf, self._depth)), "head"]
        depths = [f"depth_{k}" for k in range(self.manifest.n_enf, self._depth + 1)] if self.speculate else []
        return ["template", *stages, *depths]

    def prepare(self) -> None:
        """Compiles now every graph the policy can run, instead of on first use."""
        self.runtime.compile(self.graphs_used())

    # ------------------------------------------------------------------ Engine protocol
    def set_template(self, template: np.ndarray) -> None:
        self.runtime.set_template(_check_crop(template, self._template_shape, "template crop"))

    def run(self, search: np.ndarray) -> EngineOutput:
        search = _check_crop(search, self._search_shape, "search crop")
        self.stats["frames"] += 1
        if self._fixed is not None:
            self.stats["requests"] += 1
            return _output(self.runtime.maps(self._fixed, search), self._fixed)
        if self.speculate:
            maps, layer = self._speculative(search)
        else:
            maps, layer = self._host_loop(search)
        return _output(maps, layer)

    def run_batch(self, searches: np.ndarray) -> list[EngineOutput]:
        """The crops one request chain each: the graphs take batch 1 (re-detection tiles run in turn)."""
        return [self.run(search) for search in searches]

    # ------------------------------------------------------------------ exit logic
    def _rule(self, q: np.float32, e: np.float32) -> tuple[np.float32, bool]:
        q, leave = exit_update(q, np.float32(e), self._lambda, self._threshold)
        return np.float32(q), bool(leave)

    def _continue(self, tokens: Any, start: int, q: np.float32) -> tuple[Any, int]:
        """Runs blocks from ``start`` (the gate in front of it already said go on) until the rule exits."""
        b = start
        while b < self._depth:
            tokens, e = self.runtime.block(b, tokens)
            self.stats["requests"] += 1
            b += 1
            if b in self._gated:
                q, leave = self._rule(q, e)
                if leave:
                    break
        return tokens, b

    def _host_loop(self, search: np.ndarray) -> tuple[Maps, int]:
        tokens, e = self.runtime.stem(search)
        self.stats["requests"] += 2
        b, q = self.manifest.n_enf, np.float32(0.0)
        leave = False
        if b in self._gated:
            q, leave = self._rule(q, e)
        if not leave:
            tokens, b = self._continue(tokens, b, q)
        return self.runtime.head(tokens), b

    def _speculative(self, search: np.ndarray) -> tuple[Maps, int]:
        guess = self._guess
        res = self.runtime.depth(guess, search)
        self.stats["requests"] += 1
        q, exit_at = np.float32(0.0), None
        for b in sorted(self._gated):
            if b > guess:
                break
            q, leave = self._rule(q, res.scores[b])
            if leave:
                exit_at = b
                break
        if exit_at is None and guess == self._depth:
            exit_at = guess
        if exit_at == guess:
            self.stats["hits"] += 1
            maps = res.maps
        elif exit_at is not None:
            self.stats["early"] += 1
            self.stats["requests"] += 1
            maps = self.runtime.head(res.tokens(exit_at))
        else:
            self.stats["late"] += 1
            tokens, exit_at = self._continue(res.tokens(guess), guess, q)
            self.stats["requests"] += 1
            maps = self.runtime.head(tokens)
        self._guess = exit_at
        return maps, exit_at


def _graph_policy(exit_policy: ExitPolicy | str) -> ExitPolicy:
    """The parsed policy, refusing those that the exported graphs cannot run yet."""
    policy = parse_exit_policy(exit_policy)
    if policy.head_per_depth:
        raise ExportError(
            f"exit policy {str(policy)!r} runs the head at every depth to decide, which the exported graphs "
            "do not offer yet; use backend 'torch' for it, or dynamic, full or fixed:k here"
        )
    return policy


def _check_crop(image: np.ndarray, shape: tuple[int, int, int], what: str) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.shape != shape:
        got = (image.dtype, image.shape) if isinstance(image, np.ndarray) else type(image).__name__
        raise ValueError(f"{what} must be a uint8 array of shape {shape} (RGB); got {got}")
    return image


def _output(maps: Maps, layer: int) -> EngineOutput:
    return EngineOutput(
        score_map=np.array(maps.score[0, 0], dtype=np.float32),
        size_map=np.array(maps.size[0], dtype=np.float32),
        offset_map=np.array(maps.offset[0], dtype=np.float32),
        exit_layer=int(layer),
    )


# ---------------------------------------------------------------------- building engines
def cache_root() -> Path:
    """Where exports for ``Tracker(..., backend=...)`` are cached: ``$BDTRACK_CACHE_DIR`` or
    ``$XDG_CACHE_HOME/bdtrack`` (default ``~/.cache/bdtrack``), subfolder ``exports``."""
    root = os.environ.get("BDTRACK_CACHE_DIR")
    if root:
        return Path(root) / "exports"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "bdtrack" / "exports"


def export_folder(
    net: Any, export_dir: str | Path | None = None, runtime_format: str = "onnx", digest: str | None = None
) -> Path:
    """``export_dir``, or the cache folder of ``net``: named by the hash of its config and weights
    (:func:`~bdtrack.export.manifest.weights_sha256`), so that one network is exported once for every run
    and precision (fp32 and bf16 are compile-time choices of the same graphs)."""
    if export_dir is not None:
        return Path(export_dir)
    return cache_root() / f"{(digest or weights_sha256(net))[:20]}-{runtime_format}"


def ensure_export(net: Any, export_dir: str | Path | None = None, runtime_format: str = "onnx") -> Manifest:
    """The export of ``net`` in ``export_dir`` (or the cache), written first when missing or stale.

    A given ``export_dir`` that holds an export of other weights is an error rather than overwritten.
    """
    digest = weights_sha256(net)
    folder = export_folder(net, export_dir, runtime_format, digest)
    if (folder / "manifest.json").is_file():
        try:
            manifest = read_manifest(folder)
        except ExportError as err:
            if export_dir is not None:
                raise
            log.warning("re-exporting the damaged cache %s: %s", folder, err)
        else:
            if manifest.weights_sha256 == digest and manifest.layout_version == LAYOUT_VERSION:
                return manifest
            if export_dir is not None:
                raise ExportError(
                    f"export folder {str(folder)!r} holds another network or layout (weights "
                    f"{manifest.weights_sha256[:12]}, layout {manifest.layout_version}; this one "
                    f"{digest[:12]}, layout {LAYOUT_VERSION}); give another folder or delete it"
                )
    log.info("exporting the network to %s", folder)
    if runtime_format == "openvino":
        from bdtrack.export.openvino import export_openvino

        return export_openvino(net, folder)
    from bdtrack.export.onnx import export_onnx

    return export_onnx(net, folder)


def build_export_engine(
    net: Any | None,
    backend: str,
    precision: str = "fp32",
    exit_policy: ExitPolicy | str = DYNAMIC,
    export_dir: str | Path | None = None,
    threads: int | None = None,
    speculate: bool = True,
) -> ExportedEngine:
    """An engine of ``backend`` for ``net`` (exported to ``export_dir`` or the cache as needed).

    Args:
        net: The network; None runs the export in ``export_dir`` as it is.
        backend: ``onnxruntime`` or ``openvino``.
        precision: ``fp32``; ``bf16`` (OpenVINO only); ``int8``: the int8 graphs of
            :func:`bdtrack.export.quantize.quantize_openvino` (OpenVINO: the graphs this policy runs) or
            :func:`~bdtrack.export.quantize.quantize_export` (ONNX Runtime), calibrated on the synthetic
            train split, in a subfolder of the export, made on first use.
        exit_policy: ``dynamic``, ``full`` or ``fixed:k``.
        export_dir: Export folder to use or create; None: the cache (:func:`cache_root`).
        threads: Inference threads; None: the runtime's default (all cores).
        speculate: See :class:`ExportedEngine`.
    """
    if backend == "onnxruntime":
        from bdtrack.tracking.engines_onnx import OnnxRuntimeGraphs as runtime_cls
    elif backend == "openvino":
        from bdtrack.tracking.engines_openvino import OpenVinoGraphs as runtime_cls
    else:
        raise ValueError(f"exported backend {backend!r} is not one of {', '.join(EXPORTED)}")
    exit_policy = _graph_policy(exit_policy)
    runtime_cls.check(precision)
    if net is None:
        if export_dir is None:
            raise ValueError("build_export_engine needs a network or an export_dir")
        manifest = read_manifest(export_dir)
    else:
        manifest = ensure_export(net, export_dir)
    if precision == "int8" and not manifest.quantization:
        from bdtrack.export.quantize import quantize_export, quantize_openvino
        from bdtrack.tracking.int8_calibration import default_calibration

        size = manifest.preprocessing
        calibration = default_calibration(size["template"]["size"], size["search"]["size"])
        # Its int8 subfolder, made on first use (OpenVINO: only the graphs this policy runs).
        if backend == "openvino":
            fp32 = ExportedEngine(runtime_cls(manifest, "fp32", threads), manifest, exit_policy, speculate)
            graphs = [name.partition(":")[0] for name in fp32.graphs_used()]
            manifest = quantize_openvino(manifest, calibration, graphs)
        else:
            manifest = quantize_export(manifest, calibration)
    return ExportedEngine(runtime_cls(manifest, precision, threads), manifest, exit_policy, speculate)

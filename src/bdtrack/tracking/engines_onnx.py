"""ONNX Runtime (CPU provider) for :class:`~bdtrack.tracking.engines_export.ExportedEngine`.

fp32, or int8 on the graphs of :mod:`bdtrack.export.quantize`: the CPU provider has no bf16 kernels for
these graphs. Sessions are created on first use,
with full graph optimisation, sequential execution and ``threads`` intra-op threads.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from bdtrack.export import require
from bdtrack.export.graphs import MAP_OUTPUTS
from bdtrack.export.manifest import ExportError, Manifest
from bdtrack.tracking.engine import DepthResult, Maps, token_feeds

_WHAT = "the onnxruntime backend"


class OnnxRuntimeGraphs:
    """The ONNX graphs of an export as ONNX Runtime sessions.

    Args:
        manifest: An ONNX export (``bdtrack export onnx``).
        precision: ``fp32``, or ``int8`` for an int8 export (:func:`bdtrack.export.quantize.quantize_export`).
        threads: Intra-op threads; None: ONNX Runtime's default (all cores).
    """

    @staticmethod
    def check(precision: str) -> None:
        require("onnxruntime", _WHAT)
        if precision not in ("fp32", "int8"):
            raise ValueError(
                f"precision {precision!r} is not available in {_WHAT}: its CPU provider has no "
                "bf16 kernels for these graphs; use precision='fp32' or 'int8', or backend='openvino' for bf16"
            )

    def __init__(self, manifest: Manifest, precision: str = "fp32", threads: int | None = None) -> None:
        self.check(precision)
        self.precision = precision
        self._ort = require("onnxruntime", _WHAT)
        if manifest.runtime_format != "onnx":
            raise ExportError(
                f"export {manifest.root} holds {manifest.runtime_format} files; {_WHAT} needs an "
                "ONNX export (bdtrack export onnx)"
            )
        if (precision == "int8") != bool(manifest.quantization):
            have = "int8" if manifest.quantization else "fp32"
            raise ExportError(f"export {manifest.root} holds {have} graphs; precision {precision!r} was asked for")
        self.manifest = manifest
        self._options = self._ort.SessionOptions()
        self._options.graph_optimization_level = self._ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        self._options.execution_mode = self._ort.ExecutionMode.ORT_SEQUENTIAL
        self._options.inter_op_num_threads = 1
        if threads:
            self._options.intra_op_num_threads = int(threads)
        self._sessions: dict[str, Any] = {}
        self._outputs: dict[str, list[str]] = {}
        self._template_tokens: np.ndarray | None = None

    def session(self, name: str) -> Any:
        name = name.partition(":")[0]  # ``depth_k:maps`` runs depth_k and fetches only the maps
        sess = self._sessions.get(name)
        if sess is None:
            sess = self._ort.InferenceSession(
                str(self.manifest.path(name)), self._options, providers=["CPUExecutionProvider"]
            )
            self._sessions[name] = sess
            self._outputs[name] = [o.name for o in sess.get_outputs()]
        return sess

    def compile(self, graphs: list[str]) -> None:
        """Compiles ``graphs`` now instead of on first use (for benchmarks and servers)."""
        for name in graphs:
            self.session(name)

    def _run(self, name: str, feeds: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        sess = self.session(name)
        return dict(zip(self._outputs[name], sess.run(None, feeds), strict=True))

    def _frame(self, name: str, search: np.ndarray) -> dict[str, np.ndarray]:
        if self._template_tokens is None:
            raise RuntimeError("set_template() must run before the first search crop")
        return self._run(name, {"template_tokens": self._template_tokens, "search": search[None]})

    # ------------------------------------------------------------------ GraphRuntime
    def set_template(self, template: np.ndarray) -> None:
        self._template_tokens = self._run("template", {"template": template[None]})["template_tokens"]

    def depth(self, k: int, search: np.ndarray) -> DepthResult:
        out = self._frame(f"depth_{k}", search)
        scores = {b: np.float32(out[f"exit_score_{b}"][0]) for b in self.manifest.gated_blocks if b <= k}
        return DepthResult(_maps(out), scores, lambda j: _state(out, f"tokens_{j}", f"keep_{j}"))

    def maps(self, k: int, search: np.ndarray) -> Maps:
        if self._template_tokens is None:
            raise RuntimeError("set_template() must run before the first search crop")
        feeds = {"template_tokens": self._template_tokens, "search": search[None]}
        return Maps(*self.session(f"depth_{k}").run(list(MAP_OUTPUTS), feeds))

    def stem(self, search: np.ndarray) -> tuple[Any, np.float32 | None]:
        out = self._frame("stem", search)
        return _state(out, "tokens", "keep"), _score(out)

    def block(self, b: int, tokens: Any) -> tuple[Any, np.float32 | None]:
        out = self._run(f"block_{b}", token_feeds(tokens))
        return _state(out, "tokens_out", "keep_out"), _score(out)

    def head(self, tokens: Any) -> Maps:
        return _maps(self._run("head", {"tokens": token_feeds(tokens)["tokens"]}))


def _state(out: dict[str, np.ndarray], tokens: str, keep: str) -> Any:
    """The tokens between graphs: the array, or under candidate elimination ``{"tokens", "keep"}``."""
    return {"tokens": out[tokens], "keep": out[keep]} if keep in out else out[tokens]


def _maps(out: dict[str, np.ndarray]) -> Maps:
    return Maps(out["score_map"], out["size_map"], out["offset_map"])


def _score(out: dict[str, np.ndarray]) -> np.float32 | None:
    return np.float32(out["exit_score"][0]) if "exit_score" in out else None

"""OpenVINO runtime for :class:`~bdtrack.tracking.engines_export.ExportedEngine`.

Each graph is compiled on first use (latency hint, one stream, bf16 or fp32 inference precision;
the int8 graphs of :func:`bdtrack.export.quantize.quantize_openvino` in int8 where they are quantised) with one
infer request that keeps its own input buffers: the crop is copied into the request's ``search`` tensor,
the template tokens are bound once per track, and tokens pass from one request to the next as the
producing request's output tensor (no copy). In bf16 the tokens between graphs travel as bf16, which is
what the graphs compute in anyway.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from bdtrack.export import require
from bdtrack.export.graphs import MAP_OUTPUTS
from bdtrack.export.manifest import ExportError, Manifest
from bdtrack.export.openvino import PRECISIONS, compile_config
from bdtrack.tracking.engine import DepthResult, Maps, token_feeds

_WHAT = "the openvino backend"

log = logging.getLogger(__name__)


class OpenVinoGraphs:
    """The graphs of an export (ONNX or OpenVINO IR), compiled for the CPU.

    Args:
        manifest: The export.
        precision: ``fp32``, ``bf16``, or ``int8`` for an int8 export
            (:func:`bdtrack.export.quantize.quantize_openvino`).
        threads: Inference threads; None: OpenVINO's default (all cores).
    """

    @staticmethod
    def check(precision: str) -> None:
        require("openvino", _WHAT)
        if precision not in PRECISIONS:
            raise ValueError(f"precision {precision!r} is not one of {', '.join(PRECISIONS)} for {_WHAT}")

    def __init__(self, manifest: Manifest, precision: str = "fp32", threads: int | None = None) -> None:
        self.check(precision)
        self._ov = require("openvino", _WHAT)
        if (precision == "int8") != bool(manifest.quantization):
            have = "int8" if manifest.quantization else "fp32"
            raise ExportError(f"export {manifest.root} holds {have} graphs; precision {precision!r} was asked for")
        self.manifest = manifest
        # Under candidate elimination the graphs hand on the running search tokens (keep) with the tokens.
        self._eliminates = bool(manifest.model.get("ce_blocks"))
        self.precision = precision
        self.config = compile_config(precision, threads)
        self._core = self._ov.Core()
        self._token_type = self._ov.Type.bf16 if precision == "bf16" else self._ov.Type.f32
        self._requests: dict[str, Any] = {}
        self._gated_out: dict[str, bool] = {}
        self._template_tokens: Any = None
        # What the CPU plugin compiled a bf16 request to (bf16, or fp32 where it has no bf16: cpu_bf16()); None
        # until the first compile. fp32 for fp32.
        self.effective_precision: str | None = None if precision == "bf16" else precision

    def request(self, name: str) -> Any:
        """The (compiled on first use) infer request of graph ``name`` (``name:maps``: only its maps)."""
        req = self._requests.get(name)
        if req is None:
            graph, _, variant = name.partition(":")
            model = self._core.read_model(str(self.manifest.path(graph)))
            if variant == "maps":
                # Only the head's maps: the exit scores and token outputs (and their cost) are pruned.
                keep = [
                    r.input_value(0)
                    for r in model.get_results()
                    if r.get_output_tensor(0).get_any_name() in MAP_OUTPUTS
                ]
                model = self._ov.Model(keep, model.get_parameters(), f"{graph}_maps")
            if self.precision == "bf16":
                model = self._bf16_tokens(model)
            compiled = self._core.compile_model(model, "CPU", self.config)
            self._check_precision(compiled)
            req = compiled.create_infer_request()
            if self._template_tokens is not None and self._has_input(req, "template_tokens"):
                req.set_tensor("template_tokens", self._template_tokens)
            self._gated_out[name] = any("exit_score" in port.get_names() for port in req.model_outputs)
            self._requests[name] = req
        return req

    def _check_precision(self, compiled: Any) -> None:
        """Records what a bf16 request was compiled to, and warns once when it is not bf16."""
        if self.effective_precision is not None:
            return
        hint = compiled.get_property("INFERENCE_PRECISION_HINT").get_type_name()  # "bf16", "f32", ...
        self.effective_precision = {"f32": "fp32", "f16": "fp16"}.get(hint, hint)
        if self.effective_precision != "bf16":
            log.warning(
                "OpenVINO compiled precision bf16 as %s on this CPU (no BF16 among its CPU capabilities): the "
                "results and speed are those of %s",
                hint,
                self.effective_precision,
            )

    def compile(self, graphs: list[str]) -> None:
        """Compiles ``graphs`` now instead of on first use (for benchmarks and servers)."""
        for name in graphs:
            self.request(name)

    def _bf16_tokens(self, model: Any) -> Any:
        """Tokens passed between graphs as bf16: the inputs named ``tokens``, outputs ``tokens*``."""
        ppp = self._ov.preprocess.PrePostProcessor(model)
        changed = False
        for i, port in enumerate(model.inputs):
            if port.get_any_name() == "tokens":
                ppp.input(i).tensor().set_element_type(self._token_type)
                changed = True
        for i, port in enumerate(model.outputs):
            if port.get_any_name().startswith("tokens"):
                ppp.output(i).tensor().set_element_type(self._token_type)
                changed = True
        return ppp.build() if changed else model

    @staticmethod
    def _has_input(req: Any, name: str) -> bool:
        return any(name in port.get_names() for port in req.model_inputs)

    # ------------------------------------------------------------------ GraphRuntime
    def set_template(self, template: np.ndarray) -> None:
        req = self.request("template")
        req.get_tensor("template").data[...] = template[None]
        req.infer()
        # A tensor of its own, so that later template runs cannot change what the per-frame graphs read.
        self._template_tokens = self._ov.Tensor(np.array(req.get_tensor("template_tokens").data))
        for other in self._requests.values():
            if self._has_input(other, "template_tokens"):
                other.set_tensor("template_tokens", self._template_tokens)

    def _frame_request(self, name: str, search: np.ndarray) -> Any:
        if self._template_tokens is None:
            raise RuntimeError("set_template() must run before the first search crop")
        req = self.request(name)
        req.get_tensor("search").data[...] = search[None]
        req.infer()
        return req

    def depth(self, k: int, search: np.ndarray) -> DepthResult:
        req = self._frame_request(f"depth_{k}", search)
        scores = {
            b: np.float32(req.get_tensor(f"exit_score_{b}").data[0]) for b in self.manifest.gated_blocks if b <= k
        }
        return DepthResult(_maps(req), scores, lambda j: self._state(req, f"tokens_{j}", f"keep_{j}"))

    def maps(self, k: int, search: np.ndarray) -> Maps:
        return _maps(self._frame_request(f"depth_{k}:maps", search))

    def stem(self, search: np.ndarray) -> tuple[Any, np.float32 | None]:
        req = self._frame_request("stem", search)
        return self._state(req, "tokens", "keep"), self._score("stem", req)

    def block(self, b: int, tokens: Any) -> tuple[Any, np.float32 | None]:
        req = self.request(f"block_{b}")
        for name, tensor in token_feeds(tokens).items():
            req.set_tensor(name, tensor)
        req.infer()
        return self._state(req, "tokens_out", "keep_out"), self._score(f"block_{b}", req)

    def _state(self, req: Any, tokens: str, keep: str) -> Any:
        """The tokens between graphs: the tensor, or under candidate elimination ``{"tokens", "keep"}``."""
        if self._eliminates:
            return {"tokens": req.get_tensor(tokens), "keep": req.get_tensor(keep)}
        return req.get_tensor(tokens)

    def _score(self, name: str, req: Any) -> np.float32 | None:
        return np.float32(req.get_tensor("exit_score").data[0]) if self._gated_out[name] else None

    def head(self, tokens: Any) -> Maps:
        req = self.request("head")
        req.set_tensor("tokens", token_feeds(tokens)["tokens"])
        req.infer()
        return _maps(req)


def _maps(req: Any) -> Maps:
    return Maps(req.get_tensor("score_map").data, req.get_tensor("size_map").data, req.get_tensor("offset_map").data)

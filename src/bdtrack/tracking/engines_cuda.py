"""PyTorch with CUDA graphs: the network's pieces replayed as captured graphs, the early exit on the host.

At batch 1 on a GPU the network is launch-bound: a few hundred small kernels per frame, each launched by
Python. Captured as a CUDA graph, a piece of the network is one replay. The pieces are those of the
exports (:mod:`bdtrack.export.graphs`: ``stem``, ``block_b``, ``head`` and one ``depth_k`` graph per exit
depth k = n_enf .. L, each returning its maps, every exit score up to k and the tokens at each depth), so
:class:`~bdtrack.tracking.engines_export.ExportedEngine` drives them with the exit rule of every other
backend: one ``depth_k`` replay at the depth the previous frame exited at, the gate checks on the host
between, and a ``head`` or ``block_b`` replay to fix up a wrong guess (``speculate=False``: the stem, then
one block per gate check). Each piece has static input and output buffers; its maps and exit scores come
back to the host in one copy. Precision is fp16 or bf16 autocast (fp32 for checks).

With ``graphs=False`` (the default on a device without CUDA) the same pieces run eagerly on the same
buffers: that is the code path the CPU tests check against the PyTorch tracker.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from bdtrack.config import DYNAMIC, ExitPolicy, to_dict
from bdtrack.export.graphs import BlockGraph, DepthGraph, HeadGraph, StemGraph, TemplateGraph
from bdtrack.export.manifest import GraphSpec, Manifest, exit_rule, preprocessing
from bdtrack.tracking.engine import DepthResult, Maps, token_feeds
from bdtrack.tracking.engines_export import ExportedEngine

log = logging.getLogger(__name__)

DTYPES = {"fp32": None, "fp16": torch.float16, "bf16": torch.bfloat16}
# Replays before capture: cuBLAS and the allocator set themselves up on a side stream, as the CUDA-graph
# documentation asks.
WARMUP_CALLS = 3


class Piece:
    """One piece of the network on static buffers, captured as a CUDA graph or run eagerly.

    Args:
        fn: Static inputs → (packed small outputs or None, *token outputs).
        inputs: The static input tensors (callers copy into them before :meth:`run`).
        device: The device.
        dtype: Autocast dtype, None for fp32.
        graph: Capture a CUDA graph (CUDA devices only).
    """

    def __init__(
        self,
        fn: Callable[..., tuple[torch.Tensor | None, ...]],
        inputs: Sequence[torch.Tensor],
        device: torch.device,
        dtype: torch.dtype | None,
        graph: bool,
    ) -> None:
        self.fn = fn
        self.inputs = list(inputs)
        self.device = device
        self.dtype = dtype
        self.graph: Any = None
        self.outputs: tuple[torch.Tensor | None, ...] = ()
        if graph:
            side = torch.cuda.Stream(device)
            side.wait_stream(torch.cuda.current_stream(device))
            with torch.cuda.stream(side):
                for _ in range(WARMUP_CALLS):
                    self._call()
            torch.cuda.current_stream(device).wait_stream(side)
            self.graph = torch.cuda.CUDAGraph()
            with torch.cuda.graph(self.graph):
                self.outputs = self._call()

    def _call(self) -> tuple[torch.Tensor | None, ...]:
        # No autocast cache: cached casts of the weights would be freed after capture (PyTorch's advice).
        with torch.no_grad(), torch.autocast(self.device.type, self.dtype, self.dtype is not None, False):
            return self.fn(*self.inputs)

    def run(self) -> tuple[torch.Tensor | None, ...]:
        """The piece's outputs for the current contents of its inputs (a graph's are its static buffers)."""
        if self.graph is None:
            return self._call()
        self.graph.replay()
        return self.outputs


def _pack(tensors: Sequence[torch.Tensor]) -> torch.Tensor | None:
    """Small outputs (maps, exit scores) as one float32 vector, fetched to the host in one copy."""
    if not tensors:
        return None
    return torch.cat([t.float().reshape(-1) for t in tensors])


class CudaGraphRuntime:
    """The :class:`~bdtrack.tracking.engines_export.GraphRuntime` of a PyTorch network on a device.

    Args:
        net: The network (put in eval mode on ``device``).
        device: Where it runs.
        precision: ``fp16``, ``bf16`` (autocast) or ``fp32``.
        graphs: Capture CUDA graphs; None: when ``device`` is a CUDA device.
    """

    def __init__(
        self, net: nn.Module, device: str | torch.device, precision: str = "fp16", graphs: bool | None = None
    ) -> None:
        if precision not in DTYPES:
            raise ValueError(f"precision {precision!r} is not one of {', '.join(DTYPES)}")
        self.device = torch.device(device)
        self.graphs = self.device.type == "cuda" if graphs is None else graphs
        if self.graphs and self.device.type != "cuda":
            raise ValueError(f"CUDA graphs need a CUDA device; device {str(self.device)!r} was given (graphs=False)")
        self.net = net.to(self.device).eval()
        self.precision = precision
        self.dtype = DTYPES[precision]
        cfg = self.net.cfg
        self._feat = cfg.search_size // cfg.patch_size
        self._gated = list(self.net.gated_blocks)
        pinned = self.device.type == "cuda"
        self._template = TemplateGraph(self.net).to(self.device)
        self._template_in = torch.zeros((1, cfg.template_size, cfg.template_size, 3), dtype=torch.uint8, device=device)
        self._search = torch.zeros((1, cfg.search_size, cfg.search_size, 3), dtype=torch.uint8, device=self.device)
        self._search_host = torch.zeros(tuple(self._search.shape), dtype=torch.uint8, pin_memory=pinned)
        with torch.no_grad(), torch.autocast(self.device.type, self.dtype, self.dtype is not None):
            # The template tokens' buffer, read by every per-frame piece; set_template overwrites it.
            self._z = self._template(self._template_in).clone()
        self._tokens_shape = (1, cfg.num_tokens, cfg.embed_dim)
        # Under candidate elimination the tokens travel with the indices of the running search tokens.
        self._state_parts = 2 if self.net.eliminates else 1
        self._pieces: dict[str, Piece] = {}

    # ------------------------------------------------------------------ pieces
    def _tokens_buffer(self) -> torch.Tensor:
        return torch.zeros(self._tokens_shape, dtype=self._z.dtype, device=self.device)

    def piece(self, name: str) -> Piece:
        """The piece ``name`` (``stem``, ``block_b``, ``head``, ``depth_k``; ``depth_k:maps`` is ``depth_k``),
        captured on first use."""
        name = name.partition(":")[0]
        piece = self._pieces.get(name)
        if piece is not None:
            return piece
        net = self.net
        if name == "stem":
            module: nn.Module = StemGraph(net)
            inputs, n_small = [self._z, self._search], None  # (tokens, [score]): the score is small
        elif name.startswith("block_"):
            b = int(name.split("_")[1])
            inputs = [self._tokens_buffer()]
            if net.eliminates:
                inputs.append(torch.arange(net.cfg.search_tokens_after(b), device=self.device).unsqueeze(0))
            module, n_small = BlockGraph(net, b), None
        elif name == "head":
            module, inputs, n_small = HeadGraph(net), [self._tokens_buffer()], 3
        elif name.startswith("depth_"):
            k = int(name.split("_")[1])
            module, inputs = DepthGraph(net, k), [self._z, self._search]
            n_small = 3 + sum(1 for b in self._gated if b <= k)  # maps, then one exit score per gate
        else:
            raise ValueError(f"no piece {name!r}: stem, block_b, head or depth_k")
        module = module.to(self.device).eval()

        parts = self._state_parts

        def fn(*args: torch.Tensor, module: nn.Module = module, n_small: int | None = n_small) -> tuple:
            out = module(*args)
            if n_small is None:  # stem and blocks: tokens (and keep) first, then the gate's score if there is one
                return (_pack(out[parts:]), *out[:parts])
            return (_pack(out[:n_small]), *out[n_small:])

        piece = Piece(fn, inputs, self.device, self.dtype, self.graphs)
        self._pieces[name] = piece
        log.debug("%s %s", "captured" if self.graphs else "prepared", name)
        return piece

    def compile(self, graphs: list[str]) -> None:
        """Captures the pieces ``graphs`` names now (``template`` runs eagerly, once per track)."""
        for name in graphs:
            if name != "template":
                self.piece(name)

    # ------------------------------------------------------------------ GraphRuntime
    def set_template(self, template: np.ndarray) -> None:
        self._template_in.copy_(torch.from_numpy(template)[None])
        with torch.no_grad(), torch.autocast(self.device.type, self.dtype, self.dtype is not None):
            self._z.copy_(self._template(self._template_in))

    def _set_search(self, search: np.ndarray) -> None:
        self._search_host.numpy()[0] = search
        self._search.copy_(self._search_host, non_blocking=True)

    def _maps(self, host: np.ndarray) -> Maps:
        n = self._feat * self._feat
        f = self._feat
        return Maps(
            host[:n].reshape(1, 1, f, f), host[n : 3 * n].reshape(1, 2, f, f), host[3 * n : 5 * n].reshape(1, 2, f, f)
        )

    def depth(self, k: int, search: np.ndarray) -> DepthResult:
        self._set_search(search)
        packed, *tokens = self.piece(f"depth_{k}").run()
        host = packed.cpu().numpy()
        n = 5 * self._feat * self._feat
        gates = [b for b in self._gated if b <= k]
        scores = {b: np.float32(host[n + i]) for i, b in enumerate(gates)}
        n_enf = self.net.cfg.n_enf
        if self._state_parts == 1:
            return DepthResult(self._maps(host), scores, lambda j: tokens[j - n_enf])
        m = k - n_enf + 1  # tokens_j for j = n_enf .. k, then keep_j
        return DepthResult(
            self._maps(host), scores, lambda j: {"tokens": tokens[j - n_enf], "keep": tokens[m + j - n_enf]}
        )

    def maps(self, k: int, search: np.ndarray) -> Maps:
        self._set_search(search)
        packed, *_ = self.piece(f"depth_{k}").run()
        return self._maps(packed.cpu().numpy())

    def stem(self, search: np.ndarray) -> tuple[Any, np.float32 | None]:
        self._set_search(search)
        packed, *state = self.piece("stem").run()
        return self._state(state), None if packed is None else np.float32(packed.cpu().numpy()[0])

    def block(self, b: int, tokens: Any) -> tuple[Any, np.float32 | None]:
        piece = self.piece(f"block_{b}")
        for buffer, value in zip(piece.inputs, token_feeds(tokens).values(), strict=True):
            buffer.copy_(value)
        packed, *state = piece.run()
        return self._state(state), None if packed is None else np.float32(packed.cpu().numpy()[0])

    def _state(self, parts: list[torch.Tensor]) -> Any:
        """The tokens between pieces: the tensor, or under candidate elimination ``{"tokens", "keep"}``."""
        return parts[0] if len(parts) == 1 else {"tokens": parts[0], "keep": parts[1]}

    def head(self, tokens: Any) -> Maps:
        piece = self.piece("head")
        piece.inputs[0].copy_(token_feeds(tokens)["tokens"])
        packed, *_ = piece.run()
        return self._maps(packed.cpu().numpy())


def network_manifest(net: nn.Module) -> Manifest:
    """An in-memory manifest of ``net``'s pieces (no files): the exit rule, crop sizes and piece names that
    :class:`~bdtrack.tracking.engines_export.ExportedEngine` reads."""
    cfg = net.cfg
    gated = list(net.gated_blocks)
    names = ["template", "stem", *(f"block_{b}" for b in range(cfg.n_enf, cfg.depth)), "head"]
    names += [f"depth_{k}" for k in (range(cfg.n_enf, cfg.depth + 1) if gated else [cfg.depth])]
    return Manifest(
        runtime_format="torch",
        model=to_dict(cfg),
        weights_sha256="",
        exit_rule=exit_rule(net),
        preprocessing=preprocessing(net),
        graphs={name: GraphSpec("", {}, {}) for name in names},
    )


def cuda_graph_engine(
    net: nn.Module,
    device: str | torch.device = "cuda",
    precision: str = "fp16",
    exit_policy: ExitPolicy | str = DYNAMIC,
    graphs: bool | None = None,
    speculate: bool = True,
) -> ExportedEngine:
    """An :class:`~bdtrack.tracking.engine.Engine` running ``net`` as CUDA graphs on ``device`` (eagerly with
    ``graphs=False``, the default off CUDA); ``exit_policy`` ``dynamic``, ``full`` or ``fixed:k``;
    ``speculate`` as in :class:`~bdtrack.tracking.engines_export.ExportedEngine`. Call ``prepare()`` to
    capture every piece the policy can run before timing."""
    runtime = CudaGraphRuntime(net, device, precision, graphs)
    return ExportedEngine(runtime, network_manifest(runtime.net), exit_policy, speculate)

"""What the network costs at every exit depth: parameters, MACs (two conventions) and CPU latency.

* ``macs``: every multiply-accumulate, counted by ``torch.utils.flop_counter.FlopCounterMode`` with the
  attention on the math path (the fused CPU kernels are invisible to the counter).
* ``macs_thop``: the convention of thop-based tables such as the paper's: multiply-accumulates of Conv2d
  and Linear modules only (bias adds, norms, activations and the attention matmuls left out).
* ``params`` / ``params_thop``: parameters a forward of that depth uses, with and without the bare
  ``nn.Parameter`` position embeddings (thop counts only module weights).
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

import torch
from torch import nn
from torch.nn.attention import SDPBackend, sdpa_kernel
from torch.utils.flop_counter import FlopCounterMode

from bdtrack.models.bdtrack import BDTrackNet


@dataclass
class DepthCost:
    blocks: int
    params: int
    params_thop: int
    macs: int
    macs_thop: int
    latency_ms: float | None = None


def _numel(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def params_at_depth(net: BDTrackNet, blocks: int) -> tuple[int, int]:
    """(all parameters, module parameters only) used by a forward that runs ``blocks`` blocks."""
    bb = net.backbone
    used = _numel(bb.patch_embed) + sum(_numel(b) for b in bb.blocks[:blocks]) + _numel(bb.norm) + _numel(net.box_head)
    if net.exit_gates is not None:
        last = min(blocks, net.cfg.depth - 1)
        used += sum(_numel(net.exit_gates[str(b)]) for b in range(net.cfg.n_enf, last + 1))
    bare = bb.pos_embed_z.numel() + bb.pos_embed_x.numel()
    return used + bare, used


def _inputs(net: BDTrackNet, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    c = net.cfg
    return (
        torch.randn(1, 3, c.template_size, c.template_size, device=device),
        torch.randn(1, 3, c.search_size, c.search_size, device=device),
    )


@torch.inference_mode()
def macs_at_depth(net: BDTrackNet, blocks: int) -> tuple[int, int]:
    """(exact MACs, thop-convention MACs) of one batch-1 forward running ``blocks`` blocks."""
    device = next(net.parameters()).device
    z, x = _inputs(net, device)
    thop = [0]

    def hook(m: nn.Module, inp: tuple, out: torch.Tensor) -> None:
        if isinstance(m, nn.Linear):
            thop[0] += out.numel() * m.in_features
        elif isinstance(m, nn.Conv2d):
            k = m.kernel_size[0] * m.kernel_size[1]
            thop[0] += out.numel() * (m.in_channels // m.groups) * k

    handles = [m.register_forward_hook(hook) for m in net.modules() if isinstance(m, (nn.Linear, nn.Conv2d))]
    try:
        with sdpa_kernel(SDPBackend.MATH), FlopCounterMode(display=False) as counter:
            net(z, x, policy=f"fixed:{blocks}")
    finally:
        for h in handles:
            h.remove()
    return counter.get_total_flops() // 2, thop[0]


@torch.inference_mode()
def latency_at_depth(net: BDTrackNet, blocks: int, runs: int = 30, warmup: int = 5) -> float:
    """Median ms of a batch-1 network forward (backbone to decoded box) running ``blocks`` blocks."""
    device = next(net.parameters()).device
    z, x = _inputs(net, device)
    policy = f"fixed:{blocks}"
    times = []
    for i in range(warmup + runs):
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        t0 = time.perf_counter()
        net(z, x, policy=policy)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        if i >= warmup:
            times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def exit_depths(net: BDTrackNet) -> list[int]:
    """Block counts a forward can end with: from the earliest exit to full depth."""
    first = net.cfg.n_enf if net.exit_gates is not None else net.cfg.depth
    return list(range(first, net.cfg.depth + 1))


def profile(net: BDTrackNet, latency: bool = True, runs: int = 30) -> list[DepthCost]:
    net = net.eval()
    costs = []
    for k in exit_depths(net):
        params, params_thop = params_at_depth(net, k)
        macs, macs_thop = macs_at_depth(net, k)
        lat = latency_at_depth(net, k, runs) if latency else None
        costs.append(DepthCost(k, params, params_thop, macs, macs_thop, lat))
    return costs

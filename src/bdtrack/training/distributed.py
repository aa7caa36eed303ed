"""Several processes, one per device: torchrun, DistributedDataParallel, global-batch BatchNorm.

Launch with ``torchrun --nproc-per-node N -m bdtrack train CONFIG ...`` (or ``python -m
torch.distributed.run``); each process reads ``RANK``, ``LOCAL_RANK`` and ``WORLD_SIZE`` from the
environment. Backends: NCCL on CUDA (process ``LOCAL_RANK`` uses ``cuda:LOCAL_RANK``), gloo on CPU.

Unused parameters. DEEM skips blocks per sample, so in a step some blocks (and, before
``deem_start_epoch``, the exit gates) receive no gradient. We wrap with ``find_unused_parameters=True``
whenever the model has gates: DDP then leaves the gradient of a parameter that no process used at
``None``, exactly as a single process would, so AdamW skips it (no weight decay, no moment update). A
"zero contribution" trick (adding 0·Σp to the loss) would hand such parameters a zero gradient instead,
which AdamW does *not* treat as "no gradient": it would decay them and update their moments, and the run
would differ from one process on the same global batch. Without DEEM every parameter is used in every step
and the search is turned off.

BatchNorm. The head's BatchNorm sees the whole global batch (``train.sync_bn``), as on the paper's single
GPU: :class:`torch.nn.SyncBatchNorm` on CUDA, :class:`GlobalBatchNorm2d` (an all-reduce of the sums) on
CPU, where SyncBatchNorm does not run.
"""

from __future__ import annotations

import datetime
import logging
import os
from dataclasses import dataclass, field

import torch
import torch.distributed as dist
from torch import nn

from bdtrack.utils.env import resolve_device

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DistInfo:
    """Where this process stands: rank, local rank, world size and its device."""

    rank: int = 0
    local_rank: int = 0
    world_size: int = 1
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def _env_int(name: str, default: int) -> int:
    value = os.environ.get(name, "")
    if value == "":
        return default
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"environment variable {name}={value!r} is not an integer") from None


def init_distributed(device: str = "auto", timeout_s: float = 1800.0) -> DistInfo:
    """Sets up this process: one device per process, a process group when ``WORLD_SIZE`` > 1.

    Args:
        device: ``auto``, ``cpu``, ``cuda`` or ``cuda:i``. Under torchrun with CUDA, ``cuda`` becomes
            ``cuda:LOCAL_RANK``.
        timeout_s: Collective timeout.
    """
    world = _env_int("WORLD_SIZE", 1)
    rank = _env_int("RANK", 0)
    local = _env_int("LOCAL_RANK", 0)
    dev = resolve_device(device)
    if world > 1 and dev.type == "cuda":
        if dev.index is not None and dev.index != local:
            log.warning("device %s asked for under torchrun; using cuda:%d (LOCAL_RANK)", dev, local)
        if local >= torch.cuda.device_count():
            raise ValueError(f"LOCAL_RANK={local} but only {torch.cuda.device_count()} CUDA device(s) are visible")
        dev = torch.device("cuda", local)
    if dev.type == "cuda":
        torch.cuda.set_device(dev)
    if world > 1 and not dist.is_initialized():
        backend = "nccl" if dev.type == "cuda" else "gloo"
        dist.init_process_group(backend=backend, timeout=datetime.timedelta(seconds=timeout_s))
        log.info("process group: backend %s, rank %d of %d, device %s", backend, rank, world, dev)
    return DistInfo(rank=rank, local_rank=local, world_size=world, device=dev)


def cleanup_distributed(finished: bool = False) -> None:
    """Leaves the process group. ``finished`` (the run ended normally): every process waits for the others
    first, so none tears Gloo down while another still talks to it (a rank was seen to abort in teardown
    under load when the other had already left); after an error nobody waits for a rank that may be gone."""
    if dist.is_available() and dist.is_initialized():
        if finished:
            dist.barrier()
        dist.destroy_process_group()


def all_reduce_sum(t: torch.Tensor) -> torch.Tensor:
    """Sum over processes (a copy; the input is left alone). Identity in one process."""
    if not (dist.is_available() and dist.is_initialized()) or dist.get_world_size() == 1:
        return t
    out = t.detach().clone()
    dist.all_reduce(out, op=dist.ReduceOp.SUM)
    return out


def all_reduce_mean(values: dict[str, float], device: torch.device) -> dict[str, float]:
    """Means of scalar stats over processes (for logging)."""
    if not (dist.is_available() and dist.is_initialized()) or dist.get_world_size() == 1 or not values:
        return values
    keys = sorted(values)
    t = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64, device=device)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    t /= dist.get_world_size()
    return dict(zip(keys, t.tolist(), strict=True))


def barrier() -> None:
    if dist.is_available() and dist.is_initialized():
        dist.barrier()


def broadcast_object(obj: object, src: int = 0) -> object:
    if not (dist.is_available() and dist.is_initialized()):
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=src)
    return box[0]


class _AllReduceSum(torch.autograd.Function):
    """Sum over processes whose backward sums the gradients over processes (each process's loss uses
    the global sum, so the gradient with respect to its local part is the sum of all those losses')."""

    @staticmethod
    def forward(ctx: object, t: torch.Tensor) -> torch.Tensor:
        out = t.clone()
        dist.all_reduce(out, op=dist.ReduceOp.SUM)
        return out

    @staticmethod
    def backward(ctx: object, grad: torch.Tensor) -> torch.Tensor:
        out = grad.clone()
        dist.all_reduce(out, op=dist.ReduceOp.SUM)
        return out


class GlobalBatchNorm2d(nn.BatchNorm2d):
    """BatchNorm2d whose training statistics come from the batches of all processes.

    Per-channel sums and sums of squares are added over processes with a differentiable all-reduce, so
    forward and backward equal one BatchNorm over the global batch. Same parameters and buffers as
    ``BatchNorm2d`` (checkpoints do not change). Outside training, or in one process, it is BatchNorm2d.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not (self.training and dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1):
            return super().forward(x)
        c = x.shape[1]
        xf = x.float()
        count = xf.new_full((1,), xf.numel() / c)
        packed = torch.cat([xf.sum(dim=(0, 2, 3)), (xf * xf).sum(dim=(0, 2, 3)), count])
        packed = _AllReduceSum.apply(packed)
        n = packed[-1]
        mean = packed[:c] / n
        var = (packed[c : 2 * c] / n - mean * mean).clamp_min(0)
        if self.track_running_stats:
            with torch.no_grad():
                self.num_batches_tracked.add_(1)
                m = self.momentum if self.momentum is not None else 1.0 / float(self.num_batches_tracked)
                self.running_mean.mul_(1 - m).add_(mean.detach(), alpha=m)
                self.running_var.mul_(1 - m).add_(var.detach() * (n / (n - 1).clamp_min(1)), alpha=m)
        y = (xf - mean.view(1, c, 1, 1)) * torch.rsqrt(var.view(1, c, 1, 1) + self.eps)
        if self.affine:
            y = y * self.weight.view(1, c, 1, 1) + self.bias.view(1, c, 1, 1)
        return y.to(x.dtype)


def convert_sync_batchnorm(module: nn.Module, device: torch.device) -> nn.Module:
    """BatchNorm → global-batch BatchNorm (SyncBatchNorm on CUDA, :class:`GlobalBatchNorm2d` on CPU)."""
    if device.type == "cuda":
        return nn.SyncBatchNorm.convert_sync_batchnorm(module)
    return _to_global_bn(module)


def _to_global_bn(module: nn.Module) -> nn.Module:
    if isinstance(module, nn.BatchNorm2d) and not isinstance(module, GlobalBatchNorm2d):
        new = GlobalBatchNorm2d(
            module.num_features, module.eps, module.momentum, module.affine, module.track_running_stats
        )
        new.load_state_dict(module.state_dict())
        new.train(module.training)
        return new
    for name, child in module.named_children():
        setattr(module, name, _to_global_bn(child))
    return module


def wrap_ddp(model: nn.Module, info: DistInfo, find_unused_parameters: bool) -> nn.Module:
    """DistributedDataParallel around ``model`` when there are several processes; else ``model``."""
    if not info.distributed:
        return model
    from torch.nn.parallel import DistributedDataParallel

    ids = [info.device.index] if info.device.type == "cuda" else None
    return DistributedDataParallel(model, device_ids=ids, find_unused_parameters=find_unused_parameters)

"""Training throughput on this machine: samples/s of the whole optimisation step.

Not a test: it prints numbers and never fails on them. A step is what ``bdtrack train`` runs
(:meth:`bdtrack.training.loop.Trainer.run_step`): MBRV blur and normalisation, the clean pass (and with
MBRV the blurred pass at the same depth), the losses, backward, gradient clipping and AdamW. Batches are
random crops in the data contract, so data loading is not part of the figure (the loader runs in its
own worker processes during training).

Rows: the CPU preset (``cpu_small``: DeiT-tiny architecture, 64/128 px) and the full-size model
(``bdtrack_deit_tiny``, 128/256 px, and its full-depth ``baseline_deit_tiny``), MBRV off/on, fp32 and
bf16 autocast. With fresh exit gates (e ≈ 0.5) DEEM exits every sample after n_enf + 1 blocks; the
"blocks" column says how many ran.

    python benchmarks/train_throughput.py                 # all rows, batch 16
    python benchmarks/train_throughput.py --presets cpu_small --steps 10 --json
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from bdtrack.models import build_model
from bdtrack.training.actor import BDTrackActor, TrainingModel
from bdtrack.training.config import load_run_config
from bdtrack.training.distributed import DistInfo
from bdtrack.training.loop import Trainer
from bdtrack.training.optim import build_optimizer, build_scaler, build_scheduler
from bdtrack.utils.env import environment_info


def random_batch(b: int, template: int, search: int, g: torch.Generator) -> dict[str, torch.Tensor]:
    wh = 0.2 + 0.2 * torch.rand(b, 2, generator=g)
    xy = 0.5 - wh / 2 + 0.1 * (torch.rand(b, 2, generator=g) - 0.5)
    return {
        "template": torch.rand(b, 3, template, template, generator=g),
        "search": torch.rand(b, 3, search, search, generator=g),
        "template_box": torch.tensor([[0.25, 0.25, 0.5, 0.5]]).repeat(b, 1),
        "search_box": torch.cat([xy, wh], dim=1),
    }


def measure(preset: str, mbrv: bool, amp: str, batch: int, steps: int, warmup: int) -> dict[str, object]:
    cfg = load_run_config(
        preset, [f"train.mbrv={str(mbrv).lower()}", f"train.amp={amp}", f"train.batch_size={batch}", "train.device=cpu"]
    )
    info = DistInfo(device=torch.device("cpu"))
    torch.manual_seed(0)
    net = build_model(cfg.model)
    opt = build_optimizer(net, cfg.train)
    trainer = Trainer(
        cfg,
        net,
        TrainingModel(net),
        BDTrackActor(cfg.train, cfg.model),
        opt,
        build_scheduler(opt, cfg.train),
        build_scaler(amp, info.device),
        lambda e, s: iter(()),
        info,
    )
    g = torch.Generator().manual_seed(0)
    batches = [random_batch(batch, cfg.model.template_size, cfg.model.search_size, g) for _ in range(2)]
    times, blocks = [], []
    for i in range(warmup + steps):
        t0 = time.perf_counter()
        stats = trainer.run_step(batches[i % 2])
        dt = time.perf_counter() - t0
        trainer.global_step += 1
        if i >= warmup:
            times.append(dt)
            blocks.append(float(stats["exit_layer"]))
    times.sort()
    median = times[len(times) // 2]
    return {
        "preset": preset,
        "model": f"d{cfg.model.embed_dim} x{cfg.model.depth}, {cfg.model.template_size}/{cfg.model.search_size} px",
        "mbrv": mbrv,
        "amp": amp,
        "batch": batch,
        "blocks": sum(blocks) / len(blocks),
        "step_s": median,
        "samples_per_s": batch / median,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--presets", nargs="+", default=["cpu_small", "bdtrack_deit_tiny", "baseline_deit_tiny"])
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--steps", type=int, default=5, help="timed steps per row (median reported)")
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    rows = []
    for preset in args.presets:
        for mbrv in (False, True):
            for amp in ("none", "bf16"):
                rows.append(measure(preset, mbrv, amp, args.batch, args.steps, args.warmup))
                r = rows[-1]
                if not args.json:
                    print(
                        f"{r['preset']:<20} {r['model']:<24} mbrv={'on ' if mbrv else 'off'} "
                        f"{'fp32' if amp == 'none' else amp:<5} blocks {r['blocks']:4.1f}  "
                        f"{r['step_s']:6.3f} s/step  {r['samples_per_s']:7.1f} samples/s",
                        flush=True,
                    )
    env = environment_info()
    if args.json:
        print(json.dumps({"rows": rows, "threads": torch.get_num_threads(), "environment": env}, indent=2))
    else:
        print(
            f"batch {args.batch}, {torch.get_num_threads()} threads, torch {env['torch']}, {env['processor']}, "
            f"median of {args.steps} steps after {args.warmup} warm-up steps"
        )


if __name__ == "__main__":
    main()

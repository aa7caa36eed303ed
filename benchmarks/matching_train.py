"""Trains the matching head (bdtrack.models.matching) on training pairs over the frozen Lite0 stride-8 stem.

    python benchmarks/matching_train.py OUT --data uav123=SYNTH_TRAIN --data coco=STILLS:train2017:3.0 \
        --steps 1500 --batch 32 --threads 1

One pass over ``steps`` batches of the project's pair sampler (bdtrack.data.sampler: 128-px templates at
factor 2, 256-px search crops at factor 4 with the usual centre and scale jitter, simulated frame borders
on half of the crops). Losses per pair, at the true centre's cell: CenterNet's focal loss on a Gaussian
(σ = 1 cell) over the score map, L1 on the sub-cell offset, L1 on the log size change against a box of
the template's aspect and 8 × 8 cells' area. AdamW 1e-3, cosine to 1e-5 after 100 warm-up steps.
``OUT/checkpoint.pt`` every 50 steps; a rerun resumes there (each step's pairs come from (seed, step), so
a resumed run sees the pairs an uninterrupted one would). ``OUT/matching.pt`` holds the final weights;
``--init`` starts from another run's.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import torch
import torch.nn.functional as F

from bdtrack.data.config import DataConfig, DatasetEntry
from bdtrack.data.sampler import build_loader
from bdtrack.models.efficientnet import LITE_MEAN, LITE_STD, EfficientNetLiteFeatures
from bdtrack.models.matching import REF_CELLS, MatchingHead


def entry(text: str) -> DatasetEntry:
    name, _, rest = text.partition("=")
    root, split, weight = (rest.split(":") + ["", ""])[:3]
    return DatasetEntry(name=name, root=root, split=split, weight=float(weight or 1.0))


def targets(boxes: torch.Tensor, template_boxes: torch.Tensor, n: int) -> dict[str, torch.Tensor]:
    """Per pair: the true centre's cell, its sub-cell offset, the log size change and the ref size."""
    cx = (boxes[:, 0] + boxes[:, 2] / 2) * n
    cy = (boxes[:, 1] + boxes[:, 3] / 2) * n
    ix = cx.floor().clamp(0, n - 1)
    iy = cy.floor().clamp(0, n - 1)
    aspect = template_boxes[:, 2] / template_boxes[:, 3]
    ref = torch.stack([REF_CELLS * aspect.sqrt(), REF_CELLS / aspect.sqrt()], dim=1)
    size = torch.log(torch.stack([boxes[:, 2], boxes[:, 3]], dim=1) * n / ref)
    return {
        "cx": cx,
        "cy": cy,
        "ix": ix.long(),
        "iy": iy.long(),
        "offset": torch.stack([cx - ix, cy - iy], 1),
        "size": size,
        "ref": ref,
    }


def losses(out: dict[str, torch.Tensor], t: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    logits = out["score"]
    b, h, w = logits.shape
    ys = torch.arange(h, dtype=logits.dtype)[None, :, None] + 0.5
    xs = torch.arange(w, dtype=logits.dtype)[None, None, :] + 0.5
    gauss = torch.exp(-((xs - t["cx"][:, None, None]) ** 2 + (ys - t["cy"][:, None, None]) ** 2) / 2.0)
    pos = torch.zeros_like(gauss, dtype=torch.bool)
    pos[torch.arange(b), t["iy"], t["ix"]] = True
    p = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
    focal = -(pos * (1 - p) ** 2 * p.log() + (~pos) * (1 - gauss) ** 4 * p**2 * (1 - p).log()).sum() / b
    at = (torch.arange(b), slice(None), t["iy"], t["ix"])
    offset = F.l1_loss(out["offset"][at], t["offset"])
    size = F.l1_loss(out["size"][at], t["size"])
    return {"focal": focal, "offset": offset, "size": size, "total": focal + offset + size}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path)
    ap.add_argument("--data", action="append", required=True, help="NAME=ROOT[:SPLIT[:WEIGHT]]")
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--parts", type=int, default=4)
    ap.add_argument("--width", type=int, default=48)
    ap.add_argument("--scales", default="1.0", help="comma-separated scales of the whole-target kernel")
    ap.add_argument("--border-prob", type=float, default=0.5)
    ap.add_argument("--init", help="start from the head of this matching.pt (its parts, width and scales)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--bf16-stem", action="store_true", help="the frozen stem under bf16 autocast")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    cfg = DataConfig(
        datasets=tuple(entry(d) for d in args.data),
        samples_per_epoch=args.steps * args.batch,
        max_gap=100,
        template_size=128,
        search_size=256,
        crop_mode="exact",
        border_prob=args.border_prob,
        num_workers=1,
        seed=args.seed,
        patch_size=8,
    )
    stem = EfficientNetLiteFeatures(stride=8)
    stem.load_lite0()
    stem.eval().requires_grad_(False)
    mean = torch.tensor(LITE_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(LITE_STD).view(1, 3, 1, 1)
    scales = tuple(float(v) for v in args.scales.split(","))
    head = MatchingHead(parts=args.parts, width=args.width, scales=scales)
    if args.init:
        state = torch.load(args.init, weights_only=True)
        if (state["parts"], state["width"], tuple(state["scales"])) != (args.parts, args.width, scales):
            raise SystemExit(
                f"--init {args.init} has parts/width/scales {state['parts']}/{state['width']}/"
                f"{state['scales']}, not {args.parts}/{args.width}/{scales}"
            )
        head.load_state_dict(state["head"])
    opt = torch.optim.AdamW(head.parameters(), lr=args.lr, weight_decay=1e-4)

    def lr_at(step: int) -> float:
        if step < 100:
            return args.lr * (step + 1) / 100
        return 1e-5 + 0.5 * (args.lr - 1e-5) * (1 + math.cos(math.pi * (step - 100) / max(1, args.steps - 100)))

    start = 0
    ckpt = args.out / "checkpoint.pt"
    settings = {k: str(v) for k, v in vars(args).items() if k not in ("out", "threads")}
    if ckpt.exists():
        state = torch.load(ckpt, weights_only=True)
        if state["settings"] != settings:
            raise SystemExit(f"{ckpt} was made with {state['settings']}, not {settings}")
        head.load_state_dict(state["head"])
        opt.load_state_dict(state["opt"])
        start = int(state["step"])
    loader = build_loader(cfg, batch_size=args.batch, skip_batches=start)
    log = (args.out / "log.jsonl").open("a")
    t0 = time.time()
    step = start
    for batch in loader:
        if step >= args.steps:
            break
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=args.bf16_stem):
            ft = stem((batch["template"] - mean) / std).float()
            fs = stem((batch["search"] - mean) / std).float()
        t = targets(batch["search_box"], batch["template_box"], fs.shape[-1])
        head.train()
        maps = head.inputs(fs, head.template_kernels(ft, batch["template_box"]), t["ref"])
        loss = losses(head(maps), t)
        for group in opt.param_groups:
            group["lr"] = lr_at(step)
        opt.zero_grad()
        loss["total"].backward()
        torch.nn.utils.clip_grad_norm_(head.parameters(), 1.0)
        opt.step()
        step += 1
        row = {
            "step": step,
            **{k: round(float(v.detach()), 4) for k, v in loss.items()},
            "s": round(time.time() - t0, 1),
        }
        log.write(json.dumps(row) + "\n")
        if step % 10 == 0:
            log.flush()
            print(row, flush=True)
        if step % 50 == 0 or step == args.steps:
            torch.save(
                {
                    "head": head.state_dict(),
                    "opt": opt.state_dict(),
                    "step": step,
                    "settings": settings,
                    "parts": args.parts,
                    "width": args.width,
                    "scales": scales,
                },
                ckpt.with_suffix(".tmp"),
            )
            ckpt.with_suffix(".tmp").replace(ckpt)
    torch.save(
        {"head": head.state_dict(), "parts": args.parts, "width": args.width, "scales": scales},
        args.out / "matching.pt",
    )


if __name__ == "__main__":
    main()

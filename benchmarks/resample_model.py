"""A bdtrack model carried to other crop sizes: the start of a training stage at a new resolution.

The position embeddings of the template and search grids are resampled bicubically to the new grids
(as the ImageNet loader does for a pretrained ViT); the exit gates' per-token weights (template tokens,
then search tokens) are resampled the same way and scaled by old/new token count, so that a gate's
logit on a smooth input is unchanged; every other tensor is copied and must have the same shape in the
new model (the stem, the blocks and the convolutional head do not depend on the crop size). The result
is a bdtrack weights file for ``bdtrack train --init-from``.

Usage: python benchmarks/resample_model.py CHECKPOINT --template-size 128 --search-size 256 --out NEW.safetensors
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math

import torch

from bdtrack.models import build_model
from bdtrack.models.checkpoint import config_from_checkpoint, load_state, read_checkpoint, save_model
from bdtrack.models.pretrained import resample_pos_embed

log = logging.getLogger("resample_model")
POSITIONS = {"backbone.pos_embed_z": "num_template_tokens", "backbone.pos_embed_x": "num_search_tokens"}


def resample_gate(weight: torch.Tensor, old_grids: tuple[int, int], new_grids: tuple[int, int]) -> torch.Tensor:
    """(1, Kz + Kx) gate weights on the old grids → the new grids, each part resampled, sum kept."""
    kz = old_grids[0] ** 2
    parts = [weight[:, :kz], weight[:, kz:]]
    out = []
    for part, old, new in zip(parts, old_grids, new_grids, strict=True):
        grid = resample_pos_embed(part.reshape(1, old * old, 1), new, num_prefix=0)
        out.append(grid.reshape(1, new * new) * (old * old) / (new * new))
    return torch.cat(out, dim=1)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", help="bdtrack weights or training checkpoint")
    p.add_argument("--template-size", type=int, required=True)
    p.add_argument("--search-size", type=int, required=True)
    p.add_argument("--out", required=True, help="new weights (.safetensors or .pt)")
    args = p.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    state, cfg_dict, _ = read_checkpoint(args.checkpoint)
    old = config_from_checkpoint(cfg_dict, args.checkpoint, None)
    new = dataclasses.replace(old, template_size=args.template_size, search_size=args.search_size)
    net = build_model(new)
    for key, count in POSITIONS.items():
        side = math.isqrt(getattr(new, count))
        before = state[key].shape[1]
        state[key] = resample_pos_embed(state[key], side, num_prefix=0)
        log.info("%s: %d positions resampled to %d×%d", key, before, side, side)
    old_grids = (math.isqrt(old.num_template_tokens), math.isqrt(old.num_search_tokens))
    new_grids = (math.isqrt(new.num_template_tokens), math.isqrt(new.num_search_tokens))
    for key in [k for k in state if k.startswith("exit_gates.") and k.endswith(".fc.weight")]:
        state[key] = resample_gate(state[key], old_grids, new_grids)
    log.info("exit gates: per-token weights resampled from %s to %s grids", old_grids, new_grids)
    load_state(net, state, args.checkpoint, strict=True)
    save_model(net, args.out, extra_metadata={"resampled_from": str(args.checkpoint)})
    log.info("wrote %s (template %d, search %d)", args.out, new.template_size, new.search_size)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

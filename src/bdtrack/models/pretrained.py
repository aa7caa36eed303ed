"""ImageNet weights for the backbone from a local file.

Formats: timm/DeiT ``.pth`` (bare, or wrapped in ``model`` / ``state_dict``), ``.safetensors``, and the
Google AugReg ``.npz`` of ViT-tiny (big_vision/jax names). Keys may carry a ``backbone.`` prefix. The
classifier head, cls/distillation tokens and the 197-entry ``pos_embed`` are not used by the tracker:
with ``pos_embed_init=interpolate`` the pretrained grid (without its prefix tokens) is resampled
bicubically to the template and search grids, as OSTrack does; otherwise the template/search position
embeddings stay at zero, as AVTrack.
"""

from __future__ import annotations

import logging
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from bdtrack.models.bdtrack import BDTrackNet

log = logging.getLogger(__name__)

_UNUSED = ("cls_token", "dist_token", "reg_token", "head.", "head_dist.", "fc_norm.", "pre_logits.")


class PretrainedError(ValueError):
    """A pretrained file that cannot be read or does not fit the backbone."""


@dataclass
class LoadReport:
    """Which backbone keys were loaded, which the file lacked, which it had that the backbone does not."""

    loaded: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    unexpected: list[str] = field(default_factory=list)
    ignored: list[str] = field(default_factory=list)


def read_pretrained(path: str | Path) -> dict[str, torch.Tensor]:
    """A timm-named backbone state dict from a ``.pth``/``.pt``, ``.safetensors`` or ``.npz`` file."""
    path = Path(path)
    if not path.is_file():
        raise PretrainedError(f"pretrained weights {str(path)!r} do not exist")
    if path.suffix == ".npz":
        try:
            with np.load(path) as data:
                arrays = {k: data[k] for k in data.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:  # not an npz, or pickled objects
            raise PretrainedError(f"pretrained weights {str(path)!r} cannot be read as .npz: {err}") from None
        return _from_augreg(arrays, path)
    if path.suffix == ".safetensors":
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        try:
            state = load_file(str(path))
        except (SafetensorError, OSError, ValueError) as err:
            raise PretrainedError(f"pretrained weights {str(path)!r} cannot be read as safetensors: {err}") from None
    else:
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as err:  # torch raises several types for a non-checkpoint file
            raise PretrainedError(f"pretrained weights {str(path)!r} cannot be read: {err}") from None
        for wrapper in ("model", "state_dict", "module"):
            if isinstance(state, dict) and wrapper in state and isinstance(state[wrapper], dict):
                state = state[wrapper]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise PretrainedError(f"pretrained weights {str(path)!r} are not a state dict of tensors")
    return {k.removeprefix("module.").removeprefix("backbone."): v for k, v in state.items()}


def _from_augreg(npz: dict[str, np.ndarray], path: Path) -> dict[str, torch.Tensor]:
    """big_vision / AugReg names → timm names (the q/k/v kernels are joined into one qkv projection)."""

    def t(a: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(a))

    if "embedding/kernel" not in npz:
        raise PretrainedError(f"{str(path)!r} is not an AugReg ViT .npz (no 'embedding/kernel')")
    out = {
        "patch_embed.proj.weight": t(npz["embedding/kernel"].transpose(3, 2, 0, 1)),
        "patch_embed.proj.bias": t(npz["embedding/bias"]),
        "norm.weight": t(npz["Transformer/encoder_norm/scale"]),
        "norm.bias": t(npz["Transformer/encoder_norm/bias"]),
    }
    if "Transformer/posembed_input/pos_embedding" in npz:
        out["pos_embed"] = t(npz["Transformer/posembed_input/pos_embedding"])
    if "cls" in npz:
        out["cls_token"] = t(npz["cls"])
    i = 0
    while f"Transformer/encoderblock_{i}/LayerNorm_0/scale" in npz:
        p = f"Transformer/encoderblock_{i}/"
        b = f"blocks.{i}."
        att = p + "MultiHeadDotProductAttention_1/"
        mlp = p + "MlpBlock_3/"
        d = npz[att + "query/kernel"].shape[0]
        out[b + "norm1.weight"] = t(npz[p + "LayerNorm_0/scale"])
        out[b + "norm1.bias"] = t(npz[p + "LayerNorm_0/bias"])
        out[b + "norm2.weight"] = t(npz[p + "LayerNorm_2/scale"])
        out[b + "norm2.bias"] = t(npz[p + "LayerNorm_2/bias"])
        # Kernels are (in, heads, head_dim); torch Linear weights are (out, in).
        out[b + "attn.qkv.weight"] = t(
            np.concatenate([npz[att + f"{n}/kernel"].reshape(d, -1).T for n in ("query", "key", "value")])
        )
        out[b + "attn.qkv.bias"] = t(
            np.concatenate([npz[att + f"{n}/bias"].reshape(-1) for n in ("query", "key", "value")])
        )
        out[b + "attn.proj.weight"] = t(npz[att + "out/kernel"].reshape(-1, d).T)
        out[b + "attn.proj.bias"] = t(npz[att + "out/bias"])
        out[b + "mlp.fc1.weight"] = t(npz[mlp + "Dense_0/kernel"].T)
        out[b + "mlp.fc1.bias"] = t(npz[mlp + "Dense_0/bias"])
        out[b + "mlp.fc2.weight"] = t(npz[mlp + "Dense_1/kernel"].T)
        out[b + "mlp.fc2.bias"] = t(npz[mlp + "Dense_1/bias"])
        i += 1
    return out


def resample_pos_embed(pos_embed: torch.Tensor, grid: int, num_prefix: int | None = None) -> torch.Tensor:
    """(1, P + n², d) pretrained position embeddings → (1, grid², d), bicubic, prefix tokens dropped."""
    n_total = pos_embed.shape[1]
    if num_prefix is None:
        side = math.isqrt(n_total)
        num_prefix = n_total - side * side
    patches = pos_embed[:, num_prefix:]
    side = math.isqrt(patches.shape[1])
    if side * side != patches.shape[1]:
        raise PretrainedError(f"pos_embed with {n_total} entries is not a square grid plus prefix tokens")
    d = patches.shape[2]
    img = patches.reshape(1, side, side, d).permute(0, 3, 1, 2).float()
    img = F.interpolate(img, size=(grid, grid), mode="bicubic", align_corners=False)
    return img.permute(0, 2, 3, 1).reshape(1, grid * grid, d)


def load_pretrained_backbone(net: BDTrackNet, path: str | Path) -> LoadReport:
    """Loads ImageNet weights into ``net.backbone`` and reports missing and unexpected keys.

    Raises:
        PretrainedError: on an unreadable file or a tensor whose shape does not fit.
    """
    state = read_pretrained(path)
    backbone = net.backbone
    own = backbone.state_dict()
    report = LoadReport()
    to_load: dict[str, torch.Tensor] = {}
    for key, value in state.items():
        if key == "pos_embed":
            if net.cfg.pos_embed_init == "interpolate":
                z_grid = math.isqrt(net.cfg.num_template_tokens)
                x_grid = math.isqrt(net.cfg.num_search_tokens)
                to_load["pos_embed_z"] = resample_pos_embed(value, z_grid)
                to_load["pos_embed_x"] = resample_pos_embed(value, x_grid)
            report.ignored.append(key)
        elif key.startswith(_UNUSED):
            report.ignored.append(key)
        elif key in own:
            if own[key].shape != value.shape:
                raise PretrainedError(
                    f"pretrained weights {str(path)!r}: {key} has shape {tuple(value.shape)}, "
                    f"the backbone expects {tuple(own[key].shape)}"
                )
            to_load[key] = value
        else:
            report.unexpected.append(key)
    backbone.load_state_dict({k: v.to(own[k].dtype) for k, v in to_load.items()}, strict=False)
    report.loaded = sorted(to_load)
    report.missing = sorted(set(own) - set(to_load))
    log.info(
        "pretrained %s: loaded %d tensors; missing %s; unexpected %s",
        path,
        len(to_load),
        report.missing,
        report.unexpected,
    )
    return report

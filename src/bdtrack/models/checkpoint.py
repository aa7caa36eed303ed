"""Model checkpoints: our own format, the bundled model, and OSTrack/AVTrack ``.pth.tar`` files.

Our format holds the weights, the model config and the package version:

* ``.safetensors``: the state dict as tensors; config and version in the string metadata
  (``format=bdtrack``, ``bdtrack_version``, ``model_config`` as JSON, and ``track_config`` as JSON when
  the weights carry tracking defaults, :attr:`BDTrackNet.track_defaults`);
* ``.pt``: ``{"format": "bdtrack", "bdtrack_version", "model_config": {...}, "state_dict": {...}}``,
  read with ``torch.load(weights_only=True)``. Training checkpoints use the same keys plus the optimiser
  and loop state, so they load here too.

OSTrack-lineage checkpoints (a pickled dict with ``net`` and a pickled ``settings`` object) can only be
read by unpickling, which runs code from the file: that needs ``trust_pickle=True``.
"""

from __future__ import annotations

import io
import json
import logging
import pickle
import re
import types
from pathlib import Path
from typing import Any

import torch

from bdtrack._version import __version__
from bdtrack.config import ConfigError, ModelConfig, check_track_defaults, from_dict, to_dict
from bdtrack.models import build_model, model_config
from bdtrack.models.bdtrack import BDTrackNet
from bdtrack.models.run_folder import CHECKPOINT_DIR, latest_checkpoint
from bdtrack.utils.io import atomic_write

log = logging.getLogger(__name__)

BUNDLED_WEIGHTS = Path(__file__).parents[1] / "assets" / "bdtrack_lite0.safetensors"

# The metadata key of the tracking defaults that travel with the weights (a JSON object of TrackConfig fields).
TRACK_CONFIG_KEY = "track_config"

# Fields that change parameter shapes or meaning; a checkpoint and a config must agree on them.
_ARCH_FIELDS = (
    "embed_dim",
    "depth",
    "num_heads",
    "mlp_ratio",
    "patch_size",
    "qkv_bias",
    "template_size",
    "search_size",
    "deem",
    "n_enf",
    "head_channels",
    "stem",
)


class CheckpointError(ValueError):
    """A checkpoint file that cannot be read or does not fit the model; the message names the file."""


def save_model(
    net: BDTrackNet, path: str | Path, half: bool = False, extra_metadata: dict[str, str] | None = None
) -> Path:
    """Writes the network in our format (``.safetensors`` or ``.pt``), atomically.

    Args:
        net: The network.
        path: Target file; the suffix picks the format.
        half: Store floating-point tensors as float16 (for shipping; loading casts back to float32).
        extra_metadata: More string metadata (for example the command that trained the weights).
    """
    path = Path(path)
    state = {k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}
    if half:
        state = {k: v.half() if v.is_floating_point() else v for k, v in state.items()}
    meta = {
        "format": "bdtrack",
        "bdtrack_version": __version__,
        "model_config": json.dumps(to_dict(net.cfg)),
        **(extra_metadata or {}),
    }
    if net.track_defaults:
        meta[TRACK_CONFIG_KEY] = json.dumps(net.track_defaults, sort_keys=True)
    if path.suffix == ".safetensors":
        from safetensors.torch import save

        # Serialised in memory and written by us: safetensors' own file writer leaves a 0600 file.
        data = save(state, metadata=meta)
        atomic_write(path, lambda f: f.write(data))
    elif path.suffix in (".pt", ".pth"):
        payload = {
            **{k: v for k, v in meta.items() if k != "model_config"},
            "model_config": to_dict(net.cfg),
            "state_dict": state,
        }
        atomic_write(path, lambda f: torch.save(payload, f))
    else:
        raise CheckpointError(f"checkpoint path {str(path)!r} must end in .safetensors or .pt")
    return path


def read_checkpoint(
    path: str | Path, trust_pickle: bool = False
) -> tuple[dict[str, torch.Tensor], dict[str, Any] | None, dict[str, str]]:
    """Reads a file into (state dict, model config as a dict or None, metadata).

    Our formats keep our key names. OSTrack/AVTrack files are read only with ``trust_pickle`` and come
    back with their own key names (see :func:`map_ostrack_keys`).
    """
    path = resolve_weights(path)
    if path.suffix == ".safetensors":
        from safetensors import SafetensorError
        from safetensors.torch import load_file, safe_open

        try:
            with safe_open(str(path), "pt") as f:
                meta = dict(f.metadata() or {})
            state = load_file(str(path))
        except (SafetensorError, OSError, ValueError) as err:
            raise CheckpointError(f"checkpoint {str(path)!r} is not a readable safetensors file: {err}") from None
        cfg = None
        if "model_config" in meta:
            try:
                cfg = json.loads(meta["model_config"])
            except json.JSONDecodeError as err:
                raise CheckpointError(
                    f"checkpoint {str(path)!r}: its model_config metadata is not JSON ({err})"
                ) from None
            if not isinstance(cfg, dict):
                raise CheckpointError(f"checkpoint {str(path)!r}: its model_config metadata is not a JSON object")
        return state, cfg, meta
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, AttributeError, EOFError, ValueError) as err:
        if not trust_pickle:
            raise CheckpointError(
                f"checkpoint {str(path)!r} cannot be read with weights_only=True ({type(err).__name__}); "
                "if it is an OSTrack/AVTrack .pth.tar you trust, pass --trust-pickle (trust_pickle=True): "
                "unpickling runs code from the file"
            ) from None
        obj = _load_pickled(path)
    if not isinstance(obj, dict):
        raise CheckpointError(f"checkpoint {str(path)!r} holds a {type(obj).__name__}, not a dict")
    if obj.get("format") in ("bdtrack", "bdtrack-train"):
        state, cfg = obj.get("state_dict"), obj.get("model_config")
        if not isinstance(state, dict) or not all(
            isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
        ):
            what = (
                "no state_dict"
                if state is None
                else f"a state_dict that is not a dict of tensors ({type(state).__name__})"
            )
            raise CheckpointError(f"checkpoint {str(path)!r} says format {obj['format']!r} but holds {what}")
        if cfg is not None and not isinstance(cfg, dict):
            raise CheckpointError(
                f"checkpoint {str(path)!r}: its model_config is a {type(cfg).__name__}, not a mapping"
            )
        meta = {k: str(v) for k, v in obj.items() if isinstance(v, (str, int, float))}
        return state, cfg, meta
    if "net" in obj and isinstance(obj["net"], dict):
        return map_ostrack_keys(obj["net"]), None, {"format": "ostrack", "net_type": str(obj.get("net_type"))}
    if all(isinstance(v, torch.Tensor) for v in obj.values()):
        return obj, None, {"format": "state_dict"}
    raise CheckpointError(f"checkpoint {str(path)!r} has keys {sorted(obj)[:8]} and no model weights")


def resolve_weights(path: str | Path) -> Path:
    """A checkpoint file; a training run folder stands for its newest readable checkpoint."""
    path = Path(path)
    if path.is_dir():
        latest = latest_checkpoint(path)
        if latest is None:
            raise CheckpointError(
                f"weights {str(path)!r} is a folder without a readable checkpoint in {CHECKPOINT_DIR}/: pass a "
                ".safetensors or .pt file, or a training run folder that has checkpoints"
            )
        log.info("weights %s is a run folder: using its newest checkpoint %s", path, latest.name)
        return latest
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    return path


def check_finite(state: dict[str, torch.Tensor], path: str | Path) -> None:
    """Refuses weights with NaN or infinite values (a diverged run): such a network tracks nothing."""
    bad = [k for k, v in state.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if bad:
        raise CheckpointError(
            f"checkpoint {str(path)!r} has NaN or infinite weights in {len(bad)} tensors ({', '.join(bad[:4])}"
            f"{' …' if len(bad) > 4 else ''}); it cannot track (a diverged training run?)"
        )


class _StandIn:
    """Replaces classes a pickled checkpoint names but this environment lacks (OSTrack's settings)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        pass

    def __setstate__(self, state: Any) -> None:
        if isinstance(state, dict):
            self.__dict__.update(state)


class _LenientUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        try:
            return super().find_class(module, name)
        except (ImportError, AttributeError):
            log.debug("pickled class %s.%s is not importable; using a stand-in", module, name)
            return type(name, (_StandIn,), {"__module__": module})


_lenient_pickle = types.ModuleType("_bdtrack_lenient_pickle")
_lenient_pickle.Unpickler = _LenientUnpickler  # type: ignore[attr-defined]
_lenient_pickle.load = lambda f, **kw: _LenientUnpickler(f, **kw).load()  # type: ignore[attr-defined]
_lenient_pickle.__dict__["dumps"] = pickle.dumps


def _load_pickled(path: Path) -> Any:
    with open(path, "rb") as f:
        data = f.read()
    return torch.load(io.BytesIO(data), map_location="cpu", weights_only=False, pickle_module=_lenient_pickle)


_GATE_KEY = re.compile(r"^backbone\.blocks\.(\d+)\.active_score_module\.(weight|bias)$")
_DROPPED_PREFIXES = ("backbone.cls_token", "backbone.pos_embed", "backbone.head.", "global_stat_x.")


def map_ostrack_keys(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """OSTrack/AVTrack names → ours: AVTrack's per-block ``active_score_module`` becomes the exit gate
    of that block; the unused cls token and 197-entry pos embed, and AVTrack's MI critic, are dropped."""
    out: dict[str, torch.Tensor] = {}
    for key, value in state.items():
        key = key.removeprefix("module.")
        m = _GATE_KEY.match(key)
        if m:
            out[f"exit_gates.{m.group(1)}.fc.{m.group(2)}"] = value
        elif key == "backbone.pos_embed_z" or key == "backbone.pos_embed_x" or not key.startswith(_DROPPED_PREFIXES):
            out[key] = value
    return out


def config_from_checkpoint(
    cfg_dict: dict[str, Any] | None, path: str | Path, requested: ModelConfig | None
) -> ModelConfig:
    """The model config to build: the file's, checked against an explicitly requested one."""
    if cfg_dict is None:
        return requested or ModelConfig()
    saved = from_dict(ModelConfig, cfg_dict, where=f"model config in {path}")
    if requested is not None:
        diffs = [
            f"{f}={getattr(saved, f)!r} (config asks {getattr(requested, f)!r})"
            for f in _ARCH_FIELDS
            if getattr(saved, f) != getattr(requested, f)
        ]
        if diffs:
            raise CheckpointError(f"checkpoint {str(path)!r} does not match the config: " + ", ".join(diffs))
        # Inference-time fields (exit ε, λ, attention path) come from the requested config.
        return requested
    return saved


def load_state(
    net: BDTrackNet, state: dict[str, torch.Tensor], path: str | Path, strict: bool = True
) -> tuple[list[str], list[str]]:
    """Loads weights, raising a CheckpointError that lists wrong shapes and (when strict) missing keys,
    or that says no key matched at all (not strict) or that the weights are not finite."""
    own = net.state_dict()
    wrong = [
        f"{k}: file {tuple(v.shape)} vs model {tuple(own[k].shape)}"
        for k, v in state.items()
        if k in own and own[k].shape != v.shape
    ]
    if wrong:
        raise CheckpointError(
            f"checkpoint {str(path)!r} does not match the model: "
            + "; ".join(wrong[:6])
            + (f" (+{len(wrong) - 6} more)" if len(wrong) > 6 else "")
        )
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if strict and (missing or unexpected):
        raise CheckpointError(
            f"checkpoint {str(path)!r} does not match the model: missing {missing[:6]}"
            f"{' …' if len(missing) > 6 else ''}, unexpected {unexpected[:6]}{' …' if len(unexpected) > 6 else ''}"
        )
    if not set(state) & set(own):
        raise CheckpointError(
            f"checkpoint {str(path)!r} has none of the model's {len(own)} weights (its keys: "
            f"{sorted(state)[:4]}{' …' if len(state) > 4 else ''}): loading it would leave the network untrained"
        )
    check_finite({k: v for k, v in state.items() if k in own}, path)
    cast = {k: v.to(own[k].dtype) if v.is_floating_point() else v for k, v in state.items() if k in own}
    net.load_state_dict(cast, strict=False)
    return missing, unexpected


def read_track_defaults(meta: dict[str, str], path: str | Path) -> dict[str, Any]:
    """The tracking defaults in a checkpoint's metadata ({} when it has none), checked against TrackConfig."""
    text = meta.get(TRACK_CONFIG_KEY)
    if text is None:
        return {}
    source = f"checkpoint {str(path)!r} ({TRACK_CONFIG_KEY} metadata)"
    try:
        defaults = json.loads(text)
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{source} is not JSON ({err})") from None
    try:
        return check_track_defaults(defaults, source)
    except ConfigError as err:
        raise CheckpointError(str(err)) from None


def load_model(
    weights: str | Path | None = None,
    model: str | ModelConfig = "bdtrack_deit_tiny",
    trust_pickle: bool = False,
    config: ModelConfig | None = None,
) -> BDTrackNet:
    """Builds a network and loads ``weights`` into it.

    Args:
        weights: A checkpoint, or a training run folder (its newest checkpoint); None takes the bundled
            model when the package has one, else an untrained network (with a warning).
        model: Preset name or config used when the file carries no config.
        trust_pickle: Allow unpickling OSTrack/AVTrack ``.pth.tar`` files.
        config: An explicit config; the file's config must agree with it on the architecture.
    """
    requested = config or (model if isinstance(model, ModelConfig) else None)
    if weights is None:
        if BUNDLED_WEIGHTS.is_file():
            weights = BUNDLED_WEIGHTS
        else:
            log.warning("no weights given and this package has no bundled model: the network is untrained")
            return build_model(requested or model_config(str(model)))
    weights = resolve_weights(weights)
    state, cfg_dict, meta = read_checkpoint(weights, trust_pickle)
    if cfg_dict is None and requested is None:
        requested = model_config(str(model))
    cfg = config_from_checkpoint(cfg_dict, weights, requested)
    net = build_model(cfg)
    foreign = meta.get("format") == "ostrack"
    missing, unexpected = load_state(net, state, weights, strict=not foreign)
    net.track_defaults = read_track_defaults(meta, weights)
    if missing or unexpected:
        log.warning(
            "loaded %s: %d missing keys %s, %d unexpected keys %s",
            weights,
            len(missing),
            missing[:4],
            len(unexpected),
            unexpected[:4],
        )
    return net.eval()

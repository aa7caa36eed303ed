"""``manifest.json``: what an export folder holds and how a host drives it.

The manifest names every graph file with its inputs, outputs and the blocks it runs, the exit-rule
parameters (n_enf, λ, ε; the rule is :func:`bdtrack.models.exits.exit_update`), the preprocessing the
graphs expect and a hash of the weights, so a cache folder can be checked against a network. It is
written last and atomically: a folder with a manifest is a complete export.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from bdtrack._version import __version__
from bdtrack.config import to_dict
from bdtrack.models.bdtrack import BDTrackNet
from bdtrack.models.preprocess import IMAGENET_MEAN, IMAGENET_STD
from bdtrack.utils.io import atomic_write_text

MANIFEST_NAME = "manifest.json"
FORMAT = "bdtrack-export"
# Bump when the graph layout changes, so that stale cache folders are rebuilt.
LAYOUT_VERSION = 1


class ExportError(ValueError):
    """An export folder that is missing, incomplete or does not fit the network or runtime asked for."""


@dataclass(frozen=True)
class TensorSpec:
    shape: tuple[int, ...]
    dtype: str

    def to_json(self) -> dict[str, Any]:
        return {"shape": list(self.shape), "dtype": self.dtype}


@dataclass(frozen=True)
class GraphSpec:
    """One graph file: inputs and outputs by name (in order), and the blocks it runs ``[start, stop)``."""

    file: str
    inputs: dict[str, TensorSpec]
    outputs: dict[str, TensorSpec]
    blocks: tuple[int, int] | None = None
    note: str = ""

    def to_json(self) -> dict[str, Any]:
        return {
            "file": self.file,
            "inputs": {k: v.to_json() for k, v in self.inputs.items()},
            "outputs": {k: v.to_json() for k, v in self.outputs.items()},
            "blocks": list(self.blocks) if self.blocks is not None else None,
            "note": self.note,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> GraphSpec:
        def specs(d: dict[str, Any]) -> dict[str, TensorSpec]:
            return {k: TensorSpec(tuple(v["shape"]), v["dtype"]) for k, v in d.items()}

        blocks = data.get("blocks")
        return cls(
            data["file"],
            specs(data["inputs"]),
            specs(data["outputs"]),
            tuple(blocks) if blocks is not None else None,
            data.get("note", ""),
        )


@dataclass(frozen=True)
class Manifest:
    """The parsed ``manifest.json`` of an export folder."""

    runtime_format: str
    model: dict[str, Any]
    weights_sha256: str
    exit_rule: dict[str, Any]
    preprocessing: dict[str, Any]
    graphs: dict[str, GraphSpec]
    data_files: tuple[str, ...] = ()
    # How int8 graphs were made (bdtrack.export.quantize); None for float graphs.
    quantization: dict[str, Any] | None = None
    bdtrack_version: str = __version__
    layout_version: int = LAYOUT_VERSION
    root: Path | None = field(default=None, compare=False)

    # ------------------------------------------------------------ exit rule
    @property
    def depth(self) -> int:
        return int(self.exit_rule["depth"])

    @property
    def n_enf(self) -> int:
        return int(self.exit_rule["n_enf"])

    @property
    def gated_blocks(self) -> list[int]:
        return list(self.exit_rule["gated_blocks"])

    def path(self, graph: str) -> Path:
        if graph not in self.graphs:
            raise ExportError(f"export {self.root} has no graph {graph!r}; it has {', '.join(self.graphs)}")
        assert self.root is not None
        return self.root / self.graphs[graph].file

    # ------------------------------------------------------------ io
    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "layout_version": self.layout_version,
            "bdtrack_version": self.bdtrack_version,
            "runtime_format": self.runtime_format,
            "weights_sha256": self.weights_sha256,
            "model": self.model,
            "exit_rule": self.exit_rule,
            "preprocessing": self.preprocessing,
            "graphs": {k: v.to_json() for k, v in self.graphs.items()},
            "data_files": list(self.data_files),
            **({"quantization": self.quantization} if self.quantization else {}),
        }

    def write(self, folder: str | Path) -> Path:
        path = Path(folder) / MANIFEST_NAME
        atomic_write_text(path, json.dumps(self.to_json(), indent=1) + "\n")
        return path


def read_manifest(folder: str | Path) -> Manifest:
    """Reads and checks ``folder/manifest.json``; every graph file it names must exist."""
    folder = Path(folder)
    path = folder / MANIFEST_NAME
    if not path.is_file():
        raise ExportError(f"{str(folder)!r} is not an export folder: it has no {MANIFEST_NAME}")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ExportError(f"{str(path)!r} is not valid JSON: {err}") from None
    if data.get("format") != FORMAT:
        raise ExportError(f"{str(path)!r} has format {data.get('format')!r}, expected {FORMAT!r}")
    try:
        manifest = Manifest(
            runtime_format=data["runtime_format"],
            model=data["model"],
            weights_sha256=data["weights_sha256"],
            exit_rule=data["exit_rule"],
            preprocessing=data["preprocessing"],
            graphs={k: GraphSpec.from_json(v) for k, v in data["graphs"].items()},
            data_files=tuple(data.get("data_files", ())),
            quantization=data.get("quantization"),
            bdtrack_version=data.get("bdtrack_version", "?"),
            layout_version=int(data.get("layout_version", 0)),
            root=folder,
        )
    except (KeyError, TypeError, ValueError) as err:
        raise ExportError(f"{str(path)!r} is missing or has a malformed field: {err!r}") from None
    files = [g.file for g in manifest.graphs.values()] + list(manifest.data_files)
    missing = [f for f in files if not (folder / f).is_file()]
    if missing:
        raise ExportError(f"export {str(folder)!r} is incomplete: missing {', '.join(missing)}")
    return manifest


def weights_sha256(net: BDTrackNet) -> str:
    """Hash of the architecture config and every tensor of the state dict (names, dtypes, values)."""
    h = hashlib.sha256()
    h.update(json.dumps(to_dict(net.cfg), sort_keys=True).encode())
    for name, tensor in sorted(net.state_dict().items()):
        t = tensor.detach().cpu().contiguous()
        h.update(f"{name}:{t.dtype}:{tuple(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    h.update(f"layout{LAYOUT_VERSION}".encode())
    return h.hexdigest()


def exit_rule(net: BDTrackNet) -> dict[str, Any]:
    cfg = net.cfg
    gated = list(net.gated_blocks)
    return {
        "rule": "before block b (0-based) for b in gated_blocks: q += lambda * e_b; stop (b blocks run) "
        "when q >= threshold = 1 - eps; e_b is the exit_score computed from the tokens after b blocks "
        "(bdtrack.models.exits.exit_update)",
        "n_enf": cfg.n_enf,
        "depth": cfg.depth,
        "lambda": cfg.exit_lambda,
        "eps": cfg.exit_eps,
        "threshold": cfg.exit_threshold,
        "gated_blocks": gated,
    }


def preprocessing(net: BDTrackNet) -> dict[str, Any]:
    cfg = net.cfg
    return {
        "template": {"size": cfg.template_size, "layout": "NHWC", "dtype": "uint8", "color": "RGB"},
        "search": {"size": cfg.search_size, "layout": "NHWC", "dtype": "uint8", "color": "RGB"},
        "normalisation": "folded into the patch embedding: the graphs take raw 0..255 pixels and compute "
        "((x / 255) - mean) / std inside",
        "mean": list(IMAGENET_MEAN),
        "std": list(IMAGENET_STD),
        "crops": "template: side ceil(2 sqrt(wh)) around the first box -> template size; search: side "
        "ceil(4 sqrt(wh)) around the previous box -> search size (bdtrack.data.crops, one affine warp)",
        "trackervit": "trackervit.onnx takes OpenCV's blobs instead: NCHW float, BGR, each channel position "
        "normalised with the ImageNet RGB mean/std (cv2.TrackerVit's defaults); the BGR->RGB swap and that "
        "normalisation are folded into its patch embedding",
    }

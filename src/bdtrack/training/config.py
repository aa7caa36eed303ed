"""Training configs: :class:`TrainConfig` (optimiser, losses, ablation switches, loop) and :class:`RunConfig`.

A run is ``RunConfig(model, data, train)``, loaded from YAML with the machinery of :mod:`bdtrack.config`
(unknown keys rejected, dotted overrides such as ``train.lr=4e-4``). The defaults are the paper's recipe
(the paper's §3 and §4.1, with Aba-ViTrack's configuration where the paper defers to it); each departure is an
option here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from bdtrack.config import ConfigError, ModelConfig, apply_overrides, from_dict, load_yaml
from bdtrack.data.config import DataConfig

AMP_MODES = ("none", "bf16", "fp16")
EXIT_LOSSES = ("paper", "oracle")
BR_DEPTHS = ("exit", "every")


@dataclass(frozen=True)
class TrainConfig:
    """Optimiser, schedule, losses, ablation switches and loop settings.

    Attributes:
        epochs: Epochs to train (300).
        batch_size: Global batch over all processes (32); each of ``world_size`` processes gets
            ``batch_size / world_size`` pairs, so the recipe does not change with the device count.
        lr: AdamW learning rate of everything outside the backbone: head and exit gates (4e-4).
        backbone_lr_mult: Factor on ``lr`` for parameters whose name starts with ``backbone.`` (0.1 → 4e-5).
            The exit gates (``exit_gates.*``) are not part of the backbone and train at ``lr``.
        weight_decay: AdamW weight decay, on every parameter as in the lineage (1e-4).
        lr_drop_epoch: StepLR step size in epochs (240).
        lr_drop_factor: StepLR factor (0.1).
        grad_clip: Max global gradient norm (0.1); 0 turns clipping off.
        cls_weight / giou_weight / l1_weight: Weights of the focal, GIoU and L1 losses (1, 2, 5).
        focal_alpha / focal_beta: Exponents of the weighted focal loss (2, 4).
        heatmap_min_overlap: CornerNet min overlap of the Gaussian radius (0.7).
        mbrv: Run the blurred-template pass and L_br (MBRV, the paper's §3.2).
        br_weight: ρ, the weight of L_br (1e-4).
        spar_weight: γ, the weight of L_spar (1e3).
        spar_target: τ, the target mean exit score of L_spar (0.4).
        deem_start_epoch: Epochs (0-based) before this one train at full depth without L_spar; from this
            epoch on the DEEM rule routes the samples and L_spar is on (0 = from the start, as the paper).
        deep_supervision: {depth: weight}: run every block for every sample and apply the shared final
            norm and head at each depth (blocks run) with a weight > 0; the task loss (focal, GIoU, L1) is
            the weighted mean over those depths. Depths lie in [n_enf, depth]; a weight of 0 skips that
            depth's head. Empty (default, the paper): one head at each sample's exit depth.
        exit_loss: What trains the exit gates. ``paper``: γ·L_spar, as the paper. ``oracle``: a binary
            cross-entropy of each gate's e against a per-sample target, 1[IoU at the gate's depth ≥ IoU at
            full depth − ``exit_delta``] from the deep-supervised heads (detached), with the gates' input
            detached (:func:`bdtrack.models.exits.oracle_targets`; needs ``deep_supervision`` with the
            full depth). See docs/method.md, "Training the exit gates".
        exit_delta: δ of the oracle target: the IoU an exit may lose against full depth (0.05).
        exit_loss_weight: Weight of the oracle loss (1).
        depth_budget: With > 0, a penalty budget_weight·max(0, mean soft depth of the batch − this)² on the
            DEEM rule's depth (:func:`bdtrack.models.exits.soft_depth`), on the batch mean, never per
            sample. 0 = off.
        budget_weight: Weight of the depth budget (1).
        br_depths: Where L_br applies with deep supervision: ``every`` supervised depth (weighted as the
            task loss; default, since inference may exit at any of them) or the ``exit`` depth the DEEM rule
            picks from the clean pass's scores. Without deep supervision L_br is at the exit depth.
        amp: ``none`` (fp32, the paper), ``bf16`` (autocast; CPU or GPU) or ``fp16`` (autocast and a
            GradScaler; GPU only).
        compile: ``torch.compile`` each Transformer block and the head (the exit loop itself stays eager).
        sync_bn: With several processes, compute the head's BatchNorm statistics over the global batch
            (as on the paper's single GPU); off = per-process statistics.
        seed: Seed of the model init, the global RNGs and the blur generator (3407, AVTrack's).
        deterministic: Deterministic kernels (``torch.use_deterministic_algorithms``); slower on GPU.
        device: ``auto``, ``cpu``, ``cuda``, ``cuda:1``; under torchrun the local rank picks the GPU.
        threads: CPU threads for torch (0 = torch's default).
        checkpoint_every_epochs: Write a checkpoint every this many epochs (and always after the last).
        checkpoint_every_steps: Also write one every this many steps inside an epoch (0 = off).
        keep_last: Most recent checkpoints kept; older ones are deleted unless kept by ``keep_every_epochs``.
        keep_every_epochs: End-of-epoch checkpoints at multiples of this are never deleted (0 = none).
        log_every_steps: Steps between JSON-lines/TensorBoard records.
        tensorboard: Write TensorBoard events when ``tensorboard`` is installed.
        progress: Show a tqdm bar (rank 0 only).
        pretrained: ImageNet backbone weights to start from (``--pretrained``); ignored on resume.
        init_from: A bdtrack checkpoint whose weights start this run (``--init-from``); optimiser and
            epoch start afresh; ignored on resume.
    """

    epochs: int = 300
    batch_size: int = 32
    lr: float = 4e-4
    backbone_lr_mult: float = 0.1
    weight_decay: float = 1e-4
    lr_drop_epoch: int = 240
    lr_drop_factor: float = 0.1
    grad_clip: float = 0.1
    cls_weight: float = 1.0
    giou_weight: float = 2.0
    l1_weight: float = 5.0
    focal_alpha: float = 2.0
    focal_beta: float = 4.0
    heatmap_min_overlap: float = 0.7
    mbrv: bool = True
    br_weight: float = 1e-4
    spar_weight: float = 1e3
    spar_target: float = 0.4
    deem_start_epoch: int = 0
    # Exit training beyond the paper (issue 14): deep supervision, the oracle exit loss, where L_br applies.
    deep_supervision: dict[int, float] = field(default_factory=dict)
    exit_loss: str = "paper"
    exit_delta: float = 0.05
    exit_loss_weight: float = 1.0
    depth_budget: float = 0.0
    budget_weight: float = 1.0
    br_depths: str = "every"
    amp: str = "none"
    compile: bool = False
    sync_bn: bool = True
    seed: int = 3407
    deterministic: bool = False
    device: str = "auto"
    threads: int = 0
    checkpoint_every_epochs: int = 1
    checkpoint_every_steps: int = 0
    keep_last: int = 3
    keep_every_epochs: int = 40
    log_every_steps: int = 20
    tensorboard: bool = True
    progress: bool = True
    pretrained: str = ""
    init_from: str = ""

    def __post_init__(self) -> None:
        if self.amp not in AMP_MODES:
            raise ConfigError(f"train.amp={self.amp!r} is not one of {', '.join(AMP_MODES)}")
        if self.exit_loss not in EXIT_LOSSES:
            raise ConfigError(f"train.exit_loss={self.exit_loss!r} is not one of {', '.join(EXIT_LOSSES)}")
        if self.br_depths not in BR_DEPTHS:
            raise ConfigError(f"train.br_depths={self.br_depths!r} is not one of {', '.join(BR_DEPTHS)}")
        negative = {k: w for k, w in self.deep_supervision.items() if w < 0}
        if negative:
            raise ConfigError(f"train.deep_supervision={self.deep_supervision} has negative weights {negative}")
        if self.deep_supervision and not self.supervised_depths:
            raise ConfigError(f"train.deep_supervision={self.deep_supervision} has no depth with a weight > 0")
        for key in ("epochs", "batch_size", "checkpoint_every_epochs", "log_every_steps", "keep_last"):
            if getattr(self, key) < 1:
                raise ConfigError(f"train.{key}={getattr(self, key)} must be at least 1")
        for key in ("lr", "backbone_lr_mult", "lr_drop_factor"):
            if not getattr(self, key) > 0:
                raise ConfigError(f"train.{key}={getattr(self, key)} must be positive")
        for key in (
            "weight_decay",
            "grad_clip",
            "br_weight",
            "spar_weight",
            "cls_weight",
            "giou_weight",
            "l1_weight",
            "deem_start_epoch",
            "exit_delta",
            "exit_loss_weight",
            "depth_budget",
            "budget_weight",
            "checkpoint_every_steps",
            "keep_every_epochs",
            "threads",
        ):
            if getattr(self, key) < 0:
                raise ConfigError(f"train.{key}={getattr(self, key)} must not be negative")
        if self.lr_drop_epoch < 1:
            raise ConfigError(f"train.lr_drop_epoch={self.lr_drop_epoch} must be at least 1")
        if not 0 < self.heatmap_min_overlap < 1:
            raise ConfigError(f"train.heatmap_min_overlap={self.heatmap_min_overlap} must lie in (0, 1)")

    @property
    def supervised_depths(self) -> tuple[int, ...]:
        """The depths of ``deep_supervision`` with a weight > 0, ascending (empty without it)."""
        return tuple(sorted(k for k, w in self.deep_supervision.items() if w > 0))


@dataclass(frozen=True)
class RunConfig:
    """Everything a training run is made from.

    Attributes:
        name: Run name, for logs and the default run folder.
        model: The network (``model.deem``, ``model.n_enf``, ``model.exit_lambda`` are ablation switches).
        data: The training pairs; crop sizes must match the model's.
        train: Optimiser, losses and loop.
    """

    name: str = "bdtrack_deit_tiny"
    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataConfig = field(default_factory=DataConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def __post_init__(self) -> None:
        for key in ("template_size", "search_size"):
            if getattr(self.data, key) != getattr(self.model, key):
                raise ConfigError(
                    f"data.{key}={getattr(self.data, key)} does not match model.{key}={getattr(self.model, key)}"
                )
        m, t = self.model, self.train
        outside = sorted(k for k in t.deep_supervision if not m.n_enf <= k <= m.depth)
        if outside:
            raise ConfigError(
                f"train.deep_supervision depths {outside} lie outside [model.n_enf={m.n_enf}, model.depth={m.depth}]"
            )
        if m.deem and t.exit_loss == "oracle" and m.depth not in t.supervised_depths:
            raise ConfigError(
                f"train.exit_loss=oracle compares each depth with full depth {m.depth}, so "
                f"train.deep_supervision={t.deep_supervision} needs depth {m.depth} with a weight > 0"
            )
        if t.depth_budget and not m.n_enf <= t.depth_budget <= m.depth:
            raise ConfigError(
                f"train.depth_budget={t.depth_budget} lies outside [model.n_enf={m.n_enf}, model.depth={m.depth}]"
            )
        if self.data.samples_per_epoch < self.train.batch_size:
            raise ConfigError(
                f"data.samples_per_epoch={self.data.samples_per_epoch} is smaller than "
                f"train.batch_size={self.train.batch_size}: an epoch would have no step"
            )

    @property
    def steps_per_epoch(self) -> int:
        """Optimiser steps per epoch; the last partial batch is dropped (as the lineage)."""
        return self.data.samples_per_epoch // self.train.batch_size

    def replace_train(self, **changes: object) -> RunConfig:
        return dataclasses.replace(self, train=dataclasses.replace(self.train, **changes))


def preset_names() -> list[str]:
    """Names of the run presets shipped in the package (``bdtrack train NAME``)."""
    folder = resources.files("bdtrack") / "configs"
    return sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))


def resolve_config_path(name_or_path: str | Path) -> Path:
    """A YAML file path, or the packaged preset of that name (``bdtrack_deit_tiny``)."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    stem = path.name[: -len(".yaml")] if path.name.endswith(".yaml") else path.name
    # configs/NAME.yaml is where the presets lived in the repository before the package held the only
    # copy; run folders' recorded command lines still name them so.
    if path.parent == Path(".") or str(path.parent) == "configs":
        packaged = resources.files("bdtrack") / "configs" / f"{stem}.yaml"
        if packaged.is_file():
            return Path(str(packaged))
    raise ConfigError(
        f"config {str(name_or_path)!r} is neither a file nor a packaged preset; presets: {', '.join(preset_names())}"
    )


def load_run_config(name_or_path: str | Path, overrides: list[str] | None = None) -> RunConfig:
    """Loads a run config from a YAML file or a preset name, then applies dotted overrides."""
    path = resolve_config_path(name_or_path)
    base = from_dict(RunConfig, load_yaml(path), where=str(path))
    return apply_overrides(RunConfig, base, overrides or [])

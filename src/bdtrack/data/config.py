"""Training-data settings (METHOD.md §5): which datasets, how pairs are sampled, cropped and augmented."""

from __future__ import annotations

from dataclasses import dataclass, field

from bdtrack.config import ConfigError


@dataclass(frozen=True)
class DatasetEntry:
    """One training dataset in the mixture.

    Attributes:
        name: Adapter name: ``got10k``, ``lasot``, ``trackingnet``, ``coco``, ``imagenet_vid``, ``folder``,
            ``uav123`` (any UAV123-layout tree, e.g. the synthetic train split).
        root: Dataset root; empty = ``$BDTRACK_DATA/<default folder>``.
        split: Adapter-specific split (``vottrain`` for GOT-10k, ``train`` for LaSOT, ...).
        weight: Sampling ratio of this dataset in the mixture.
    """

    name: str
    root: str = ""
    split: str = ""
    weight: float = 1.0


@dataclass(frozen=True)
class DataConfig:
    """How training pairs are made.

    Attributes:
        datasets: The mixture; the paper's is LaSOT, GOT-10k vot-train, COCO 2017, TrackingNet at 1:1:1:1.
        samples_per_epoch: Pairs per epoch (60,000).
        max_gap: Largest frame gap between template and search frame (200).
        template_factor / search_factor: Crop sides over sqrt(w·h) (2.0 / 4.0).
        template_size / search_size: Crop sides in pixels; must match the model (128 / 256).
        template_center_jitter / template_scale_jitter: 0 / 0.
        search_center_jitter / search_scale_jitter: 3 / 0.25.
        gray_prob: Joint grayscale probability (0.05).
        joint_flip_prob: Joint horizontal flip probability (0.5).
        brightness: Per-crop brightness factor U(1 − b, 1 + b) (0.2).
        crop_flip_prob: Per-crop independent horizontal flip probability (0.5).
        crop_mode: ``ostrack`` or ``exact``, as the tracker's.
        num_workers: DataLoader workers.
        seed: Base seed of the sampler.
    """

    datasets: tuple[DatasetEntry, ...] = field(
        default_factory=lambda: (
            DatasetEntry("lasot", split="train"),
            DatasetEntry("got10k", split="vottrain"),
            DatasetEntry("coco", split="train2017"),
            DatasetEntry("trackingnet", split="TRAIN_0-11"),
        )
    )
    samples_per_epoch: int = 60000
    max_gap: int = 200
    template_factor: float = 2.0
    search_factor: float = 4.0
    template_size: int = 128
    search_size: int = 256
    template_center_jitter: float = 0.0
    template_scale_jitter: float = 0.0
    search_center_jitter: float = 3.0
    search_scale_jitter: float = 0.25
    gray_prob: float = 0.05
    joint_flip_prob: float = 0.5
    brightness: float = 0.2
    crop_flip_prob: float = 0.5
    crop_mode: str = "ostrack"
    num_workers: int = 4
    seed: int = 3407

    def __post_init__(self) -> None:
        if not self.datasets:
            raise ConfigError("data.datasets is empty")
        if self.samples_per_epoch <= 0:
            raise ConfigError(f"data.samples_per_epoch={self.samples_per_epoch} must be positive")
        for e in self.datasets:
            if e.weight < 0:
                raise ConfigError(f"data.datasets[{e.name}].weight={e.weight} must not be negative")

"""Training-data settings (Aba-ViTrack's recipe, which the paper follows): which datasets, how pairs are
sampled, cropped and augmented."""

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
        size_loss: False when the boxes' size is not a target: the random part boxes of still photographs
            (``bdtrack data stills``), whose aspect and extent nothing in the image shows. The box losses
            of such a pair see its centre only (the predicted size replaced by the true one), so the size
            head learns from the other datasets; the score map and the offsets still learn from it
            [departure; default true, as the paper].
    """

    name: str
    root: str = ""
    split: str = ""
    weight: float = 1.0
    size_loss: bool = True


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
        patch_size: Stride of the token grids (16): a crop is rejected when its valid-pixel mask,
            nearest-downsampled to (size / patch_size)², is all padding.
        min_sequence_length / min_visible_frames: A video is sampled only with at least this many frames
            (20) and visible boxes (5; pytracking's "more than 2·(1 + 1)").
        gap_increase: When no visible search frame lies within the gap, the gap grows by this much (5).
        prefetch_factor: Batches each DataLoader worker prepares ahead.
        border_prob: Probability that a crop gets simulated frame borders (0, the paper): each side of the
            crop, with probability ½, is cut to black at a margin of U(0, ``border_margin``)·sqrt(w·h)
            from the target's box, as the tracker's crops are padded when the target is large in its frame
            (a face in a QCIF clip, a van filling the view). Synthetic UAV scenes have small targets, so
            without this a model never sees such padding before it meets real footage [departure].
        border_margin: Largest margin of a simulated border, in target sides (1.5).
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
    patch_size: int = 16
    min_sequence_length: int = 20
    min_visible_frames: int = 5
    gap_increase: int = 5
    prefetch_factor: int = 2
    border_prob: float = 0.0
    border_margin: float = 1.5

    def __post_init__(self) -> None:
        if not self.datasets:
            raise ConfigError("data.datasets is empty")
        if self.samples_per_epoch <= 0:
            raise ConfigError(f"data.samples_per_epoch={self.samples_per_epoch} must be positive")
        for e in self.datasets:
            if e.weight < 0:
                raise ConfigError(f"data.datasets[{e.name}].weight={e.weight} must not be negative")
        if not sum(e.weight for e in self.datasets) > 0:
            raise ConfigError("data.datasets: the weights sum to zero; at least one dataset needs a positive weight")
        for key in ("template_size", "search_size"):
            size = getattr(self, key)
            if size <= 0 or self.patch_size <= 0 or size % self.patch_size:
                raise ConfigError(f"data.{key}={size} must be a positive multiple of data.patch_size={self.patch_size}")
        for key in ("template_factor", "search_factor"):
            if not getattr(self, key) > 0:
                raise ConfigError(f"data.{key}={getattr(self, key)} must be positive")
        for key in ("template_center_jitter", "template_scale_jitter", "search_center_jitter", "search_scale_jitter"):
            if getattr(self, key) < 0:
                raise ConfigError(f"data.{key}={getattr(self, key)} must not be negative")
        if not self.border_margin >= 0:
            raise ConfigError(f"data.border_margin={self.border_margin} must not be negative")
        for key in ("gray_prob", "joint_flip_prob", "crop_flip_prob", "border_prob"):
            if not 0.0 <= getattr(self, key) <= 1.0:
                raise ConfigError(f"data.{key}={getattr(self, key)} is not a probability in [0, 1]")
        if not 0.0 <= self.brightness < 1.0:
            raise ConfigError(f"data.brightness={self.brightness} must lie in [0, 1)")
        if self.crop_mode not in ("ostrack", "exact"):
            raise ConfigError(f"data.crop_mode={self.crop_mode!r} is not one of ostrack, exact")
        for key in ("max_gap", "min_sequence_length", "gap_increase", "prefetch_factor"):
            if getattr(self, key) < 1:
                raise ConfigError(f"data.{key}={getattr(self, key)} must be at least 1")
        if self.min_visible_frames < 2:
            raise ConfigError(
                f"data.min_visible_frames={self.min_visible_frames} must be at least 2 (template + search)"
            )
        if self.num_workers < 0:
            raise ConfigError(f"data.num_workers={self.num_workers} must not be negative")

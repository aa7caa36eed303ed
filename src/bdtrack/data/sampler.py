"""Training pairs: which dataset, sequence and frames (OSTrack's sampler, kept by AVTrack), as a map-style
``torch.utils.data.Dataset``, and the DataLoader around it.

Sampling, as pytracking's ``TrackingSampler`` in ``causal`` mode with one template and one search frame:

1. a dataset by the mixture's weights;
2. a sequence uniformly among those with at least ``min_sequence_length`` frames and
   ``min_visible_frames`` visible boxes (any image with a valid box for still-image datasets);
3. the template frame uniformly among the visible frames except the last frame; the search frame
   uniformly among the visible frames t+1 … t+max_gap; when there is none, a new template frame is
   drawn and the gap grows by ``gap_increase``. (pytracking's upper bound is exclusive, giving gaps up to
   max_gap − 1; here ``max_gap`` is the largest gap, as the config documents it.) Still images use
   the same image for both;
4. :func:`bdtrack.data.processing.process_pair`; a rejected pair starts again at 1, up to
   :data:`MAX_ATTEMPTS` times.

Sample ``index`` of epoch ``epoch`` uses only the generator seeded with (seed, epoch, index): batches do
not depend on the number of workers or processes, and a run resumed mid-epoch sees the same pairs.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from bdtrack.data.catalog import train_spec
from bdtrack.data.config import DataConfig, DatasetEntry
from bdtrack.data.datasets import source_from_spec
from bdtrack.data.datasets.source import PairSource
from bdtrack.data.processing import RejectedPair, process_pair
from bdtrack.data.registry import resolve_root
from bdtrack.data.sequence import read_frame

log = logging.getLogger(__name__)

MAX_ATTEMPTS = 100
_SOURCE_CACHE: dict[tuple, PairSource] = {}


def sample_frame_pair(
    visible: np.ndarray, max_gap: int, gap_increase: int, rng: np.random.Generator
) -> tuple[int, int]:
    """Causal (template, search) frame indices: template before search, both visible, gap ≤ max_gap.

    Raises:
        ValueError: when no frame before the last one is visible or no later frame is visible at all.
    """
    visible = np.asarray(visible, dtype=bool)
    candidates = np.flatnonzero(visible[:-1])
    later = np.flatnonzero(visible)
    if len(candidates) == 0 or later[-1] <= candidates[0]:
        raise ValueError(f"no visible frame is followed by another visible frame ({int(visible.sum())} visible)")
    gap = max_gap
    while True:
        t = int(candidates[rng.integers(len(candidates))])
        window = np.flatnonzero(visible[t + 1 : t + 1 + gap]) + t + 1
        gap += gap_increase
        if len(window):
            return t, int(window[rng.integers(len(window))])


def dataset_root(entry: DatasetEntry, index: int, roots: dict[str, str] | None = None) -> Path:
    """The root of a mixture entry: ``roots[name]`` (command line) over ``entry.root`` over $BDTRACK_DATA."""
    spec = train_spec(entry.name)
    if roots and roots.get(entry.name):
        return resolve_root(spec, roots[entry.name], where=f"--data-root {entry.name}=...")
    return resolve_root(spec, entry.root, where=f"data.datasets[{index}].root")


def load_sources(cfg: DataConfig, roots: dict[str, str] | None = None) -> tuple[list[PairSource], np.ndarray]:
    """The mixture's datasets as PairSources and their normalised weights (zero-weight entries skipped).

    Loaded once per process and cached by (name, root, split, thresholds).
    """
    sources: list[PairSource] = []
    weights: list[float] = []
    for i, entry in enumerate(cfg.datasets):
        if entry.weight == 0:
            continue
        spec = train_spec(entry.name)
        root = dataset_root(entry, i, roots)
        split = entry.split or spec.splits[0]
        key = (entry.name, str(root), split, cfg.min_sequence_length, cfg.min_visible_frames)
        if key not in _SOURCE_CACHE:
            _SOURCE_CACHE[key] = source_from_spec(spec, root, split, cfg.min_sequence_length, cfg.min_visible_frames)
        sources.append(_SOURCE_CACHE[key])
        weights.append(entry.weight)
    w = np.asarray(weights, dtype=np.float64)
    return sources, w / w.sum()


def size_loss_flags(cfg: DataConfig) -> list[bool]:
    """``size_loss`` of the mixture's datasets, in the order of :func:`load_sources` (zero weights skipped)."""
    return [entry.size_loss for entry in cfg.datasets if entry.weight != 0]


class PairDataset(Dataset):
    """``samples_per_epoch`` training pairs per epoch; item ``(epoch, index)`` or ``index`` (this epoch).

    Args:
        cfg: Data settings.
        sources: The mixture's datasets.
        weights: Their sampling probabilities (normalised here).
        epoch: The epoch plain integer indices refer to.
        size_loss: Per source, whether its boxes' size is a target (``DatasetEntry.size_loss``); when any
            is False, every pair carries ``size_supervised`` (1.0 or 0.0) for the actor. None: all are.
    """

    def __init__(
        self,
        cfg: DataConfig,
        sources: list[PairSource],
        weights: np.ndarray,
        epoch: int = 0,
        size_loss: list[bool] | None = None,
    ) -> None:
        if len(sources) != len(weights) or not sources:
            raise ValueError(f"{len(sources)} sources but {len(weights)} weights")
        if size_loss is not None and len(size_loss) != len(sources):
            raise ValueError(f"{len(sources)} sources but {len(size_loss)} size_loss flags")
        w = np.asarray(weights, dtype=np.float64)
        self.cfg = cfg
        self.sources = sources
        self.weights = w / w.sum()
        self.epoch = epoch
        self.size_loss = None if size_loss is None or all(size_loss) else list(size_loss)

    def __len__(self) -> int:
        return self.cfg.samples_per_epoch

    def generator(self, epoch: int, index: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([self.cfg.seed, epoch, index]))

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, torch.Tensor]:
        epoch, index = key if isinstance(key, tuple) else (self.epoch, key)
        pair = self.sample(int(epoch), int(index))
        return {k: torch.from_numpy(v) for k, v in pair.items()}

    def sample(self, epoch: int, index: int) -> dict[str, np.ndarray]:
        """The pair of (epoch, index) as numpy arrays (what ``__getitem__`` wraps)."""
        return self.sample_with_origin(epoch, index)[0]

    def sample_with_origin(self, epoch: int, index: int) -> tuple[dict[str, np.ndarray], tuple[str, str, int, int]]:
        """The pair and where it came from: (dataset name, sequence name, template frame, search frame)."""
        rng = self.generator(epoch, index)
        cfg = self.cfg
        reasons: list[str] = []
        for _ in range(MAX_ATTEMPTS):
            d = int(rng.choice(len(self.sources), p=self.weights))
            src = self.sources[d]
            i = int(rng.integers(len(src)))
            if src.is_video:
                t, s = sample_frame_pair(src.visible(i), cfg.max_gap, cfg.gap_increase, rng)
            else:
                t = s = 0
            template = read_frame(src.frame_path(i, t), src.sequence_name(i))
            search = template if s == t else read_frame(src.frame_path(i, s), src.sequence_name(i))
            try:
                pair = process_pair(template, src.box(i, t), search, src.box(i, s), cfg, rng)
                if self.size_loss is not None:
                    pair["size_supervised"] = np.array(1.0 if self.size_loss[d] else 0.0, dtype=np.float32)
                return pair, (src.name, src.sequence_name(i), t, s)
            except RejectedPair as err:
                reasons.append(f"{src.name}/{src.sequence_name(i)} frames {t},{s}: {err}")
        raise RuntimeError(
            f"no valid training pair after {MAX_ATTEMPTS} draws for sample {index} of epoch {epoch}; last: "
            + "; ".join(reasons[-3:])
        )


class EpochSampler(Sampler):
    """This process's share of one epoch's indices, as ``(epoch, index)`` keys.

    Rank r of W gets indices r, r + W, r + 2W, … (``samples_per_epoch // W`` of them), so batch g of every
    rank together is exactly batch g of one process with a W-times larger batch. ``set_epoch`` works as
    ``DistributedSampler.set_epoch`` (the sampler lives in the main process, so persistent workers follow).

    Args:
        num_samples: Samples per epoch over all processes.
        rank / world_size: This process and how many there are.
        epoch: Epoch to yield.
        start: Local samples to skip (resuming mid-epoch: batches done × batch size).
    """

    def __init__(self, num_samples: int, rank: int = 0, world_size: int = 1, epoch: int = 0, start: int = 0) -> None:
        if not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} is not in [0, world_size={world_size})")
        self.num_samples = num_samples
        self.rank = rank
        self.world_size = world_size
        self.epoch = epoch
        self.start = start

    def set_epoch(self, epoch: int, start: int = 0) -> None:
        self.epoch = epoch
        self.start = start

    def __len__(self) -> int:
        return max(0, self.num_samples // self.world_size - self.start)

    def __iter__(self) -> Iterator[tuple[int, int]]:
        local = self.num_samples // self.world_size
        for k in range(self.start, local):
            yield (self.epoch, self.rank + k * self.world_size)


def _worker_init(worker_id: int) -> None:
    # Each worker decodes and warps on one thread; the parallelism is across workers. (OpenCV is set
    # to one thread in the parent before the fork: changing it in a forked child can deadlock.)
    torch.set_num_threads(1)


def build_loader(
    cfg: DataConfig,
    *,
    epoch: int = 0,
    rank: int = 0,
    world_size: int = 1,
    batch_size: int = 32,
    device: torch.device | str | None = None,
    roots: dict[str, str] | None = None,
    sources: tuple[list[PairSource], np.ndarray] | None = None,
    skip_batches: int = 0,
    num_workers: int | None = None,
    generator: torch.Generator | None = None,
) -> DataLoader:
    """The DataLoader of one process: batches of ``batch_size`` pairs (this process's share).

    Yields dicts: ``template`` (B,3,Ht,Wt) and ``search`` (B,3,Hs,Ws) float32 RGB in [0, 1], not
    normalised; ``template_box``/``search_box`` (B,4) float32 normalised (x1, y1, w, h) in crop
    coordinates; ``template_valid``/``search_valid`` (B,H,W) bool (True = inside the frame).

    Every batch is full (``drop_last``), so all ranks run the same number of steps:
    ``samples_per_epoch // (world_size · batch_size)``. Reuse the loader across epochs with
    ``loader.sampler.set_epoch(e)`` (keeps the persistent workers), or build a new one per epoch: the
    batches are the same either way.

    Args:
        cfg: Data settings (datasets, sizes, augmentation, workers, seed).
        epoch: First epoch to yield.
        rank / world_size: Sharding over processes.
        batch_size: Pairs per batch in this process.
        device: Training device; memory is pinned only for CUDA.
        roots: Dataset roots by name from the command line (over ``data.datasets[i].root``).
        sources: Already loaded ``load_sources(cfg)``.
        skip_batches: Batches of ``epoch`` already done (resume mid-epoch).
        num_workers: Overrides ``cfg.num_workers``.
        generator: Generator the DataLoader draws its worker base seed from (default: a private one
            seeded with ``cfg.seed + rank``, so torch's global generator is not touched). The pairs do
            not depend on it.
    """
    srcs, weights = sources if sources is not None else load_sources(cfg, roots)
    dataset = PairDataset(cfg, srcs, weights, epoch, size_loss=size_loss_flags(cfg))
    sampler = EpochSampler(cfg.samples_per_epoch, rank, world_size, epoch, start=skip_batches * batch_size)
    workers = cfg.num_workers if num_workers is None else num_workers
    if workers > 0:
        import cv2

        # OpenCV's thread pool does not survive fork(): a worker forked while the pool exists can hang
        # in its first OpenCV call. Shutting the pool down here, before the workers fork, avoids that;
        # this process then runs OpenCV on one thread too.
        cv2.setNumThreads(1)
    dev = torch.device(device) if device is not None else torch.device("cpu")
    extra = {"persistent_workers": True, "prefetch_factor": cfg.prefetch_factor} if workers > 0 else {}
    return DataLoader(
        dataset,
        batch_size=batch_size,
        sampler=sampler,
        num_workers=workers,
        pin_memory=dev.type == "cuda" and torch.cuda.is_available(),
        drop_last=True,
        worker_init_fn=_worker_init if workers > 0 else None,
        generator=generator if generator is not None else torch.Generator().manual_seed(cfg.seed + rank),
        **extra,
    )

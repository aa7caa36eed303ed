"""Generates sequences and writes the benchmark in the UAV123 layout, resumably.

Layout (what the UAV123 loaders read, unchanged)::

    <out>/anno/UAV123/<seq>.txt          x,y,w,h per frame (comma), NaN rows where the target is not visible
    <out>/anno/UAV123/att/<seq>.txt      one comma line of 13 flags: UAV123's 12 in order, then MB
    <out>/data_seq/UAV123/<seq>/000001.jpg ...
    <out>/meta/<seq>.json                the sequence's record; written last, it marks the sequence complete
    <out>/meta.json                      generator version, settings, every sequence's record

A sequence's frames are written into a hidden folder that is renamed into place when complete, and every
text file is written atomically; a run that is stopped and started again skips complete sequences and redoes
the rest. Each sequence depends only on (seed, split, index), so the result does not depend on ``workers``.
"""

from __future__ import annotations

import functools
import json
import logging
import os
import shutil
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import NamedTuple

import numpy as np

from bdtrack.data.annotations import write_boxes
from bdtrack.data.synth.attributes import ATTRIBUTES, AttributeThresholds, compute_attributes
from bdtrack.data.synth.render import Rendered, decode, render
from bdtrack.data.synth.scene import ScenePlan, sample_scene, sequence_name, sequence_rng
from bdtrack.data.synth.sources import PHOTO_SETS, SPLITS, SourcePool, check_sources, source_pool
from bdtrack.utils.io import atomic_write_text

log = logging.getLogger(__name__)

GENERATOR_VERSION = "1.0"
DEFAULT_SEEDS = {"train": 1000, "test": 2000, "long": 3000}
DEFAULT_SIZE = (640, 360)
DEFAULT_FRAMES = 200
# The long split (UAV20L-like): test-split photos, long sequences with several full occlusions and exits.
LONG_SPLIT = "long"
LONG_FRAMES = 2400
LONG_MIN_FRAMES = 500
SYNTH_SPLITS = (*SPLITS, LONG_SPLIT)
BOX_CONVENTION = (
    "x,y,w,h in pixel-edge coordinates (the image spans [0,W]x[0,H]; pixel (i,j) covers [i,i+1)x[j,j+1)): "
    "the axis-aligned box of the target's footprint (its alpha=0.5 outline projected through the camera), "
    "clipped to the frame; occluders do not shrink it; NaN when under 5% of the footprint is visible"
)


class SynthError(RuntimeError):
    """A generation request that cannot be carried out; the message says why and what to change."""


class SynthSequence(NamedTuple):
    """One generated sequence in memory."""

    frames: list[np.ndarray]
    boxes: np.ndarray
    attributes: dict[str, bool]
    meta: dict


@dataclass(frozen=True)
class SynthSettings:
    """What a benchmark folder was generated with; a resumed run must ask for the same."""

    split: str
    seed: int
    size: tuple[int, int] = DEFAULT_SIZE
    frames: int = DEFAULT_FRAMES
    backgrounds: str | None = None
    objects: str | None = None
    photos: str = "base"

    def __post_init__(self) -> None:
        if self.split not in SYNTH_SPLITS:
            raise SynthError(f"split {self.split!r} is not one of {', '.join(SYNTH_SPLITS)}")
        if self.split == LONG_SPLIT and self.frames < LONG_MIN_FRAMES:
            raise SynthError(
                f"the long split needs at least {LONG_MIN_FRAMES} frames per sequence (default {LONG_FRAMES}); "
                f"{self.frames} were asked for"
            )
        if self.photos not in PHOTO_SETS:
            raise SynthError(f"photo set {self.photos!r} is not one of {', '.join(PHOTO_SETS)}")
        w, h = self.size
        if w < 64 or h < 64:
            raise SynthError(f"frame size {w}x{h} is too small (at least 64x64)")
        if self.frames < 2:
            raise SynthError(f"frames per sequence is {self.frames}; at least 2 are needed")

    def key(self) -> dict:
        key = {
            "version": GENERATOR_VERSION,
            "split": self.split,
            "seed": int(self.seed),
            "size": [int(v) for v in self.size],
            "frames": int(self.frames),
            "backgrounds": self.backgrounds,
            "objects": self.objects,
        }
        # The base set leaves the key as it was before photo sets existed, so those folders still resume.
        if self.photos != "base":
            key["photos"] = self.photos
        return key

    def pool(self) -> SourcePool:
        """The images these settings draw from (cached per process)."""
        split = "test" if self.split == LONG_SPLIT else self.split
        return _pool(split, self.backgrounds, self.objects, self.photos)


def _seed(split: str, seed: int | None) -> int:
    """``seed``, or the split's default; an unknown split is left for :class:`SynthSettings` to refuse."""
    return DEFAULT_SEEDS.get(split, 0) if seed is None else int(seed)


@functools.lru_cache(maxsize=8)
def _pool(split: str, backgrounds: str | None, objects: str | None, photos: str) -> SourcePool:
    return source_pool(split, backgrounds, objects, photos)


def _round(values: np.ndarray, digits: int) -> list:
    return [None if not np.isfinite(v) else round(float(v), digits) for v in np.asarray(values, np.float64)]


def _sequence_meta(plan: ScenePlan, rendered: Rendered, flags: dict, values: dict, index: int) -> dict:
    g = rendered.geometry
    return {
        "name": plan.name,
        "index": index,
        "frames": plan.frames,
        "sources": {
            "target": plan.info["target"],
            "distractors": plan.info["distractor_sources"],
            "bystanders": plan.info["bystander_sources"],
            "ground": plan.info["ground_sources"],
        },
        "planned": plan.info["flags"],
        "planned_occlusions": plan.info["planned_occlusions"],
        "attributes": flags,
        "attribute_values": values,
        "camera": {"hfov_deg": plan.info["hfov_deg"], "scale0": plan.info["scale0"]},
        "jpeg_quality": plan.jpeg_quality,
        "noise_sigma": round(plan.noise_sigma, 3),
        "nan_frames": int((~np.isfinite(g.boxes).all(axis=1)).sum()),
        "per_frame": {
            "blur_target_px": _round(g.blur_target, 2),
            "blur_target_angle_rad": _round(g.blur_target_angle, 3),
            "blur_background_px": _round(g.blur_background, 2),
            "blur_background_angle_rad": _round(g.blur_background_angle, 3),
            "exposure": _round(plan.exposure, 3) if plan.exposure is not None else None,
            "visible": _round(g.visible, 3),
            "occluded": _round(g.occluded, 3),
            "illumination": _round(g.illumination, 3),
        },
    }


def _generate(settings: SynthSettings, index: int, progress: Callable[[int], None] | None = None):
    pool = settings.pool()
    rng = sequence_rng(settings.seed, settings.split, index)
    name = sequence_name(settings.split, index)
    plan = sample_scene(rng, pool, name, settings.size, settings.frames, long=settings.split == LONG_SPLIT)
    rendered = render(plan, int(rng.integers(2**62)), progress=progress)
    if not np.isfinite(rendered.geometry.boxes[0]).all():
        raise RuntimeError(
            f"generator bug: the target of {plan.name} (seed {settings.seed}) is not visible in the first frame"
        )
    flags, values = compute_attributes(rendered.geometry)
    return plan, rendered, flags, values


def generate_sequence(
    seed: int | None = None,
    split: str = "test",
    index: int = 0,
    size: tuple[int, int] = DEFAULT_SIZE,
    frames: int = DEFAULT_FRAMES,
    backgrounds: str | Path | None = None,
    objects: str | Path | None = None,
    photos: str = "base",
) -> SynthSequence:
    """Generates sequence ``index`` of ``split`` in memory: the same pixels ``write_benchmark`` writes.

    Returns:
        (frames as BGR uint8 after JPEG, boxes (N, 4) with NaN rows, the 13 attribute flags, the record
        that meta.json keeps for it).
    """
    settings = SynthSettings(
        split,
        _seed(split, seed),
        tuple(size),
        int(frames),
        str(backgrounds) if backgrounds else None,
        str(objects) if objects else None,
        photos,
    )
    plan, rendered, flags, values = _generate(settings, index)
    meta = _sequence_meta(plan, rendered, flags, values, index)
    return SynthSequence([decode(j) for j in rendered.jpeg], rendered.geometry.boxes.copy(), flags, meta)


@dataclass(frozen=True)
class Paths:
    root: Path

    def anno(self, name: str) -> Path:
        return self.root / "anno" / "UAV123" / f"{name}.txt"

    def att(self, name: str) -> Path:
        return self.root / "anno" / "UAV123" / "att" / f"{name}.txt"

    def frames(self, name: str) -> Path:
        return self.root / "data_seq" / "UAV123" / name

    def record(self, name: str) -> Path:
        return self.root / "meta" / f"{name}.json"

    @property
    def meta(self) -> Path:
        return self.root / "meta.json"


def _complete(paths: Paths, name: str, settings: SynthSettings) -> dict | None:
    """The sequence's record if it was fully written with these settings; raises on other settings."""
    record_path = paths.record(name)
    if not record_path.is_file():
        return None
    record = json.loads(record_path.read_text(encoding="utf-8"))
    if record.get("settings") != settings.key():
        raise SynthError(
            f"{paths.root} already holds {name} generated with {record.get('settings')}, but this run asks for "
            f"{settings.key()}; write to another --out or delete the folder"
        )
    frames = paths.frames(name)
    n = sum(1 for p in frames.glob("*.jpg")) if frames.is_dir() else 0
    if n != settings.frames or not paths.anno(name).is_file() or not paths.att(name).is_file():
        return None
    return record


def _write_sequence(
    root: str, settings: SynthSettings, index: int, progress: Callable[[int], None] | None = None
) -> tuple[dict, float]:
    """Generates and writes one sequence; returns its record and the seconds generation took."""
    import cv2

    if progress is None:
        cv2.setNumThreads(1)  # a worker process: the parallelism is across sequences
    paths = Paths(Path(root))
    name = sequence_name(settings.split, index)
    start = time.perf_counter()
    plan, rendered, flags, values = _generate(settings, index, progress)
    seconds = time.perf_counter() - start
    final = paths.frames(name)
    partial = final.parent / f".{name}.partial"
    if partial.exists():
        shutil.rmtree(partial)
    partial.mkdir(parents=True)
    for i, data in enumerate(rendered.jpeg, 1):
        (partial / f"{i:06d}.jpg").write_bytes(data)
    if final.exists():
        shutil.rmtree(final)
    os.replace(partial, final)
    write_boxes(paths.anno(name), rendered.geometry.boxes)
    atomic_write_text(paths.att(name), ",".join(str(int(flags[k])) for k in ATTRIBUTES) + "\n")
    record = _sequence_meta(plan, rendered, flags, values, index)
    record["settings"] = settings.key()
    atomic_write_text(paths.record(name), json.dumps(record, indent=1) + "\n")
    return record, seconds


@dataclass
class BenchmarkReport:
    """What ``write_benchmark`` did."""

    root: Path
    sequences: list[str]
    generated: int
    skipped: int
    frames_generated: int
    seconds: float
    generation_seconds: float = 0.0

    @property
    def frames_per_second(self) -> float:
        """Frames written per wall-clock second (all workers together, files included)."""
        return self.frames_generated / self.seconds if self.seconds > 0 else 0.0

    @property
    def frames_per_worker_second(self) -> float:
        """Frames generated per second of one worker (planning and rendering, without file writes)."""
        return self.frames_generated / self.generation_seconds if self.generation_seconds > 0 else 0.0


def write_benchmark(
    out: str | Path,
    split: str = "test",
    n: int = 30,
    seed: int | None = None,
    size: tuple[int, int] = DEFAULT_SIZE,
    frames: int = DEFAULT_FRAMES,
    backgrounds: str | Path | None = None,
    objects: str | Path | None = None,
    photos: str = "base",
    workers: int = 1,
    progress: bool = True,
) -> BenchmarkReport:
    """Writes sequences 0..n-1 of ``split`` under ``out`` in the UAV123 layout (see the module docstring)."""
    if n < 1:
        raise SynthError(f"number of sequences is {n}; at least 1 is needed")
    if workers < 1:
        raise SynthError(f"workers is {workers}; at least 1 is needed")
    settings = SynthSettings(
        split,
        _seed(split, seed),
        (int(size[0]), int(size[1])),
        int(frames),
        str(Path(backgrounds).expanduser().resolve()) if backgrounds else None,
        str(Path(objects).expanduser().resolve()) if objects else None,
        photos,
    )
    check_sources(settings.pool())
    root = Path(out).expanduser()
    root.mkdir(parents=True, exist_ok=True)
    paths = Paths(root)
    names = [sequence_name(split, i) for i in range(n)]
    records: dict[str, dict] = {}
    todo = []
    for i, name in enumerate(names):
        record = _complete(paths, name, settings)
        if record is None:
            todo.append(i)
        else:
            records[name] = record
    if records:
        log.info("%d of %d sequences in %s are complete; generating the other %d", len(records), n, root, len(todo))

    from tqdm import tqdm

    start = time.perf_counter()
    gen_seconds = 0.0
    bar = tqdm(total=len(todo) * settings.frames, unit="frame", desc=f"synth {split}", disable=not progress or not todo)
    try:
        if workers == 1 or len(todo) <= 1:
            for i in todo:
                record, sec = _write_sequence(str(root), settings, i, bar.update)
                records[record["name"]] = record
                gen_seconds += sec
        else:
            ctx = get_context("spawn")  # never fork a process that may hold torch or OpenCV threads
            with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=ctx) as pool:
                futures = [pool.submit(_write_sequence, str(root), settings, i) for i in todo]
                for future in as_completed(futures):
                    record, sec = future.result()
                    records[record["name"]] = record
                    gen_seconds += sec
                    bar.update(settings.frames)
    finally:
        bar.close()
    seconds = time.perf_counter() - start

    pool_ = settings.pool()
    meta = {
        "generator": "bdtrack.data.synth",
        "version": GENERATOR_VERSION,
        "settings": settings.key(),
        "layout": "UAV123",
        "box_convention": BOX_CONVENTION,
        "attributes": list(ATTRIBUTES),
        "thresholds": AttributeThresholds().to_dict(),
        "source_pool": {
            "textures": [s.name for s in pool_.textures],
            "photos": [s.name for s in pool_.photos],
            "target_photos": [s.name for s in pool_.target_photos],
        },
        "sequences": {name: records[name] for name in names},
    }
    atomic_write_text(paths.meta, json.dumps(meta, indent=1) + "\n")
    frames_done = len(todo) * settings.frames
    return BenchmarkReport(root, names, len(todo), n - len(todo), frames_done, seconds, gen_seconds)

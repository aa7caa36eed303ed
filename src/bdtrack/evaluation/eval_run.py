"""One benchmark run as ``bdtrack eval`` makes it: :func:`run_benchmark` runs a tracker over a benchmark's
sequences (or one shard of them) with :func:`~bdtrack.evaluation.runner.evaluate` and writes
``eval_run.json`` (``eval_run_shardIofN.json``), the record of what the call did that ``bdtrack analyze``
reads (for BDTrack the exit policy, model config and weights fingerprint).

A results folder belongs to one setup (:func:`run_setup`: dataset, split, integer results, and the tracker:
kind, name, weights file and its SHA-256, overrides, model, precision), recorded in ``eval_setup.json``
before the first result is written; a later run into a folder with results of another setup is refused,
since it would skip the finished sequences and mix the two setups' results, and ``overwrite`` reruns every
sequence under the new setup instead (:func:`~bdtrack.evaluation.results.check_setup`). What does not
change the boxes beyond rounding (device, backend, threads, workers, export folder) is not part of it.

Example::

    from bdtrack import TrackerSpec, load_dataset
    from bdtrack.evaluation.eval_run import run_benchmark

    sequences = load_dataset("uav123", "/data/UAV123")
    run = run_benchmark(sequences, TrackerSpec("opencv", "csrt"), "results/opencv-csrt/uav123", dataset="uav123")
    print("\\n".join(run.lines()))
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from bdtrack.config import to_dict
from bdtrack.data.sequence import Sequence
from bdtrack.evaluation.runner import RunSummary, TrackerSpec, evaluate, network_record, shard
from bdtrack.utils.env import environment_info
from bdtrack.utils.io import atomic_write_text


@dataclass(frozen=True)
class BenchmarkRun:
    """What one :func:`run_benchmark` call did.

    Attributes:
        name: The tracker's name in the messages.
        spec: The tracker.
        out: The results folder.
        shard: (i, n) when one part of the benchmark was run.
        summary: The runner's outcomes.
        record: What ``eval_run.json`` holds.
        record_path: Where it was written.
    """

    name: str
    spec: TrackerSpec
    out: Path
    shard: tuple[int, int] | None
    summary: RunSummary
    record: dict
    record_path: Path

    def lines(self) -> list[str]:
        """The summary ``bdtrack eval`` prints: sequences run, skipped and failed, frames, FPS, the mean
        executed blocks (BDTrack), the frames kept after an OpenCV failure, and each failure."""
        summary, kind = self.summary, self.spec.kind
        part = f" shard {self.shard[0]}/{self.shard[1]}" if self.shard else ""
        lines = [
            f"{self.name} on {summary.dataset}{part}: "
            f"{len(summary.done)} sequences run, {len(summary.skipped)} skipped (already done), "
            f"{len(summary.failed)} failed; results in {self.out}"
        ]
        if summary.done:
            line = f"  {summary.frames} frames, {summary.fps:.1f} FPS (frames / tracker time, this run)"
            exits = [o.mean_exit for o in summary.done if o.mean_exit is not None]
            if exits:
                frames = [o.frames - 1 for o in summary.done if o.mean_exit is not None]
                mean = sum(e * f for e, f in zip(exits, frames, strict=True)) / max(sum(frames), 1)
                line += f", mean executed blocks {mean:.2f}"
            if kind == "opencv":
                line += f", {summary.fallbacks} frames kept the last box after an OpenCV failure"
            lines.append(line)
            if kind == "opencv":
                lines += [
                    f"  {o.name}: {o.fallbacks} of {o.frames - 1} tracked frames fell back to the last box"
                    for o in summary.done
                    if o.fallbacks
                ]
        if summary.failed:
            lines.append(f"{len(summary.failed)} sequence(s) failed:")
            lines += [f"  {o.name}: {o.error}" for o in summary.failed]
        return lines


def run_setup(spec: TrackerSpec, dataset: str, split: str | None, integer: bool) -> dict:
    """What decides the boxes of a run (see the module docstring)."""
    weights_sha = None
    if spec.weights and Path(spec.weights).is_file():
        h = hashlib.sha256()
        with open(spec.weights, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        weights_sha = h.hexdigest()
    tracker = {
        "kind": spec.kind,
        "name": spec.name,
        "weights": spec.weights,
        "weights_sha256": weights_sha,
        "track_overrides": list(spec.track_overrides),
        "model": spec.model,
        "precision": spec.precision,
        "trust_pickle": spec.trust_pickle,
    }
    return {"dataset": dataset, "split": split, "int_results": integer, "tracker": tracker}


def run_benchmark(
    sequences: Iterable[Sequence],
    spec: TrackerSpec,
    out: str | Path,
    *,
    dataset: str,
    root: str | Path | None = None,
    split: str | None = None,
    shard_of: tuple[int, int] | None = None,
    name: str | None = None,
    backend: str | None = None,
    workers: int = 1,
    threads: int | None = None,
    integer: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    isolate: bool = False,
    command: str = "bdtrack eval",
) -> BenchmarkRun:
    """Runs ``spec``'s tracker over ``sequences`` (part ``shard_of`` of them) into ``out`` and writes the record.

    Args:
        sequences: The benchmark's sequences.
        spec: The tracker.
        out: The results folder of this tracker on this dataset.
        dataset: The benchmark's name; ``root`` and ``split``, where it was loaded from (for the record).
        shard_of: (i, n): run part i (1-based) of n (:func:`~bdtrack.evaluation.runner.shard`).
        name: The tracker's name in the messages (default ``spec.label``).
        backend: The line that says which backend runs the network (for the record).
        workers, threads, integer, overwrite, progress, isolate: As for
            :func:`~bdtrack.evaluation.runner.evaluate`.
        command: What made the run, for the record.
    """
    sequences = list(sequences)
    suffix = ""
    if shard_of:
        sequences = shard(sequences, *shard_of)
        suffix = f"_shard{shard_of[0]}of{shard_of[1]}"
    out = Path(out)
    summary = evaluate(
        sequences,
        spec,
        out,
        dataset=dataset,
        workers=workers,
        threads=threads,
        integer=integer,
        overwrite=overwrite,
        progress=progress,
        isolate=isolate,
        setup=run_setup(spec, dataset, split, integer),
    )
    record = {
        "command": command,
        "dataset": dataset,
        "root": str(root) if root is not None else None,
        "split": split,
        "shard": f"{shard_of[0]}/{shard_of[1]}" if shard_of else None,
        "tracker_spec": to_dict(spec),
        "backend": backend,
        "int_results": integer,
        "workers": workers,
        "threads": threads,
        "isolate": isolate,
        "environment": environment_info(),
        **summary.as_dict(),
    }
    if spec.kind == "bdtrack":
        record.update(network_record(spec))  # exit policy, model config, weights fingerprint for analyze
    path = out / f"eval_run{suffix}.json"
    atomic_write_text(path, json.dumps(record, indent=2, default=str) + "\n")
    return BenchmarkRun(name or spec.label, spec, out, shard_of, summary, record, path)

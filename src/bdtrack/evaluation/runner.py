"""One-pass evaluation: run a tracker over every sequence of a benchmark and write its result files.

The evaluator sees the ground truth, the tracker does not: a :class:`Job` carries the frame paths and the
init box only. Each worker process builds its own tracker from a picklable :class:`TrackerSpec`. Only
``initialize`` and ``track`` are timed, not image reading (as pytracking/OSTrack). Finished sequences
are skipped on a rerun; a sequence that fails (an unreadable frame, a bad init box) is reported and the
others finish. With worker processes (``workers > 1``, or ``isolate``) a native crash of a tracker
(OpenCV's legacy Boosting segfaults on some clips) or an out-of-memory kill fails only the sequence that
was running in the dead process: the pool is restarted and the other sequences go on.
"""

from __future__ import annotations

import contextlib
import logging
import math
import multiprocessing as mp
import os
import time
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

import bdtrack.evaluation.results as rf
from bdtrack.data.sequence import Sequence, length_mismatch, read_frame, valid_boxes
from bdtrack.utils.threads import default_threads

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------------------------------
# Trackers


@dataclass(frozen=True)
class TrackerSpec:
    """What a worker builds: BDTrack from weights, or an OpenCV peer.

    Attributes:
        kind: ``bdtrack``, ``opencv``, ``correlation``, ``dcf`` or ``static``.
        name: OpenCV tracker name (``csrt``, ...) for ``opencv``.
        weights: Checkpoint for ``bdtrack`` (None: the bundled model, else untrained).
        track_overrides: ``key=value`` overrides of :class:`~bdtrack.config.TrackConfig`; for ``dcf``, the
            filter's options (:func:`bdtrack.tracking.dcf.dcf_options`; ``bdtrack eval`` records all of them).
        device: ``auto``, ``cpu``, ``cuda:N``.
        model: Model preset used when the checkpoint carries no config.
        backend: What runs the network: ``auto``, ``torch``, ``onnxruntime`` or ``openvino``
            (:mod:`bdtrack.tracking.backend`).
        precision: ``fp32``, ``bf16``, ``fp16`` (PyTorch) or ``int8`` (OpenVINO, ONNX Runtime).
        export_dir: Where an exported backend keeps its files (None: the cache).
        threads: An exported backend's inference threads (None: its default); PyTorch's are set per process.
        trust_pickle: Allow unpickling OSTrack/AVTrack checkpoints.

    The fields from ``backend`` on are keyword arguments of ``Tracker.from_weights``, passed by name by
    :func:`build_tracker`; the tracker checks their values. ``eval_run.json`` holds the spec as
    :func:`~bdtrack.config.to_dict` writes it; records written before these fields existed hold them as
    ``options``, a list of ``[name, value]`` pairs, and are read alike:
    :func:`~bdtrack.evaluation.results.read_run_record` reads only ``kind``, ``weights`` and ``track_overrides``.
    """

    kind: str = "bdtrack"
    name: str = ""
    weights: str | None = None
    track_overrides: tuple[str, ...] = ()
    device: str = "auto"
    model: str = "bdtrack_deit_tiny"
    backend: str = "auto"
    precision: str = "fp32"
    export_dir: str | None = None
    threads: int | None = None
    trust_pickle: bool = False

    @property
    def label(self) -> str:
        if self.kind == "opencv":
            return f"opencv-{self.name}"
        if self.kind == "correlation":
            return "correlation-lite0"
        if self.kind == "dcf":
            return "dcf-lite0"
        if self.kind == "static":
            return "static"
        return "bdtrack" if not self.weights else f"bdtrack-{Path(self.weights).stem}"


def parse_tracker(text: str) -> tuple[str, str]:
    """``bdtrack`` → (bdtrack, ""); ``opencv:csrt`` → (opencv, csrt); ``correlation``, ``dcf`` and ``static`` alike."""
    from bdtrack.evaluation.peers import PEER_NAMES

    if text == "bdtrack":
        return "bdtrack", ""
    if text in ("correlation", "dcf", "static"):
        return text, ""
    kind, _, name = text.partition(":")
    if kind == "opencv" and name.lower() in PEER_NAMES:
        return "opencv", name.lower()
    raise ValueError(
        f"--tracker {text!r} is not bdtrack, correlation, dcf, static or opencv:NAME with NAME one of "
        f"{', '.join(PEER_NAMES)}"
    )


def build_tracker(spec: TrackerSpec):
    """A fresh tracker with ``initialize(frame, box)`` and ``track(frame) -> TrackResult``."""
    if spec.kind == "opencv":
        from bdtrack.evaluation.peers import OpenCVTracker

        return OpenCVTracker(spec.name)
    if spec.kind == "correlation":
        from bdtrack.tracking.correlation import CorrelationTracker

        return CorrelationTracker(device=spec.device if spec.device != "auto" else "cpu")
    if spec.kind == "dcf":
        from bdtrack.tracking.dcf import DCFTracker, dcf_options

        options = dcf_options(spec.track_overrides, "the dcf tracker's -o")
        return DCFTracker(device=spec.device if spec.device != "auto" else "cpu", threads=spec.threads, **options)
    if spec.kind == "static":
        from bdtrack.evaluation.peers import StaticTracker

        return StaticTracker()
    if spec.kind != "bdtrack":
        raise ValueError(f"tracker kind {spec.kind!r} is not bdtrack, correlation, dcf, static or opencv")
    from bdtrack.tracking import Tracker

    return Tracker.from_weights(
        spec.weights,
        model=spec.model,
        device=spec.device,
        precision=spec.precision,
        trust_pickle=spec.trust_pickle,
        backend=spec.backend,
        export_dir=spec.export_dir,
        threads=spec.threads,
        overrides=spec.track_overrides,
    )


def weights_fingerprint(net) -> str:
    """A short hash of a network's tensors as float32, by name: the same weights give the same hash whatever
    file or precision they were stored in and whatever exit threshold their config holds."""
    import hashlib

    digest = hashlib.sha256()
    for key, value in sorted(net.state_dict().items()):
        digest.update(key.encode())
        digest.update(value.detach().float().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()[:16]


def network_record(spec: TrackerSpec) -> dict:
    """What ``bdtrack eval`` records about a BDTrack spec's network, for ``bdtrack analyze``: the exit policy,
    the model config and :func:`weights_fingerprint` (None for an untrained network: no weights to name)."""
    from bdtrack.config import to_dict, track_config
    from bdtrack.models.checkpoint import BUNDLED_WEIGHTS, load_model

    if spec.kind != "bdtrack":
        raise ValueError(f"tracker kind {spec.kind!r} has no BDTrack network to record")
    net = load_model(spec.weights, model=spec.model, trust_pickle=spec.trust_pickle)
    config = track_config(net.track_defaults, spec.track_overrides)
    trained = spec.weights is not None or BUNDLED_WEIGHTS.is_file()
    return {
        "exit_policy": str(config.exit_policy),
        "track_config": to_dict(config),
        "model_config": to_dict(net.cfg),
        "weights_fingerprint": weights_fingerprint(net) if trained else None,
    }


# ----------------------------------------------------------------------------------------------------
# Jobs


@dataclass(frozen=True)
class Job:
    """What the tracker may see of a sequence: its frames and the init box."""

    name: str
    frames: tuple[str, ...]
    init_box: tuple[float, float, float, float]


@dataclass
class Outcome:
    """What happened to one sequence."""

    name: str
    status: str  # done | skipped | failed
    frames: int = 0
    seconds: float = 0.0
    fallbacks: int = 0
    mean_exit: float | None = None
    error: str = ""
    mean_head_calls: float | None = None


def make_job(seq: Sequence) -> Job:
    """The tracker's view of a sequence; raises ValueError when it cannot be run."""
    if len(seq.frames) == 0:
        raise ValueError(f"sequence {seq.name!r} has no frames")
    if len(seq.frames) != len(seq.boxes):
        raise ValueError(length_mismatch(seq.name, len(seq.frames), len(seq.boxes)))
    if not valid_boxes(seq.boxes[:1])[0]:
        raise ValueError(f"sequence {seq.name!r}: first ground-truth box {tuple(seq.boxes[0])} cannot start a track")
    return Job(seq.name, tuple(str(p) for p in seq.frames), tuple(float(v) for v in seq.boxes[0]))


def parse_shard(text: str) -> tuple[int, int]:
    """``i/n`` with 1 ≤ i ≤ n."""
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise ValueError(f"--shard {text!r} is not i/n (e.g. 1/4)") from None
    if n < 1 or not 1 <= i <= n:
        raise ValueError(f"--shard {text!r}: i must be in 1..n (parts are numbered from 1)")
    return i, n


def shard(sequences: list[Sequence], index: int, count: int) -> list[Sequence]:
    """Part ``index`` (1-based) of ``count``: longest sequences first, each to the lightest part.

    Deterministic for a given list, so ``n`` machines given ``1/n`` .. ``n/n`` cover every sequence once.
    """
    loads = [0] * count
    parts: list[list[Sequence]] = [[] for _ in range(count)]
    for seq in sorted(sequences, key=lambda s: (-len(s.boxes), s.name)):
        k = min(range(count), key=lambda j: (loads[j], j))
        parts[k].append(seq)
        loads[k] += len(seq.boxes)
    chosen = {s.name for s in parts[index - 1]}
    return [s for s in sequences if s.name in chosen]


# ----------------------------------------------------------------------------------------------------
# Running


def _errors() -> tuple[type[BaseException], ...]:
    import cv2

    # What a bad sequence raises (unreadable frame, bad box, OpenCV or torch failure); anything else is a bug.
    return (OSError, ValueError, RuntimeError, cv2.error)


def run_sequence(tracker, job: Job, out_dir: Path, kind: str = "bdtrack", integer: bool = False) -> Outcome:
    """Tracks one sequence and writes its files; failures come back as a ``failed`` outcome."""
    boxes: list[tuple[float, ...]] = []
    times: list[float] = []
    exits: list[int] = []
    heads: list[int] = []
    fallbacks: list[int] = []
    try:
        frame = read_frame(job.frames[0], job.name)
        start = time.perf_counter()
        tracker.initialize(frame, job.init_box)
        times.append(time.perf_counter() - start)
        boxes.append(job.init_box)
        exits.append(0)
        heads.append(0)
        fallbacks.append(0)
        for path in job.frames[1:]:
            frame = read_frame(path, job.name)
            start = time.perf_counter()
            result = tracker.track(frame)
            times.append(time.perf_counter() - start)
            boxes.append(result.box)
            exits.append(int(result.exit_layer))
            heads.append(int(result.head_calls))
            fallbacks.append(int(kind == "opencv" and result.score == 0.0))
        rf.write_sequence(
            out_dir,
            job.name,
            np.asarray(boxes),
            times,
            exits=exits if kind == "bdtrack" else None,
            fallbacks=fallbacks if kind == "opencv" else None,
            integer=integer,
            heads=heads if kind == "bdtrack" else None,
        )
    except _errors() as err:
        log.error("sequence %s failed: %s", job.name, err)
        return Outcome(job.name, "failed", len(boxes), float(sum(times)), int(sum(fallbacks)), error=str(err))
    bdtrack = kind == "bdtrack" and len(exits) > 1
    mean_exit = float(np.mean(exits[1:])) if bdtrack else None
    mean_heads = float(np.mean(heads[1:])) if bdtrack else None
    return Outcome(
        job.name, "done", len(boxes), float(sum(times)), int(sum(fallbacks)), mean_exit, mean_head_calls=mean_heads
    )


_WORKER: dict = {}

_PR_SET_PDEATHSIG = 1  # from <linux/prctl.h>


def _die_with_parent(parent_pid: int) -> None:
    """Ends this worker when the evaluating process dies, however it dies (SIGKILL included).

    Linux: the kernel sends SIGKILL when the parent exits (``prctl(PR_SET_PDEATHSIG)``). Everywhere, and
    also for the case where the parent died before that call or where the kernel ties the signal to the
    thread that started the worker: a daemon thread that ends the process once its parent pid changes.
    """
    import signal
    import sys
    import threading

    if sys.platform.startswith("linux"):
        import ctypes
        import ctypes.util

        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) != 0:
            log.warning("prctl(PR_SET_PDEATHSIG) failed (errno %d); relying on the parent watchdog", ctypes.get_errno())
    if os.getppid() != parent_pid:
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(1)  # the evaluator is gone: nobody reads this worker's results

    threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


def _worker_init(spec: TrackerSpec, threads: int, out_dir: str, integer: bool, log_level: int, parent_pid: int) -> None:
    _die_with_parent(parent_pid)
    import cv2
    import torch

    logging.basicConfig(level=log_level, format="%(levelname)s %(name)s[%(process)d]: %(message)s")
    torch.set_num_threads(threads)
    cv2.setNumThreads(threads)
    _WORKER.update(spec=spec, out_dir=Path(out_dir), integer=integer, tracker=None)


def _worker_run(job: Job) -> Outcome:
    if _WORKER["tracker"] is None:
        _WORKER["tracker"] = build_tracker(_WORKER["spec"])
    return run_sequence(_WORKER["tracker"], job, _WORKER["out_dir"], _WORKER["spec"].kind, _WORKER["integer"])


@dataclass
class RunSummary:
    """The outcome of one ``evaluate`` call (written to ``eval_run*.json``)."""

    tracker: str
    dataset: str
    out_dir: str
    outcomes: list[Outcome] = field(default_factory=list)
    wall_seconds: float = 0.0

    def _by(self, status: str) -> list[Outcome]:
        return [o for o in self.outcomes if o.status == status]

    @property
    def done(self) -> list[Outcome]:
        return self._by("done")

    @property
    def skipped(self) -> list[Outcome]:
        return self._by("skipped")

    @property
    def failed(self) -> list[Outcome]:
        return self._by("failed")

    @property
    def frames(self) -> int:
        return sum(o.frames for o in self.done)

    @property
    def fps(self) -> float:
        seconds = sum(o.seconds for o in self.done)
        return self.frames / seconds if seconds > 0 else math.nan

    @property
    def fallbacks(self) -> int:
        return sum(o.fallbacks for o in self.done)

    def as_dict(self) -> dict:
        return {
            "tracker": self.tracker,
            "dataset": self.dataset,
            "out_dir": self.out_dir,
            "wall_seconds": self.wall_seconds,
            "done": len(self.done),
            "skipped": len(self.skipped),
            "failed": [{"name": o.name, "error": o.error} for o in self.failed],
            "frames": self.frames,
            "fps_frames_over_time": self.fps,
            "fallbacks": self.fallbacks,
            "sequences": [asdict(o) for o in self.outcomes],
        }


def evaluate(
    sequences: Iterable[Sequence],
    spec: TrackerSpec,
    out_dir: str | Path,
    *,
    dataset: str = "",
    workers: int = 1,
    threads: int | None = None,
    integer: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    isolate: bool = False,
    setup: dict | None = None,
) -> RunSummary:
    """Runs ``spec``'s tracker over ``sequences`` and writes ``<seq>.txt``/``<seq>_time.txt`` etc. to ``out_dir``.

    Args:
        sequences: The benchmark (or one shard of it).
        spec: The tracker to build (once per worker).
        out_dir: The results folder of this tracker on this dataset.
        dataset: Dataset name for the summary.
        workers: Worker processes; 1 runs in this process (unless ``isolate``).
        threads: Torch/OpenCV threads per worker (default: :func:`~bdtrack.utils.threads.default_threads`
            with worker processes; in this process the libraries' own default is kept).
        integer: Write pytracking/OSTrack tab-separated truncated integers instead of comma floats.
        overwrite: Rerun sequences that already have results.
        progress: Show a tqdm bar.
        isolate: With one worker, still track in a worker process, so that a native crash fails one
            sequence instead of the whole run (worker processes always isolate).
        setup: What decides the boxes (:func:`bdtrack.evaluation.eval_run.run_setup`); given, a folder
            with results of another setup is refused (:func:`~bdtrack.evaluation.results.check_setup`)
            and this one is recorded before the first result.
    """
    from tqdm import tqdm

    if workers < 1:
        raise ValueError(f"workers is {workers}; at least 1 is needed")
    out_dir = Path(out_dir)
    sequences = list(sequences)
    rf.check_names((s.name for s in sequences), out_dir)  # before anything is written
    if setup is not None:
        rf.check_setup(out_dir, setup, overwrite)
    summary = RunSummary(spec.label, dataset, str(out_dir))
    jobs: list[Job] = []
    for seq in sequences:
        if not overwrite and rf.is_done(out_dir, seq.name):
            summary.outcomes.append(Outcome(seq.name, "skipped", len(seq.boxes)))
            continue
        try:
            jobs.append(make_job(seq))
        except ValueError as err:
            log.error("%s", err)
            summary.outcomes.append(Outcome(seq.name, "failed", error=str(err)))
    if summary.skipped:
        log.info("%d sequences already have results in %s; skipped", len(summary.skipped), out_dir)
    jobs.sort(key=lambda j: -len(j.frames))  # longest first balances the workers
    start = time.perf_counter()
    # Built here also to check the spec before any worker starts or any file is written.
    tracker = build_tracker(spec) if jobs else None
    out_dir.mkdir(parents=True, exist_ok=True)
    if setup is not None and jobs:
        rf.write_setup(out_dir, setup)
    if jobs:
        pooled = isolate or workers > 1
        if pooled:
            tracker = None  # each worker builds its own; free this one (and its device memory)
            outcomes = _pooled_outcomes(jobs, spec, out_dir, min(workers, len(jobs)), threads, integer)
        else:
            outcomes = _outcomes(tracker, jobs, spec, out_dir, threads, integer)
        bar = tqdm(total=len(jobs), desc=f"{spec.label} {dataset}".strip(), unit="seq", disable=not progress)
        with contextlib.closing(outcomes), bar:  # an interrupted run shuts its workers down
            for outcome in outcomes:
                summary.outcomes.append(outcome)
                bar.update(1)
                bar.set_postfix(failed=len(summary.failed), fps=f"{summary.fps:.1f}")
    summary.wall_seconds = time.perf_counter() - start
    return summary


def _outcomes(
    tracker, jobs: list[Job], spec: TrackerSpec, out_dir: Path, threads: int | None, integer: bool
) -> Iterator[Outcome]:
    """Every job in this process, one after the other."""
    if threads:
        import cv2
        import torch

        torch.set_num_threads(threads)
        cv2.setNumThreads(threads)
    for job in jobs:
        yield run_sequence(tracker, job, out_dir, spec.kind, integer)


def _terminate_workers(pool: ProcessPoolExecutor) -> None:
    """Ends the pool's processes now: ``shutdown`` alone would wait for the sequences in flight."""
    # The executor keeps its processes in ``_processes`` (pid → Process); it has no public handle on them.
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        if process.is_alive():
            process.terminate()


CRASH_MESSAGE = (
    "the worker process died while tracking this sequence (a native crash in the tracker, or killed, "
    "e.g. out of memory); the other sequences went on"
)


def _pooled_outcomes(
    jobs: list[Job], spec: TrackerSpec, out_dir: Path, n: int, threads: int | None, integer: bool
) -> Iterator[Outcome]:
    """The jobs in ``n`` worker processes, at most one job in flight per worker, so that when a worker
    dies the suspects are known: alone in flight, the job fails; with others, each suspect is run again
    alone in a fresh pool and fails only if it kills its worker there too."""
    ctx = mp.get_context("spawn")  # no fork of a process that holds torch threads
    level = logging.getLogger().getEffectiveLevel()
    init = (spec, threads or default_threads(n), str(out_dir), integer, level, os.getpid())
    queue, suspects = deque(jobs), deque()
    while queue or suspects:
        alone = not queue  # only suspects left: one at a time
        width = 1 if alone else n
        source = suspects if alone else queue
        pool = ProcessPoolExecutor(width, mp_context=ctx, initializer=_worker_init, initargs=init)
        in_flight: dict[Future, Job] = {}
        crashed = False
        aborted = True  # until the loop below ends normally: an interrupt, SIGTERM or close() ends the workers
        try:
            while (source or in_flight) and not crashed:
                while source and len(in_flight) < width:
                    job = source.popleft()
                    try:
                        in_flight[pool.submit(_worker_run, job)] = job
                    except BrokenProcessPool:
                        source.appendleft(job)  # never started: not a suspect
                        crashed = True
                        break
                finished, _ = wait(in_flight, return_when=FIRST_COMPLETED)
                for future in finished:
                    try:
                        outcome = future.result()
                    except BrokenProcessPool:
                        crashed = True
                        continue
                    del in_flight[future]
                    yield outcome
            aborted = False
        finally:
            if aborted:
                _terminate_workers(pool)
            pool.shutdown(wait=not aborted, cancel_futures=True)
        lost = []
        for future, job in in_flight.items():
            if future.done() and not future.cancelled() and future.exception() is None:
                yield future.result()  # finished before the pool broke
            else:
                lost.append(job)
        if len(lost) == 1 or (alone and lost):
            for job in lost:
                log.error("sequence %s failed: %s", job.name, CRASH_MESSAGE)
                yield Outcome(job.name, "failed", error=CRASH_MESSAGE)
        elif lost:
            names = ", ".join(j.name for j in lost)
            log.warning(
                "a worker process died with %d sequences in flight (%s); each runs again alone", len(lost), names
            )
            suspects.extend(lost)

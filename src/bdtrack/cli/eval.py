"""``bdtrack eval --dataset NAME --root PATH``: one-pass evaluation of BDTrack or an OpenCV peer.

Writes ``<seq>.txt``, ``<seq>_time.txt`` (and ``<seq>_exit.txt`` for BDTrack, with ``<seq>_heads.txt``
under the patience and confidence policies, ``<seq>_fallback.txt`` for OpenCV trackers) into ``--out``
(default ``results/<tracker>/<dataset>``), plus ``eval_run.json`` with what this call did (for BDTrack
also the exit policy, model config and weights fingerprint). Score them with ``bdtrack analyze``. The
command reads its arguments and builds the tracker's spec; the run and its record are
:func:`bdtrack.evaluation.eval_run.run_benchmark`.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from typing import TYPE_CHECKING

from bdtrack.cli.options import (
    UsageError,
    add_backend_arguments,
    add_checkpoint_arguments,
    add_command,
    add_dataset_arguments,
    add_device_argument,
    add_exit_policy_argument,
    add_progress_argument,
    add_threads_argument,
    add_track_override_argument,
    add_tracker_argument,
    check_network_options,
    positive_int,
    select_sequences,
)

if TYPE_CHECKING:
    from bdtrack.evaluation.runner import TrackerSpec


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "eval",
        help="run a tracker over a benchmark and write pytracking-style result files",
        description="Run BDTrack or an OpenCV tracker once over every sequence of a benchmark (one-pass "
        "evaluation) and write one result file per sequence to --out; finished sequences are kept when a "
        "run is stopped and skipped when it is started again. Score them with 'bdtrack analyze'.",
        examples=[
            "bdtrack eval --dataset uav123 --root /data/UAV123 --weights model.safetensors --workers 4",
            "bdtrack eval --dataset uav123 --root /data/UAV123 --tracker opencv:csrt --threads 1",
        ],
    )
    add_dataset_arguments(p, "benchmark name (uav123, uav123_10fps, uavdt, dtb70, ...)")
    add_tracker_argument(p)
    add_checkpoint_arguments(p)
    add_exit_policy_argument(p)
    add_track_override_argument(p)
    add_device_argument(p)
    add_backend_arguments(p)
    p.add_argument(
        "--workers", type=positive_int, default=1, help="worker processes, each with its own tracker (default 1)"
    )
    add_threads_argument(p, per=" in each worker (auto and all share the cores among the workers)")
    p.add_argument(
        "--isolate",
        action="store_true",
        help="with --workers 1, still track in a worker process: a native crash (OpenCV's Boosting) fails "
        "that sequence only (worker processes always isolate)",
    )
    p.add_argument("--out", help="results folder (default: results/<name>/<dataset>)")
    p.add_argument("--name", help="tracker name in the default results path (default: bdtrack or opencv-NAME)")
    p.add_argument("--shard", metavar="I/N", help="run part I of N (1-based) of the benchmark")
    p.add_argument("--sequences", help="comma-separated sequence names to run (default: all)")
    p.add_argument(
        "--int-results",
        action="store_true",
        help="write pytracking/OSTrack results: tab-separated, truncated to integers",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="rerun sequences that already have results (also: replace a --out folder's run of another setup)",
    )
    add_progress_argument(p)
    p.set_defaults(func=run)


def tracker_spec(args: argparse.Namespace, threads: int):
    from bdtrack.evaluation.runner import TrackerSpec, parse_tracker

    check_network_options(args)
    kind, name = parse_tracker(args.tracker)
    if kind == "dcf":
        from bdtrack.tracking.dcf import DCFTracker, dcf_option_strings, dcf_options

        try:  # refused before any sequence runs: the types, then the ranges
            options = dcf_options(args.override)
            DCFTracker(**{**options, "runtime": "torch"})
        except ValueError as e:
            raise UsageError(f"-o: {e}" if str(e).startswith("DCFTracker") else str(e)) from None
        # Every option is recorded, so that a resumed run with others is refused; OpenVINO's threads, when it
        # computes the features.
        return TrackerSpec(kind, name, track_overrides=dcf_option_strings(options), threads=threads)
    if kind in ("opencv", "correlation", "static"):
        if args.override:
            raise UsageError(f"-o {' -o '.join(args.override)} given, but --tracker {args.tracker} has no options")
        return TrackerSpec(kind, name)
    overrides = (f"exit_policy={args.exit_policy}", *args.override)
    return TrackerSpec(
        "bdtrack",
        "",
        args.weights,
        tuple(overrides),
        args.device,
        args.model,
        backend=args.backend,
        precision=args.precision,
        export_dir=args.export_dir or None,
        threads=threads,  # ONNX Runtime's and OpenVINO's; PyTorch's are set per worker process
        trust_pickle=args.trust_pickle,
    )


def resolve_backend(spec: TrackerSpec) -> tuple[TrackerSpec, str | None]:
    """``spec`` with backend ``auto`` replaced by what it picks here, and the line saying it (None for a
    tracker without a network). The tracker is built once in this process (for ``auto`` and the exported
    backends), so that every worker runs the same backend and reuses one export (and int8 graphs) from the
    cache instead of making them side by side."""
    import dataclasses

    from bdtrack.evaluation.runner import build_tracker

    if spec.kind != "bdtrack":
        return spec, None
    if spec.backend == "torch":
        return spec, "backend torch"
    choice = build_tracker(spec).backend
    if choice.requested != "auto":
        return spec, choice.describe()
    return dataclasses.replace(spec, backend=choice.backend), choice.describe()


@contextlib.contextmanager
def _sigterm_exits(out) -> Iterator[None]:
    """SIGTERM (``timeout``, schedulers) unwinds like Ctrl-C: the runner ends its workers, finished
    sequences stay in ``out``, and the exit status is 128 + SIGTERM."""
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers can only be set from the main thread
        return

    def stop(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    except SystemExit:
        print(f"bdtrack eval: stopped by SIGTERM; finished sequences are kept in {out}", file=sys.stderr)
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from bdtrack.data.catalog import get_dataset
    from bdtrack.data.registry import resolve_root
    from bdtrack.evaluation.eval_run import run_benchmark
    from bdtrack.evaluation.runner import parse_shard
    from bdtrack.utils.threads import resolve_threads

    threads = resolve_threads(args.threads, args.workers)
    spec = tracker_spec(args, threads)
    dataset = get_dataset(args.dataset)
    root = resolve_root(dataset, args.root)
    split = args.split if args.split is not None else dataset.splits[0]
    sequences = dataset.load(root, split)
    sequences = select_sequences(sequences, args.sequences, f"{args.dataset} at {root}")
    shard_of = parse_shard(args.shard) if args.shard else None
    out = Path(args.out) if args.out else Path("results") / (args.name or spec.label) / args.dataset
    spec, backend_line = resolve_backend(spec)
    if backend_line:
        print(f"{backend_line}, precision {args.precision}", flush=True)
    with _sigterm_exits(out):
        result = run_benchmark(
            sequences,
            spec,
            out,
            dataset=args.dataset,
            root=root,
            split=split,
            shard_of=shard_of,
            name=args.name,
            backend=backend_line,
            workers=args.workers,
            threads=threads,
            integer=args.int_results,
            overwrite=args.overwrite,
            progress=not args.no_progress,
            isolate=args.isolate,
        )
    print("\n".join(result.lines()))
    return 1 if result.summary.failed else 0

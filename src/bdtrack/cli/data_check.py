"""``bdtrack data check NAME ROOT``: does a dataset tree have the layout its loader expects?

Works for every name in :func:`bdtrack.data.catalog.all_datasets` (training sets and benchmarks). The
generic part: the annotations parse, every sequence has as many frames as boxes, every frame file
exists, the first and last frame of each sequence decode (``--decode all``: every frame; a truncated
JPEG counts as undecodable), sequence names are unique and stay inside a results folder, invalid rows
(NaN, w ≤ 0 or h ≤ 0) are counted. Then the dataset's own ``check`` (official lengths or counts)
runs. Every problem is reported, not only the first. Exit status 0 when no problem was found, 1 otherwise.
"""

from __future__ import annotations

import argparse

from bdtrack.cli.options import add_command, add_progress_argument


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "check",
        help="check a dataset tree against its expected layout and official lengths",
        description="Check a dataset tree before training or evaluation: the expected layout, the official "
        "sequence lengths, annotation files, and that frames decode; every problem names its file and line.",
        examples=[
            "bdtrack data check uav123 /data/UAV123",
            "bdtrack data check got10k /data/GOT-10k --split train --decode all",
            "bdtrack data check --list",
        ],
    )
    p.add_argument("name", nargs="?", help="dataset name (uav123, dtb70, got10k, ...; --list lists them)")
    p.add_argument("root", nargs="?", help="dataset root (default: $BDTRACK_DATA/<default folder>)")
    p.add_argument("--split", help="split or subset (default: the dataset's first)")
    p.add_argument(
        "--decode",
        choices=("ends", "all", "none"),
        default="ends",
        help="which frames to decode: first and last of each sequence (default), all, or none",
    )
    p.add_argument("--max-sequences", type=int, default=0, help="check only the first N sequences (0: all)")
    add_progress_argument(p)
    p.add_argument("--list", action="store_true", help="list the dataset names and exit")
    p.set_defaults(func=run)


def check_tree(
    name: str,
    root: str | None,
    split: str | None = None,
    decode: str = "ends",
    max_sequences: int = 0,
    progress: bool = False,
):
    """Runs the generic and the dataset's own checks; returns the :class:`~bdtrack.data.registry.CheckReport`."""
    from tqdm import tqdm

    from bdtrack.data.annotations import AnnotationError
    from bdtrack.data.catalog import get_dataset
    from bdtrack.data.registry import CheckReport, DatasetLayoutError, collect_problems, resolve_root
    from bdtrack.data.sequence import FrameReadError, length_mismatch, read_frame
    from bdtrack.evaluation.results import check_names

    spec = get_dataset(name)
    path = resolve_root(spec, root)
    split = split if split is not None else spec.splits[0]
    report = CheckReport(dataset=name, root=str(path))
    try:
        with collect_problems() as unloadable:  # every sequence that cannot be loaded, not only the first
            sequences = spec.load(path, split)
    except (DatasetLayoutError, AnnotationError, OSError, ValueError) as err:  # JSON, CSV errors are ValueErrors
        report.problems.append(f"cannot load: {err}")
        return report
    report.problems.extend(f"cannot load a sequence: {problem}" for problem in unloadable)
    try:
        check_names((s.name for s in sequences), "--out")
    except ValueError as err:
        report.problems.append(str(err))
    if max_sequences > 0 and len(sequences) > max_sequences:
        report.notes.append(f"checked the first {max_sequences} of {len(sequences)} sequences")
        sequences = sequences[:max_sequences]
    report.sequences = len(sequences)
    for seq in tqdm(sequences, desc=f"check {name}", unit="seq", disable=not progress):
        report.frames += len(seq.boxes)
        report.invalid_rows += seq.invalid_rows
        if len(seq.frames) != len(seq.boxes):
            report.problems.append(length_mismatch(seq.name, len(seq.frames), len(seq.boxes)))
        missing = [i for i, p in enumerate(seq.frames) if not p.is_file()]
        if missing:
            report.problems.append(f"{seq.name}: {len(missing)} frame files missing (first: {seq.frames[missing[0]]})")
        if decode == "none" or not seq.frames:
            continue
        indices = range(len(seq.frames)) if decode == "all" else sorted({0, len(seq.frames) - 1})
        skip = set(missing)
        for index in indices:
            if index in skip:
                continue
            frame = seq.frames[index]
            try:
                read_frame(frame, seq.name)
            except FrameReadError as err:
                report.problems.append(str(err))
    if spec.check is not None and sequences:
        spec.check(path, split, sequences, report)
    return report


def run(args: argparse.Namespace) -> int:
    from bdtrack.data.catalog import all_datasets

    if args.list or not args.name:
        for name, spec in sorted(all_datasets().items()):
            print(f"{name:16s} {spec.description}")
        return 0 if args.list else 2
    report = check_tree(args.name, args.root, args.split, args.decode, args.max_sequences, not args.no_progress)
    print(f"dataset {report.dataset} at {report.root}")
    print(
        f"  {report.sequences} sequences, {report.frames} frames, {report.invalid_rows} invalid rows "
        "(NaN or w<=0 or h<=0, kept and counted)"
    )
    for note in report.notes:
        print(f"  note: {note}")
    for problem in report.problems[:50]:
        print(f"  PROBLEM: {problem}")
    if len(report.problems) > 50:
        print(f"  ... and {len(report.problems) - 50} more problems")
    print("OK" if report.ok else f"{len(report.problems)} problem(s) found")
    return 0 if report.ok else 1

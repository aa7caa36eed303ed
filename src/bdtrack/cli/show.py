"""``bdtrack show``: draw result folders onto their sequence, as a video or a contact sheet."""

from __future__ import annotations

import argparse
from pathlib import Path

from bdtrack.cli.options import add_command, add_dataset_arguments


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "show",
        help="draw result folders onto a sequence (video or contact sheet, with a legend)",
        description="Draw the boxes of one or more result folders (pytracking <seq>.txt) and the ground truth "
        "onto a benchmark sequence: an MP4, or a PNG contact sheet when --out ends in .png. Each tracker has "
        "the colour of the report's plots; the ground truth is drawn last, in white.",
        examples=[
            "bdtrack show --dataset realclips --root ~/.cache/bdtrack/realclips --sequence bikes_cyclist "
            "--results results/bdtrack/realclips results/opencv-csrt/realclips --out cyclist.mp4",
            "bdtrack show --dataset realclips --root ~/.cache/bdtrack/realclips --sequence bikes_cyclist "
            "--results results/bdtrack/realclips --out cyclist.png --every 5",
        ],
    )
    add_dataset_arguments(p, "benchmark name (uav123, realclips, ...)")
    p.add_argument("--sequence", required=True, help="sequence name")
    p.add_argument(
        "--results", nargs="+", required=True, metavar="DIR", help="result folders; a tracker is named by its folder"
    )
    p.add_argument("--names", nargs="+", help="tracker names for the legend, one per --results folder")
    p.add_argument("--out", required=True, help="output .mp4 (video) or .png (contact sheet)")
    p.add_argument("--every", type=int, default=10, help="contact sheet: every N-th frame (default: 10)")
    p.add_argument("--fps", type=float, default=25.0, help="video frame rate (default: 25)")
    p.add_argument("--no-gt", action="store_true", help="do not draw the ground truth")
    p.set_defaults(func=run)


def tracker_name(folder: Path, dataset: str) -> str:
    """``results/opencv-csrt/realclips`` → ``opencv-csrt``; a flat folder is named by itself."""
    folder = folder.resolve()
    return folder.parent.name if folder.name == dataset else folder.name


def run(args: argparse.Namespace) -> int:
    from bdtrack.data.catalog import get_dataset
    from bdtrack.data.registry import resolve_root
    from bdtrack.evaluation.overlay import contact_sheet, write_video
    from bdtrack.evaluation.results import find_result, read_result

    out = Path(args.out)
    if out.suffix.lower() not in (".mp4", ".png"):
        raise ValueError(f"--out {args.out!r} must end in .mp4 (video) or .png (contact sheet)")
    if args.every < 1:
        raise ValueError(f"--every {args.every} must be at least 1")
    if args.names and len(args.names) != len(args.results):
        raise ValueError(f"--names gives {len(args.names)} names for {len(args.results)} --results folders")
    folders = [Path(r) for r in args.results]
    names = args.names or [tracker_name(f, args.dataset) for f in folders]
    if len(set(names)) != len(names):
        raise ValueError(f"two --results folders have the same tracker name ({names}); pass --names")
    boxes = {}
    for name, folder in zip(names, folders, strict=True):
        path = find_result(folder, args.sequence)
        if path is None:
            raise FileNotFoundError(f"--results {str(folder)!r} has no result file for sequence {args.sequence!r}")
        boxes[name] = read_result(path)
    spec = get_dataset(args.dataset)
    root = resolve_root(spec, args.root)
    sequences = spec.load(root, args.split or spec.splits[0])
    seq = next((s for s in sequences if s.name == args.sequence), None)
    if seq is None:
        raise ValueError(f"--sequence {args.sequence!r} is not in {args.dataset} at {root}")
    gt = None if args.no_gt else seq.boxes
    if out.suffix.lower() == ".png":
        contact_sheet(seq.frames, boxes, gt, out, every=args.every)
    else:
        write_video(seq.frames, boxes, gt, out, fps=args.fps)
    print(f"{out}: {len(seq)} frames of {args.sequence}, trackers {', '.join(names)}")
    return 0

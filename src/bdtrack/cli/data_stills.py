"""``bdtrack data stills``: photographs with random part-of-scene targets, as a COCO tree for training."""

from __future__ import annotations

import argparse
from pathlib import Path

from bdtrack.cli.options import UsageError, add_command, positive_int


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "stills",
        help="photographs with random part-of-scene targets, as a COCO tree (still-image training pairs)",
        description="Write a COCO-layout tree (annotations/instances_train2017.json, images/train2017/) whose "
        "targets are random boxes of the given photographs, drawn from --seed: train on it with "
        "{name: coco, root: OUT}. The package photos of the synthetic generator's train pool are added with "
        "--package-photos (its test photos never are). See src/bdtrack/data/stills.py.",
        examples=[
            "bdtrack data stills --out data/stills --package-photos",
            "bdtrack data stills --out data/stills --photos ~/photos --boxes-per-image 20 --seed 7",
        ],
    )
    p.add_argument("--out", required=True, help="output folder (the COCO root)")
    p.add_argument("--photos", action="append", default=[], metavar="FOLDER", help="a folder of photos (repeatable)")
    p.add_argument("--package-photos", action="store_true", help="add the generator's train-pool package photos")
    p.add_argument("--boxes-per-image", type=positive_int, default=40, help="targets per photo (default: 40)")
    p.add_argument("--seed", type=int, default=0, help="seed of the boxes (default: 0)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from bdtrack.data.sequence import read_frame
    from bdtrack.data.stills import StillsSettings, list_photos, package_train_photos, write_stills

    if not args.photos and not args.package_photos:
        raise UsageError("give --photos FOLDER and/or --package-photos")
    photos = package_train_photos() if args.package_photos else []
    for folder in args.photos:
        photos += [(path.stem, read_frame(path)) for path in list_photos(Path(folder))]
    summary = write_stills(Path(args.out), photos, StillsSettings(boxes_per_image=args.boxes_per_image), args.seed)
    print(f"{args.out}: {summary['images']} photos, {summary['annotations']} targets (seed {summary['seed']})")
    return 0

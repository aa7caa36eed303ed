"""Training-pair loader throughput (samples/s) on a GOT-10k-layout tree written here. Not a test.

    python benchmarks/loader_throughput.py --frame-size 1280x720 --workers 0 2 --batches 20

Writes ``--sequences`` sequences of ``--frames`` textured JPEG frames (GOT-10k layout) into a temporary
folder (or ``--root``), then times ``bdtrack.data.sampler.build_loader`` with the paper's crops (128 /
256) and augmentation. The first batch (worker start-up) is not timed.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from bdtrack.data.config import DataConfig, DatasetEntry
from bdtrack.data.sampler import build_loader, load_sources


def write_tree(root: Path, sequences: int, frames: int, size: tuple[int, int], seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    w, h = size
    names = [f"GOT-10k_Train_{k + 1:06d}" for k in range(sequences)]
    for name in names:
        seq = root / "train" / name
        seq.mkdir(parents=True, exist_ok=True)
        # A smooth random background with noise: JPEG sizes and decode times close to real footage.
        base = cv2.resize(rng.integers(0, 255, (h // 16, w // 16, 3), dtype=np.uint8), (w, h))
        bw, bh = w // 8, h // 8
        boxes = []
        for i in range(frames):
            img = base.copy()
            img = cv2.add(img, rng.integers(0, 24, img.shape, dtype=np.uint8))
            x, y = int(w * 0.2 + i * 3) % (w - bw), int(h * 0.3 + i * 2) % (h - bh)
            img[y : y + bh, x : x + bw] = (40, 80, 220)
            cv2.imwrite(str(seq / f"{i + 1:08d}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 90])
            boxes.append(f"{x},{y},{bw},{bh}")
        (seq / "groundtruth.txt").write_text("\n".join(boxes) + "\n")
        (seq / "absence.label").write_text("0\n" * frames)
        (seq / "cover.label").write_text("8\n" * frames)
    (root / "train" / "list.txt").write_text("\n".join(names) + "\n")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", type=Path, help="write/reuse the tree here (default: a temporary folder)")
    p.add_argument("--sequences", type=int, default=8)
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--frame-size", default="1280x720", help="WxH of the frames")
    p.add_argument("--workers", type=int, nargs="+", default=[0, 2])
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--batches", type=int, default=10, help="timed batches per setting")
    args = p.parse_args()
    w, h = (int(v) for v in args.frame_size.lower().split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        root = args.root or Path(tmp)
        if not (root / "train" / "list.txt").is_file():
            write_tree(root, args.sequences, args.frames, (w, h))
        n = args.batch_size * (args.batches + 1)
        cfg = DataConfig(datasets=(DatasetEntry("got10k", root=str(root), split="train"),), samples_per_epoch=n)
        sources = load_sources(cfg)
        print(
            f"GOT-10k layout, {args.sequences} sequences x {args.frames} frames of {w}x{h}; crops 128/256; "
            f"batch {args.batch_size}"
        )
        for workers in args.workers:
            loader = build_loader(cfg, batch_size=args.batch_size, sources=sources, num_workers=workers)
            it = iter(loader)
            next(it)
            start = time.perf_counter()
            count = sum(batch["search"].shape[0] for batch in it)
            dt = time.perf_counter() - start
            print(f"workers={workers}: {count / dt:.1f} samples/s ({count} samples in {dt:.2f} s)")
            del it, loader


if __name__ == "__main__":
    main()

"""Rebuilds the photographs of the hybrid model's still-image pairs from the packages listed in photos.tsv.

    apt-get install plasma-workspace-wallpapers mate-backgrounds      # and opencv-doc (or its extracted .deb)
    python benchmarks/stills/build_photos.py OUT [--opencv-doc ROOT]
    bdtrack data stills --out STILLS --package-photos --photos OUT/backgrounds --photos OUT/opencv \
        --boxes-per-image 150 --seed 2

Each row names a file of a Debian package (or of an installed Python module: ``python:MODULE``), the square
cut from it (x, y, side; wallpapers keep a part without sky) and its licence. Squares are written as JPEG
(quality 92), at most 1920 px a side; opencv-doc's photos are copied as they are. ``--opencv-doc`` is the
root an extracted opencv-doc .deb lies under (``apt-get download opencv-doc && dpkg-deb -x *.deb ROOT``)
when the package is not installed.
"""

from __future__ import annotations

import argparse
import importlib.util
import shutil
from pathlib import Path

import cv2

HERE = Path(__file__).parent


def rows() -> list[list[str]]:
    lines = (HERE / "photos.tsv").read_text().splitlines()
    return [line.split("\t") for line in lines if line and not line.startswith("#")]


def source_path(package: str, path: str, opencv_root: Path | None) -> Path:
    if package.startswith("python:"):
        spec = importlib.util.find_spec(package.removeprefix("python:"))
        if spec is None or spec.origin is None:
            raise SystemExit(f"{package} is not installed (needed for {path})")
        return Path(spec.origin).parent / path
    if package == "opencv-doc" and opencv_root is not None:
        return opencv_root / path.lstrip("/")
    return Path(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--opencv-doc", type=Path, help="root of an extracted opencv-doc .deb")
    args = parser.parse_args()
    for folder, name, package, path, crop, _licence in rows():
        src = source_path(package, path, args.opencv_doc)
        if not src.is_file():
            raise SystemExit(f"{src} is missing: install the Debian package {package}")
        target = args.out / folder / name
        target.parent.mkdir(parents=True, exist_ok=True)
        if folder == "opencv":
            shutil.copyfile(src, target)
            continue
        image = cv2.imread(str(src), cv2.IMREAD_COLOR)
        if image is None:
            raise SystemExit(f"{src} cannot be decoded")
        if crop != "whole":
            x, y, side = (int(v) for v in crop.split(","))
            image = image[y : y + side, x : x + side]
        if max(image.shape[:2]) > 1920:
            f = 1920 / max(image.shape[:2])
            size = (round(image.shape[1] * f), round(image.shape[0] * f))
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(target), image, [cv2.IMWRITE_JPEG_QUALITY, 92])
    print(f"{len(rows())} photos -> {args.out}")


if __name__ == "__main__":
    main()

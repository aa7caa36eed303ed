"""Listing the image files of a folder: frame folders of datasets and benchmarks, ``bdtrack track DIR``,
the synthetic generator's ``--backgrounds`` / ``--objects``. One lister, with the order and the suffixes
as parameters, so every caller keeps its own rule:

* natural order of the file name (``frame2.jpg`` before ``frame10.jpg``): :func:`natural_order`, the
  default;
* frame-number order (the last run of digits in the stem; files without one last): :func:`number_order`,
  what the benchmark loaders use, so a stray ``cover.jpg`` beside ``img000001.jpg`` … falls to the end.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

# What dataset and benchmark frame folders hold.
FRAME_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")
# Every still-image format OpenCV reads that users hand in (``bdtrack track DIR``, the synth's folders).
IMAGE_SUFFIXES = (*FRAME_SUFFIXES, ".tif", ".tiff", ".webp")

_DIGITS = re.compile(r"(\d+)")


def natural_key(text: str) -> tuple:
    """Sort key that orders ``car2`` before ``car10`` (digit runs as numbers, the rest case-folded)."""
    return tuple(int(part) if part.isdigit() else part.lower() for part in _DIGITS.split(text))


def frame_number(path: Path) -> int | None:
    """The last run of digits in a file's stem (``img000123`` → 123), or None."""
    runs = _DIGITS.findall(Path(path).stem)
    return int(runs[-1]) if runs else None


def natural_order(path: Path) -> tuple:
    """Natural order of the file name; names equal under it (``01.jpg``, ``1.jpg``) by the name itself."""
    return natural_key(path.name), path.name


def number_order(path: Path) -> tuple:
    """Frame number order; files without a number last; ties by name."""
    n = frame_number(path)
    return n is None, n or 0, path.name


def list_images(
    folder: str | Path,
    suffixes: tuple[str, ...] = FRAME_SUFFIXES,
    order: Callable[[Path], object] = natural_order,
    missing_ok: bool = False,
) -> list[Path]:
    """The files of ``folder`` whose suffix (any case) is in ``suffixes``, sorted by ``order``.

    Args:
        folder: The folder (not searched recursively; sub-folders are never listed).
        suffixes: Lower-case suffixes with the dot.
        order: Sort key of a path: :func:`natural_order`, :func:`number_order` or any other.
        missing_ok: Return ``[]`` for a folder that does not exist instead of raising.

    Raises:
        FileNotFoundError: ``folder`` is not a folder (unless ``missing_ok``).
    """
    folder = Path(folder)
    if not folder.is_dir():
        if missing_ok:
            return []
        raise FileNotFoundError(f"image folder {str(folder)!r} does not exist or is not a folder")
    files = [p for p in folder.iterdir() if p.suffix.lower() in suffixes and p.is_file()]
    return sorted(files, key=order)

"""The one image-folder lister: its two orders, suffixes, sub-folders and missing folders."""

from __future__ import annotations

from pathlib import Path

import pytest

from bdtrack.data.frames import (
    FRAME_SUFFIXES,
    IMAGE_SUFFIXES,
    frame_number,
    list_images,
    natural_key,
    number_order,
)


def touch(folder: Path, *names: str) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        (folder / name).write_bytes(b"")


def names(paths: list[Path]) -> list[str]:
    return [p.name for p in paths]


def test_natural_order_is_numeric_and_case_folded(tmp_path: Path) -> None:
    touch(tmp_path, "frame10.jpg", "frame2.JPG", "Frame1.png", "frame3.bmp", "notes.txt", "frame4.tif")
    assert names(list_images(tmp_path)) == ["Frame1.png", "frame2.JPG", "frame3.bmp", "frame10.jpg"]
    assert names(list_images(tmp_path, IMAGE_SUFFIXES))[-2:] == ["frame4.tif", "frame10.jpg"]
    assert natural_key("car10") > natural_key("car2") and natural_key("A1") == natural_key("a1")


def test_ties_under_the_natural_key_are_broken_by_name(tmp_path: Path) -> None:
    touch(tmp_path, "1.jpg", "01.jpg", "001.jpg")
    assert names(list_images(tmp_path)) == ["001.jpg", "01.jpg", "1.jpg"]


def test_number_order_puts_files_without_a_number_last(tmp_path: Path) -> None:
    touch(tmp_path, "img0000010.jpg", "cover.jpg", "img0000002.jpg", "b_1.jpg")
    assert names(list_images(tmp_path, order=number_order)) == [
        "b_1.jpg",
        "img0000002.jpg",
        "img0000010.jpg",
        "cover.jpg",
    ]
    # Natural order, by contrast, sorts the name's text first.
    assert names(list_images(tmp_path)) == ["b_1.jpg", "cover.jpg", "img0000002.jpg", "img0000010.jpg"]
    assert frame_number(Path("seq2_000123.png")) == 123 and frame_number(Path("cover.jpg")) is None


def test_sub_folders_are_not_images_and_missing_folders(tmp_path: Path) -> None:
    touch(tmp_path, "1.jpg")
    (tmp_path / "2.jpg").mkdir()
    assert names(list_images(tmp_path)) == ["1.jpg"]
    assert list_images(tmp_path / "nope", missing_ok=True) == []
    with pytest.raises(FileNotFoundError, match=r"image folder '.*nope' does not exist"):
        list_images(tmp_path / "nope")
    assert set(FRAME_SUFFIXES) < set(IMAGE_SUFFIXES)

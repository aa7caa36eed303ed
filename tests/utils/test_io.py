"""Atomic writes: content, no temporary file left behind, the old file kept on failure, usual permissions."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from bdtrack.utils.io import atomic_path, atomic_write_bytes, atomic_write_text


def test_writes_replace_the_target_and_leave_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "result.txt"
    atomic_write_text(path, "one\n")
    atomic_write_bytes(path, b"two\n")
    assert path.read_bytes() == b"two\n"
    assert sorted(p.name for p in path.parent.iterdir()) == ["result.txt"]


def test_a_failed_write_keeps_the_previous_file(tmp_path: Path) -> None:
    path = tmp_path / "ckpt.pt"
    atomic_write_text(path, "old")
    with pytest.raises(RuntimeError, match="killed"), atomic_path(path) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed")
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["ckpt.pt"]


def test_files_get_the_permissions_of_a_plain_open(tmp_path: Path) -> None:
    # mkstemp creates 0600 files; results and checkpoints must be as readable as any other file (umask).
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        with atomic_path(tmp_path / "b.bin") as tmp:
            tmp.write_bytes(b"x")
        os.umask(0o077)
        atomic_write_text(tmp_path / "c.txt", "x")
        (tmp_path / "a.txt").chmod(0o640)
        atomic_write_text(tmp_path / "a.txt", "y")  # an existing file keeps its mode
    finally:
        os.umask(old)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in tmp_path.iterdir()}
    assert modes == {"a.txt": 0o640, "b.bin": 0o644, "c.txt": 0o600}

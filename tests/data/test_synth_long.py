"""The long split (UAV20L-like): several full occlusions and out-of-view exits, re-entries elsewhere."""

from pathlib import Path

import numpy as np
import pytest

from bdtrack.data.synth import SynthError, generate_sequence, write_benchmark


def _gaps(boxes: np.ndarray) -> list[tuple[int, int]]:
    """(first frame, length) of every run of NaN boxes."""
    visible = np.isfinite(boxes).all(axis=1)
    runs, start = [], None
    for t, v in enumerate(np.append(visible, True)):
        if not v and start is None:
            start = t
        elif v and start is not None:
            runs.append((start, t - start))
            start = None
    return runs


def test_a_long_sequence_loses_the_target_several_times_and_gets_it_back():
    seq = generate_sequence(split="long", index=0, size=(160, 90), frames=600)
    assert seq.meta["name"] == "synth_long_0001" and len(seq.frames) == 600
    full = [t for kind, t in seq.meta["planned_occlusions"] if kind == "full"]
    assert len(full) >= 3 and min(np.diff(sorted(full))) > 0
    gaps = _gaps(seq.boxes)
    assert len(gaps) >= 3 and all(length >= 5 for _, length in gaps[:3])
    assert all(start + length < 600 for start, length in gaps)  # the target comes back every time
    assert seq.attributes["FOC"] and seq.attributes["OV"]
    # A re-entry elsewhere: after some gap the target's centre is far from where it left the frame.
    h, w = 90, 160
    moved = []
    for start, length in gaps:
        if start + length + 1 < 600:
            before, after = seq.boxes[start - 1], seq.boxes[start + length]
            moved.append(np.hypot(*((after[:2] + after[2:] / 2) - (before[:2] + before[2:] / 2))) / np.hypot(w, h))
    assert max(moved) > 0.15


def test_long_split_refuses_short_sequences(tmp_path: Path):
    with pytest.raises(SynthError, match="long split needs at least 500 frames per sequence \\(default 2400\\); 200"):
        write_benchmark(tmp_path, split="long", n=1, frames=200)
    with pytest.raises(SynthError, match="split 'short' is not one of train, test, long"):
        write_benchmark(tmp_path, split="short", n=1)

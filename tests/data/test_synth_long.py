"""The long split (UAV20L-like): several full occlusions and out-of-view exits, re-entries elsewhere."""

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from bdtrack.data.synth import SynthError, generate_sequence, write_benchmark
from bdtrack.data.synth.camera import ground_footprint, project
from bdtrack.data.synth.scene import TargetFlight, sample_flight, sample_scene, sequence_name, sequence_rng
from bdtrack.data.synth.writer import DEFAULT_SEEDS, DEFAULT_SIZE, LONG_FRAMES, SynthSettings

LONG_SEED = DEFAULT_SEEDS["long"]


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


def _long_flight(index: int) -> TargetFlight:
    """The camera track of long sequence ``index`` as the default ``data synth --split long`` draws it."""
    pool = SynthSettings("long", LONG_SEED, frames=LONG_FRAMES).pool()
    return sample_flight(sequence_rng(LONG_SEED, "long", index), pool, DEFAULT_SIZE, LONG_FRAMES, long=True)


def test_sample_flight_is_the_start_of_sample_scene():
    pool = SynthSettings("train", 1000, size=(160, 96), frames=40).pool()
    flight = sample_flight(sequence_rng(1000, "train", 2), pool, (160, 96), 40)
    plan = sample_scene(sequence_rng(1000, "train", 2), pool, sequence_name("train", 2), (160, 96), 40)
    for name in ("aim", "altitude", "yaw", "tilt", "shake"):
        np.testing.assert_array_equal(getattr(flight.camera, name), getattr(plan.camera, name))
    np.testing.assert_array_equal(flight.path.centre, plan.target.path.centre)
    assert flight.intrinsics == plan.intrinsics and plan.info["target"]["crop"] == list(flight.crop)


def test_long_sequence_4_keeps_its_footprint_after_the_world_origin_falls_behind_the_camera():
    # synth_long_0004 stopped with "camera sees the horizon" at frame 1417: tilted about 16 deg and some
    # 1800 units from where the flight began, the camera has the world origin behind it from there on; the
    # homography's scale (the origin's depth) turns negative and flipped the footprint's in-front test.
    flight = _long_flight(3)
    intr = flight.intrinsics
    homs = flight.camera.homographies(intr)
    flipped = np.flatnonzero(np.linalg.det(homs) < 0)
    assert flipped.size > 100, "the case this test is about: frames whose homography has a negative scale"
    image_corners = np.array([[0, 0], [intr.width - 1, 0], [intr.width - 1, intr.height - 1], [0, intr.height - 1]])
    for t in range(len(homs)):
        footprint = ground_footprint(homs[t], intr)
        assert cv2.pointPolygonTest(footprint.astype(np.float32), tuple(flight.camera.aim[t]), False) > 0
    for t in (0, flipped[0] - 1, flipped[0], len(homs) - 1):
        np.testing.assert_allclose(project(homs[t], ground_footprint(homs[t], intr)), image_corners, atol=1e-6)
    # Nowhere near the horizon: the corner nearest to it looks 40 deg below it.
    assert math.degrees(flight.camera.horizon_margin(intr).min()) > 35


def test_twenty_long_flights_keep_every_image_corner_well_below_the_horizon():
    flipped, margins = 0, []
    for index in range(20):
        flight = _long_flight(index)
        homs = flight.camera.homographies(flight.intrinsics)
        flipped += int((np.linalg.det(homs) < 0).any())
        for h in homs:
            ground_footprint(h, flight.intrinsics)
        margins.append(math.degrees(flight.camera.horizon_margin(flight.intrinsics).min()))
    # Tilt <= 25 deg and corner rays <= 41.3 deg off the axis (hfov <= 75 deg at 16:9) leave >= 23 deg
    # less the shake; the twenty measure 37.7 deg at the least.
    assert min(margins) > 30 and flipped >= 5

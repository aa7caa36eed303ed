import math

import cv2
import numpy as np
import pytest

from bdtrack.data.crops import (
    box_from_crop,
    box_to_crop,
    clip_box,
    crop_window,
    cxcywh_norm_to_image,
    valid_mask,
    warp_crop,
)


def test_crop_window_by_hand():
    # box 100,50,40,10: sqrt(wh) = 20, centre (120, 55).
    win = crop_window((100, 50, 40, 10), 4.0, 256, "ostrack")
    assert (win.x0, win.y0, win.side) == (80.0, 15.0, 80.0)
    assert win.scale == 256 / 80
    # ceil of the side, rounded origin: sqrt(30·30)·2.05 = 61.5 → 62; centre 25 − 31 = −6.
    win = crop_window((10, 10, 30, 30), 2.05, 128, "ostrack")
    assert (win.x0, win.y0, win.side) == (-6.0, -6.0, 62.0)
    win = crop_window((10, 10, 30, 30), 2.05, 128, "exact")
    assert win.side == pytest.approx(61.5) and win.x0 == pytest.approx(25 - 30.75)


def test_box_round_trip_and_hand_values():
    win = crop_window((100, 50, 40, 10), 4.0, 256, "exact")  # x0 80, y0 15, scale 3.2
    crop_box = box_to_crop(np.array([100, 50, 40, 10]), win)
    np.testing.assert_allclose(crop_box, [64.0, 112.0, 128.0, 32.0])
    np.testing.assert_allclose(box_from_crop(crop_box, win), [100, 50, 40, 10])
    # The target centred in the search crop: normalised (0.5, 0.5, 40·3.2/256, 10·3.2/256).
    np.testing.assert_allclose(cxcywh_norm_to_image(np.array([0.5, 0.5, 0.5, 0.125]), win), [100, 50, 40, 10])


def test_warp_matches_crop_pad_resize():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (60, 80, 3), dtype=np.uint8)
    win = crop_window((50, 30, 20, 24), 2.0, 32, "ostrack")  # side 44, origin (38, 20): off the right edge
    side = int(win.side)
    padded = cv2.copyMakeBorder(image, 0, 40, 0, 40, cv2.BORDER_CONSTANT, value=(0, 0, 0))
    x0, y0 = int(win.x0), int(win.y0)
    reference = cv2.resize(padded[y0 : y0 + side, x0 : x0 + side], (32, 32), interpolation=cv2.INTER_LINEAR)
    warped = warp_crop(image, win)
    assert warped.shape == (32, 32, 3)
    assert np.abs(warped.astype(int) - reference.astype(int)).max() <= 1
    # Enlarging (side 22 → 64): the same inside; only the outermost ring reads the image beyond the crop.
    win = crop_window((30, 20, 10, 12), 2.0, 64, "ostrack")
    x0, y0, side = int(win.x0), int(win.y0), int(win.side)
    reference = cv2.resize(image[y0 : y0 + side, x0 : x0 + side], (64, 64), interpolation=cv2.INTER_LINEAR)
    diff = np.abs(warp_crop(image, win).astype(int) - reference.astype(int))
    assert diff[1:-1, 1:-1].max() <= 1 and diff.max() > 1


def test_warp_places_a_marked_pixel_where_the_map_says():
    image = np.zeros((100, 100, 3), np.uint8)
    image[40:44, 60:64] = 255
    win = crop_window((50, 30, 20, 20), 2.0, 80, "exact")  # x0 40, y0 20, side 40, scale 2
    crop = warp_crop(image, win)
    ys, xs = np.nonzero(crop[:, :, 0] > 128)
    # Image pixels 60..63 → crop (60 − 40)·2 = 40 .. 47; rows (40 − 20)·2 = 40 .. 47.
    assert xs.min() == 40 and xs.max() == 47 and ys.min() == 40 and ys.max() == 47


def test_valid_mask_marks_padding():
    win = crop_window((0, 0, 10, 10), 2.0, 20, "exact")  # window −5..15 over a 10×10 image
    m = valid_mask(win, (10, 10))
    assert m.shape == (20, 20)
    assert m[5:15, 5:15].all() and m.sum() == 100  # cells 5..14 cover image pixels 0..9


def test_clip_box_rules():
    np.testing.assert_allclose(clip_box([-20, -5, 50, 30], (100, 200)), [0, 0, 30, 25])
    np.testing.assert_allclose(clip_box([195, 95, 30, 30], (100, 200)), [190, 90, 10, 10])
    np.testing.assert_allclose(clip_box([-100, 40, 30, 10], (100, 200)), [0, 40, 10, 10])
    # An image smaller than the margin: the box is the whole image.
    np.testing.assert_allclose(clip_box([2, 2, 3, 3], (6, 8)), [0, 0, 8, 6])
    assert all(math.isfinite(v) for v in clip_box([1e9, -1e9, 5, 5], (50, 60)))


def test_crop_rejects_empty_box():
    with pytest.raises(ValueError, match="no positive finite area"):
        crop_window((1, 1, 0, 5), 2.0, 128)

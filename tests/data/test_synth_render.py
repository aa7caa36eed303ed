"""Synthetic benchmark: blur kernels, exact ground truth, NaN rows and attributes from known scenes."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from tests.data import synth_helpers as sh

from bdtrack.data.synth.attributes import ATTRIBUTES, AttributeThresholds, compute_attributes
from bdtrack.data.synth.camera import CameraTrack, Intrinsics, ground_footprint, homography, project
from bdtrack.data.synth.render import MIN_VISIBLE, clip_polygon, line_kernel, polygon_area, render
from bdtrack.data.synth.scene import Lighting
from bdtrack.data.synth.targets import Actor, GroundPath, recolour


def _moments(k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    y, x = np.mgrid[0 : k.shape[0], 0 : k.shape[1]].astype(np.float64)
    c = np.array([(k * x).sum(), (k * y).sum()])
    dx, dy = x - c[0], y - c[1]
    cov = np.array([[(k * dx * dx).sum(), (k * dx * dy).sum()], [(k * dx * dy).sum(), (k * dy * dy).sum()]])
    return c, cov


@pytest.mark.parametrize("length,angle", [(0.0, 0.0), (3.3, 0.0), (7.45, math.radians(17)), (12.2, math.radians(-118))])
def test_line_kernel_is_a_centred_anti_aliased_segment(length: float, angle: float) -> None:
    k = line_kernel(length, angle)
    assert k.dtype == np.float32 and k.shape[0] == k.shape[1] and k.shape[0] % 2 == 1
    assert k.sum() == pytest.approx(1.0, abs=1e-5)
    np.testing.assert_allclose(k, k[::-1, ::-1], atol=1e-6)  # point-symmetric: correlation == convolution
    centre, cov = _moments(k.astype(np.float64))
    np.testing.assert_allclose(centre, [(k.shape[1] - 1) / 2] * 2, atol=1e-6)
    evals, evecs = np.linalg.eigh(cov)
    # A uniform segment of length L has variance L^2 / 12 along it; splatting a sample bilinearly at
    # fractional offset f adds f (1 - f) <= 1/4 px^2.
    assert length**2 / 12 - 1e-6 <= evals[1] <= length**2 / 12 + 0.25
    assert evals[0] <= 0.25
    if length > 1:
        axis = evecs[:, 1]
        assert abs(abs(axis @ np.array([math.cos(angle), math.sin(angle)])) - 1.0) < 1e-3


def test_line_kernel_length_and_angle_are_continuous() -> None:
    # Not a discrete family: nearby lengths and angles give different kernels, smoothly.
    a, b = line_kernel(5.0, 0.3), line_kernel(5.2, 0.3)
    c = line_kernel(5.0, 0.33)
    assert a.shape == b.shape == c.shape
    assert 0 < np.abs(a - b).sum() < 0.3 and 0 < np.abs(a - c).sum() < 0.3
    _, cov_a = _moments(a.astype(np.float64))
    _, cov_b = _moments(b.astype(np.float64))
    assert np.linalg.eigvalsh(cov_b)[1] > np.linalg.eigvalsh(cov_a)[1]


def test_generator_never_uses_the_training_blur() -> None:
    import bdtrack.data.synth as synth

    for path in Path(synth.__file__).parent.glob("*.py"):
        text = path.read_text(encoding="utf-8")
        assert "data.blur" not in text and "pyblur" not in text, path.name


def test_polygon_clipping_and_area() -> None:
    square = np.array([[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]])
    assert polygon_area(square) == pytest.approx(100.0)
    clipped = clip_polygon(square, 0.0, -100.0, 100.0, 2.0)
    assert polygon_area(clipped) == pytest.approx(35.0)
    np.testing.assert_allclose(clipped.min(axis=0), [0.0, -5.0])
    np.testing.assert_allclose(clipped.max(axis=0), [5.0, 2.0])
    assert len(clip_polygon(square, 10.0, 10.0, 20.0, 20.0)) == 0


def test_homography_nadir_maps_the_aim_to_the_image_centre_at_focal_over_altitude() -> None:
    intr = sh.plan(frames=1).intrinsics
    h = homography(intr, np.array([10.0, -4.0]), 2 * intr.focal, 0.0, 0.0, np.zeros(3))
    p = project(h, np.array([[10.0, -4.0], [20.0, -4.0], [10.0, 6.0]]))
    centre = np.array([(intr.width - 1) / 2, (intr.height - 1) / 2])
    np.testing.assert_allclose(p[0], centre, atol=1e-9)
    np.testing.assert_allclose(p[1] - p[0], [5.0, 0.0], atol=1e-9)  # scale f / h = 0.5
    np.testing.assert_allclose(p[2] - p[0], [0.0, 5.0], atol=1e-9)
    # Tilting forward puts the far ground at the top: a ground step towards -Y shrinks there.
    tilted = homography(intr, np.zeros(2), intr.focal, 0.0, math.radians(20), np.zeros(3))
    q = project(tilted, np.array([[0.0, 0.0], [0.0, -40.0], [0.0, -50.0], [0.0, 40.0], [0.0, 50.0]]))
    assert q[1, 1] < q[0, 1] < q[3, 1]
    assert abs(q[2, 1] - q[1, 1]) < abs(q[4, 1] - q[3, 1])


def test_ground_footprint_holds_with_the_world_origin_behind_the_camera_and_refuses_the_horizon() -> None:
    intr = Intrinsics.from_fov(640, 360, 70.0)
    half = np.array([(intr.width - 1) / 2, (intr.height - 1) / 2])
    image_corners = half + half * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])
    # Nadir at altitude f: one image px per world unit, the footprint is the image around the aim.
    nadir = homography(intr, np.array([10.0, -4.0]), intr.focal, 0.0, 0.0, np.zeros(3))
    np.testing.assert_allclose(ground_footprint(nadir, intr), image_corners - half + [10.0, -4.0], atol=1e-9)
    # Tilted 20 deg towards -Y, 3000 units on from the origin: the origin lies behind the camera, so its
    # depth h[2, 2], which homography() divides by, is negative and flips the matrix's sign.
    far = homography(intr, np.array([0.0, -3000.0]), 300.0, 0.0, math.radians(20), np.zeros(3))
    assert np.linalg.det(far) < 0
    footprint = ground_footprint(far, intr)
    np.testing.assert_allclose(project(far, footprint), image_corners, atol=1e-6)
    np.testing.assert_allclose(ground_footprint(-far, intr), footprint)
    assert cv2.pointPolygonTest(footprint.astype(np.float32), (0.0, -3000.0), False) > 0
    # Tilted 80 deg, the top corners look above the horizon.
    with pytest.raises(ValueError, match="camera sees the horizon"):
        ground_footprint(homography(intr, np.zeros(2), 300.0, 0.0, math.radians(80), np.zeros(3)), intr)
    # The margin below the horizon: 90 deg less the corner ray's angle off the axis at nadir, negative at 80.
    corner_off_axis = math.atan(np.hypot(*(half / intr.focal)))
    margin = CameraTrack.static(1, (0.0, 0.0), 300.0).horizon_margin(intr)
    np.testing.assert_allclose(margin, [math.pi / 2 - corner_off_axis], atol=1e-12)
    assert CameraTrack.static(1, (0.0, 0.0), 300.0, tilt=math.radians(80)).horizon_margin(intr)[0] < 0


def _mask_pixels(p, t: int) -> np.ndarray:
    """The target's alpha >= 0.5 pixels, warped full-frame straight from the level-0 sprite (a path
    independent of the renderer's region-of-interest and mip-level code)."""
    intr = p.intrinsics
    hom = p.camera.homographies(intr)[t] @ p.target.sprite_to_world(t)
    alpha = p.target.sprite.levels[0][..., 3]
    warped = cv2.warpPerspective(alpha, hom, (intr.width, intr.height), flags=cv2.INTER_LINEAR)
    return np.argwhere(warped >= 0.5)[:, ::-1].astype(np.float64)  # (x, y) pixel indices


@pytest.mark.parametrize("shape", ["rect", "ellipse"])
def test_box_is_the_tight_box_of_the_rendered_target(shape: str) -> None:
    n = 5
    intr_f = sh.plan(frames=1).intrinsics.focal
    p = sh.plan(
        frames=n,
        centres=sh.line(n, (-20.0, 6.0), (9.0, -2.0)),
        headings=np.radians([0, 20, 35, 60, 95]),
        camera=sh.tilted_camera(n, intr_f * 0.9, yaw_deg=25, tilt_deg=18),
        sprite=sh.coffee_sprite((34.0, 16.0), shape),
    )
    r = render(p, seed=0, keep_target_alpha=True, noise=False)
    boxes = r.geometry.boxes
    assert np.isfinite(boxes).all()
    for t in range(n):
        px = _mask_pixels(p, t)
        x, y, w, h = boxes[t]
        centres = px + 0.5  # pixel (i, j) covers [i, i+1): its centre in box coordinates
        # Every target pixel lies in the box; the box is tight to within the pixel grid (a corner pointing
        # diagonally between pixel centres can reach up to sqrt(2) px beyond the last centre it covers).
        assert (centres[:, 0] >= x - 0.05).all() and (centres[:, 0] <= x + w + 0.05).all()
        assert (centres[:, 1] >= y - 0.05).all() and (centres[:, 1] <= y + h + 0.05).all()
        np.testing.assert_allclose(centres.min(axis=0), [x, y], atol=1.45)
        np.testing.assert_allclose(centres.max(axis=0), [x + w, y + h], atol=1.45)
        # The renderer's own alpha (region of interest, mip level) agrees with the independent warp.
        ox, oy, roi = r.target_alpha[t]
        own = np.argwhere(roi >= 0.5)[:, ::-1] + (ox, oy)
        assert abs(len(own) - len(px)) <= 0.05 * len(px) + 4
    assert r.geometry.in_frame == pytest.approx(np.ones(n))
    assert r.geometry.visible == pytest.approx(np.ones(n))


def test_box_is_clipped_to_the_frame_and_nan_when_out_of_view() -> None:
    n = 12
    w_img = sh.SIZE[0]
    # Nadir camera at scale 1 centred on the origin: the image spans x in [-80, 80) world units.
    p = sh.plan(frames=n, centres=sh.line(n, (50.0, 0.0), (8.0, 0.0)), sprite=sh.coffee_sprite((30.0, 14.0)))
    g = render(p, seed=0, noise=False).geometry
    right = (w_img - 1) / 2 + 50.0 + 8.0 * np.arange(n) + 15.0  # right edge of the footprint (pixel centres)
    for t in range(n):
        left = right[t] - 30.0
        if left + 0.5 >= w_img:  # fully outside
            assert np.isnan(g.boxes[t]).all() and g.in_frame[t] == 0.0
        elif right[t] + 0.5 > w_img:  # partly outside: clipped to x + w == W
            x, _, w, _ = g.boxes[t]
            assert x + w == pytest.approx(w_img, abs=1e-6)
            assert x == pytest.approx(left + 0.5, abs=1e-6)
            assert g.in_frame[t] == pytest.approx((w_img - left - 0.5) / 30.0, abs=1e-6)
        else:
            assert g.boxes[t, 2] == pytest.approx(30.0, abs=1e-6) and g.boxes[t, 3] == pytest.approx(14.0, abs=1e-6)
    assert np.isnan(g.boxes[-1]).all()
    flags, _ = compute_attributes(g)
    assert flags["OV"] and not flags["FOC"]


def test_full_occlusion_gives_nan_rows_and_foc() -> None:
    n = 10
    # The target drives under an opaque tree canopy of radius 30 at x = 0 and out again.
    p = sh.plan(
        frames=n,
        centres=sh.line(n, (-54.0, 0.0), (12.0, 0.0)),
        sprite=sh.coffee_sprite((16.0, 8.0)),
        occluders=[sh.tree(n, (0.0, 0.0), 30.0)],
    )
    g = render(p, seed=0, noise=False).geometry
    hidden = g.visible < MIN_VISIBLE
    assert hidden.any() and not hidden[0] and not hidden[-1]
    assert np.isnan(g.boxes[hidden]).all() and np.isfinite(g.boxes[~hidden]).all()
    assert (g.occluded[hidden] >= 0.95).all() and (g.in_frame == 1.0).all()
    flags, _ = compute_attributes(g)
    assert flags["FOC"] and flags["POC"] and not flags["OV"]


def test_partial_occlusion_keeps_the_whole_box() -> None:
    n = 4
    # A canopy covering one end of a still target: partly occluded, box unchanged.
    p = sh.plan(frames=n, sprite=sh.coffee_sprite((30.0, 14.0)), occluders=[sh.tree(n, (22.0, 0.0), 16.0)])
    g = render(p, seed=0, noise=False).geometry
    assert np.isfinite(g.boxes).all()
    np.testing.assert_allclose(g.boxes[:, 2:], [[30.0, 14.0]] * n, atol=1e-6)
    assert ((g.occluded > 0.1) & (g.occluded < 0.9)).all()
    flags, _ = compute_attributes(g)
    assert flags["POC"] and not flags["FOC"]


def test_a_still_scene_sets_no_flag() -> None:
    flags, values = compute_attributes(render(sh.plan(frames=6), seed=0, noise=False).geometry)
    assert list(flags) == list(ATTRIBUTES)
    assert not any(flags.values()), flags
    assert values["motion_max"] == pytest.approx(0.0, abs=1e-9)
    assert values["area_min"] == pytest.approx(30.0 * 14.0, abs=1e-6)


def test_attributes_follow_the_generation_parameters() -> None:
    thr = AttributeThresholds()
    intr_f = sh.plan(frames=1).intrinsics.focal
    n = 8

    # Camera descends to 0.6 of its altitude: area grows by 1 / 0.6^2 = 2.8 > 2 (SV), nothing else.
    cam = CameraTrack.static(n, (0.0, 0.0), intr_f)
    cam.altitude[:] = intr_f * np.linspace(1.0, 0.6, n)
    flags, values = compute_attributes(render(sh.plan(frames=n, camera=cam), seed=0, noise=False).geometry)
    assert flags["SV"] and values["scale_ratio_max"] == pytest.approx(1 / 0.36, rel=1e-3)
    assert not flags["ARC"] and not flags["FM"]

    # An elongated target turning 90 degrees: aspect ratio 30/14 -> 14/30 (ARC) and rotation (VC).
    flags, values = compute_attributes(
        render(sh.plan(frames=n, headings=np.radians(np.linspace(0, 91, n))), seed=0, noise=False).geometry
    )
    assert flags["ARC"] and flags["VC"] and not flags["FM"]
    assert values["aspect_ratio_min"] == pytest.approx((14 / 30) / (30 / 14), abs=0.02)

    # A small target: 18 x 9 = 162 px^2 < 400 (LR).
    flags, _ = compute_attributes(
        render(sh.plan(frames=4, sprite=sh.coffee_sprite((18.0, 9.0))), seed=0, noise=False).geometry
    )
    assert flags["LR"]

    # 24 px per frame across a still field with a full-frame exposure: FM and MB, not CM.
    p = sh.plan(frames=n, size=(320, 120), centres=sh.line(n, (-90.0, 0.0), (24.0, 0.0)), exposure=1.0)
    g = render(p, seed=0, noise=False).geometry
    flags, values = compute_attributes(g)
    assert flags["FM"] and flags["MB"] and not flags["CM"]
    np.testing.assert_allclose(g.blur_target, 24.0, rtol=1e-6)
    np.testing.assert_allclose(np.cos(g.blur_target_angle), 1.0, atol=1e-9)
    np.testing.assert_allclose(g.blur_background, 0.0, atol=1e-9)
    assert values["blur_share"] == 1.0 >= thr.blur_share

    # The camera pans 25 px per frame over a still target: CM and background blur along the pan.
    cam = CameraTrack.static(n, (0.0, 0.0), sh.plan(frames=1, size=(320, 120)).intrinsics.focal)
    cam.aim[:, 0] = np.arange(n) * 25.0 - 80.0
    g = render(
        sh.plan(frames=n, size=(320, 120), camera=cam, exposure=0.5, centres=cam.aim.copy()), seed=0, noise=False
    ).geometry
    flags, _ = compute_attributes(g)
    assert flags["CM"] and not flags["FM"]
    np.testing.assert_allclose(g.blur_background, 12.5, rtol=1e-6)
    np.testing.assert_allclose(g.blur_target, 0.0, atol=1e-6)  # the camera follows it exactly

    # The light on the target halves (IV).
    lighting = Lighting(np.linspace(1.0, 0.5, n))
    flags, values = compute_attributes(render(sh.plan(frames=n, lighting=lighting), seed=0, noise=False).geometry)
    assert flags["IV"] and values["illumination_ratio"] == pytest.approx(2.0, rel=1e-6)

    # A recoloured copy of the target beside it (SOB).
    base = sh.coffee_sprite()
    twin_pic = sh.coffee_sprite()
    twin = Actor(twin_pic, GroundPath.still(n, (0.0, 30.0)), 1.0, "distractor")
    flags, _ = compute_attributes(
        render(sh.plan(frames=n, sprite=base, distractors=[twin]), seed=0, noise=False).geometry
    )
    assert flags["SOB"]


def test_motion_blur_smears_the_target_along_its_motion() -> None:
    n = 3
    common = dict(frames=n, size=(320, 120), centres=sh.line(n, (-20.0, 0.0), (16.0, 0.0)))
    sharp = render(sh.plan(**common, exposure=0.0), seed=0, noise=False)
    blurred = render(sh.plan(**common, exposure=1.0), seed=0, noise=False)
    a = cv2.imdecode(np.frombuffer(sharp.jpeg[1], np.uint8), cv2.IMREAD_GRAYSCALE).astype(np.float64)
    b = cv2.imdecode(np.frombuffer(blurred.jpeg[1], np.uint8), cv2.IMREAD_GRAYSCALE).astype(np.float64)
    x, y, w, h = sharp.geometry.boxes[1].astype(int)
    # Horizontal gradients inside the target drop under a horizontal smear; vertical ones much less.
    gx = lambda im: np.abs(np.diff(im[y + 2 : y + h - 2, x : x + w], axis=1)).mean()  # noqa: E731
    gy = lambda im: np.abs(np.diff(im[y : y + h, x + 4 : x + w - 4], axis=0)).mean()  # noqa: E731
    assert gx(b) < 0.6 * gx(a)
    assert gy(b) > 0.6 * gy(a) * (gx(b) / gx(a))
    np.testing.assert_allclose(blurred.geometry.boxes, sharp.geometry.boxes)  # the box is the geometry


def test_recolour_changes_hue_but_keeps_structure() -> None:
    pic = sh.coffee_sprite().levels[0][..., :3].clip(0, 255).astype(np.uint8)
    out = recolour(pic, 40.0, 1.0, 1.0)
    assert out.shape == pic.shape and np.abs(out.astype(int) - pic).mean() > 5
    g0 = cv2.cvtColor(pic, cv2.COLOR_BGR2GRAY).astype(float)
    g1 = cv2.cvtColor(out, cv2.COLOR_BGR2GRAY).astype(float)
    assert np.corrcoef(g0.ravel(), g1.ravel())[0, 1] > 0.5

"""Renders a :class:`ScenePlan` into JPEG frames and per-frame geometry (the ground truth).

Per frame: one perspective warp of the ground mosaic, blurred with the camera's own line kernel; every
sprite warped into a small region of interest, blurred with its own kernel (camera plus object motion),
and composited; illumination; sensor noise; JPEG. Ground truth comes from the projected outline of the
target, never from pixels.

Motion blur is a line kernel along the image-space velocity at the object (central difference of its
image position over the neighbouring frames), of length ``exposure * |velocity|`` in pixels: continuous
length and angle, rasterised with sub-pixel anti-aliasing. The exposure is centred on the frame's nominal
time, which is the time of the ground truth.

Box convention (written to the box files): ``x, y, w, h`` in pixel-edge coordinates, the image spanning
[0, W] x [0, H], so pixel (i, j) covers [i, i+1) x [j, j+1) and its centre is (i + 0.5, j + 0.5).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields

import cv2
import numpy as np

from bdtrack.data.synth.camera import CameraTrack, gimbal_rotation, local_scale, project
from bdtrack.data.synth.scene import Lighting, ScenePlan
from bdtrack.data.synth.targets import Actor

MIN_VISIBLE = 0.05  # visible share of the footprint below which a frame's box is NaN (UAV123 convention)
MAX_BLUR = 64.0  # longest kernel drawn, pixels
MIN_BLUR = 0.5  # shorter blur is not filtered at all
_CLUTTER_EVERY = 3  # frames between background-clutter measurements


def line_kernel(length: float, angle: float) -> np.ndarray:
    """A normalised line kernel of continuous ``length`` (px) at ``angle`` (radians, image x towards y).

    The segment is centred on the kernel's centre pixel and sampled at 8 points per pixel, each splatted
    bilinearly, so sub-pixel lengths and any angle give a smooth, anti-aliased kernel.
    """
    length = float(min(max(length, 0.0), MAX_BLUR))
    r = math.ceil(length / 2.0) + 1
    kernel = np.zeros((2 * r + 1, 2 * r + 1), np.float64)
    samples = max(16, math.ceil(length * 8))
    s = ((np.arange(samples) + 0.5) / samples - 0.5) * length
    xs = r + s * math.cos(angle)
    ys = r + s * math.sin(angle)
    x0, y0 = np.floor(xs).astype(int), np.floor(ys).astype(int)
    fx, fy = xs - x0, ys - y0
    for dx, dy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        np.add.at(kernel, (y0 + dy, x0 + dx), w)
    return (kernel / kernel.sum()).astype(np.float32)


def blur(image: np.ndarray, length: float, angle: float, border: int = cv2.BORDER_REFLECT101) -> np.ndarray:
    if length < MIN_BLUR:
        return image
    # The kernel is point-symmetric, so filter2D's correlation equals the convolution.
    return cv2.filter2D(image, -1, line_kernel(length, angle), borderType=border)


def polygon_area(poly: np.ndarray) -> float:
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def clip_polygon(poly: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """Sutherland-Hodgman clipping of a polygon to the rectangle [x0, x1] x [y0, y1]."""
    out = np.asarray(poly, np.float64)
    for axis, bound, keep_less in ((0, x0, False), (0, x1, True), (1, y0, False), (1, y1, True)):
        if len(out) == 0:
            break
        inside = out[:, axis] <= bound if keep_less else out[:, axis] >= bound
        nxt = np.roll(out, -1, axis=0)
        nxt_in = np.roll(inside, -1)
        pts = []
        for p, q, pin, qin in zip(out, nxt, inside, nxt_in, strict=True):
            if pin:
                pts.append(p)
            if pin != qin:
                t = (bound - p[axis]) / (q[axis] - p[axis])
                pts.append(p + t * (q - p))
        out = np.array(pts).reshape(-1, 2)
    return out


@dataclass
class Geometry:
    """Per-frame ground truth and measurements of a rendered sequence (T rows each).

    Attributes:
        boxes: (T, 4) x, y, w, h (pixel-edge coordinates) of the target's footprint clipped to the frame;
            NaN where less than MIN_VISIBLE of it is visible.
        visible: Share of the footprint that is in the frame and not covered by occluders.
        in_frame: Share of the footprint inside the frame.
        occluded: Share of the in-frame footprint covered by occluders (NaN when none is in the frame).
        full_boxes: (T, 4) the same box before clipping to the frame (NaN where ``boxes`` is).
        centre: (T, 2) image position of the target's centre (unclipped).
        area: Area of the whole footprint, px^2.
        rotation: Image-space angle of the target's long axis, radians (unwrapped).
        view_angle: Angle of the camera-to-target ray from the vertical, radians.
        blur_background / blur_target: Kernel lengths, px; ``*_angle``: their directions.
        illumination: Light falling on the target (gain x clouds x vignetting).
        camera_speed / camera_jerk: Mean image displacement of the ground between frames, and its change.
        distractor_distance: Nearest in-frame distractor centre over the target's box diagonal (inf: none).
        clutter: Colour-histogram similarity of the target and its surroundings (NaN: not measured).
    """

    boxes: np.ndarray
    full_boxes: np.ndarray
    visible: np.ndarray
    in_frame: np.ndarray
    occluded: np.ndarray
    centre: np.ndarray
    area: np.ndarray
    rotation: np.ndarray
    view_angle: np.ndarray
    blur_background: np.ndarray
    blur_background_angle: np.ndarray
    blur_target: np.ndarray
    blur_target_angle: np.ndarray
    illumination: np.ndarray
    camera_speed: np.ndarray
    camera_jerk: np.ndarray
    distractor_distance: np.ndarray
    clutter: np.ndarray


@dataclass
class Rendered:
    """JPEG bytes per frame, the geometry and, on request, the target's unblurred alpha per frame."""

    jpeg: list[bytes]
    geometry: Geometry
    target_alpha: list[tuple[int, int, np.ndarray]] = field(default_factory=list)


def _velocity(homs: np.ndarray, centres: np.ndarray, t: int) -> np.ndarray:
    """Image velocity (px / frame) at time t of a ground point moving along ``centres`` (T, 2)."""
    n = len(homs)
    a, b = max(t - 1, 0), min(t + 1, n - 1)
    if a == b:
        return np.zeros(2)
    if centres.ndim == 1:  # a static ground point
        pa, pb = project(homs[a], centres)[0], project(homs[b], centres)[0]
    else:
        pa, pb = project(homs[a], centres[a])[0], project(homs[b], centres[b])[0]
    return (pb - pa) / (b - a)


def _kernel_of(v: np.ndarray, exposure: float) -> tuple[float, float]:
    return float(min(MAX_BLUR, exposure * math.hypot(v[0], v[1]))), float(math.atan2(v[1], v[0]))


def _sprite_roi(actor: Actor, t: int, hom: np.ndarray, width: int, height: int, pad: int):
    """Warps the actor into its region of interest: (x0, y0, premultiplied BGRA float32) or None."""
    spr = actor.sprite
    s0 = hom @ actor.sprite_to_world(t)
    w, h = spr.size
    corners = project(s0, np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]]))
    x0 = max(math.floor(corners[:, 0].min()) - pad, -pad)
    y0 = max(math.floor(corners[:, 1].min()) - pad, -pad)
    x1 = min(math.ceil(corners[:, 0].max()) + pad, width - 1 + pad)
    y1 = min(math.ceil(corners[:, 1].max()) + pad, height - 1 + pad)
    if x1 < x0 or y1 < y0 or x1 < 0 or y1 < 0 or x0 > width - 1 or y0 > height - 1:
        return None
    magnification = local_scale(s0, np.array([(w - 1) / 2, (h - 1) / 2]))
    level = int(np.clip(math.floor(math.log2(max(1.0 / max(magnification, 1e-6), 1.0))), 0, len(spr.levels) - 1))
    shift = np.array([[1, 0, -x0], [0, 1, -y0], [0, 0, 1]], np.float64)
    m = shift @ s0 @ spr.level_to_sprite(level)
    roi = cv2.warpPerspective(
        spr.levels[level], m, (x1 - x0 + 1, y1 - y0 + 1), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
    )
    return x0, y0, roi


def _composite(frame: np.ndarray, x0: int, y0: int, roi: np.ndarray) -> tuple[slice, slice, np.ndarray] | None:
    height, width = frame.shape[:2]
    fx0, fy0 = max(x0, 0), max(y0, 0)
    fx1, fy1 = min(x0 + roi.shape[1], width), min(y0 + roi.shape[0], height)
    if fx1 <= fx0 or fy1 <= fy0:
        return None
    part = roi[fy0 - y0 : fy1 - y0, fx0 - x0 : fx1 - x0]
    ys, xs = slice(fy0, fy1), slice(fx0, fx1)
    dst = frame[ys, xs]
    dst *= 1.0 - part[..., 3:4]
    dst += part[..., :3]
    return ys, xs, part[..., 3]


def _clutter(frame: np.ndarray, box: np.ndarray, mask: np.ndarray, mx: int, my: int) -> float:
    """Bhattacharyya similarity (1 - d^2) of the target's colours and those of the ring around its box."""
    height, width = frame.shape[:2]
    x, y, w, h = box
    cx, cy = x + w / 2, y + h / 2
    rx0, ry0 = max(int(cx - w), 0), max(int(cy - h), 0)
    rx1, ry1 = min(math.ceil(cx + w), width), min(math.ceil(cy + h), height)
    region = np.clip(frame[ry0:ry1, rx0:rx1], 0, 255).astype(np.uint8)
    target = np.zeros(region.shape[:2], np.uint8)
    tx0, ty0 = mx - rx0, my - ry0
    sub = mask[
        max(0, -ty0) : max(0, -ty0) + region.shape[0] - max(ty0, 0),
        max(0, -tx0) : max(0, -tx0) + region.shape[1] - max(tx0, 0),
    ]
    target[max(ty0, 0) : max(ty0, 0) + sub.shape[0], max(tx0, 0) : max(tx0, 0) + sub.shape[1]] = (sub >= 0.5) * 255
    ring = cv2.bitwise_not(cv2.dilate(target, np.ones((3, 3), np.uint8)))
    if cv2.countNonZero(target) < 8 or cv2.countNonZero(ring) < 8:
        return math.nan
    bins, ranges = [8, 8, 8], [0, 256, 0, 256, 0, 256]
    ht = cv2.calcHist([region], [0, 1, 2], target, bins, ranges)
    hr = cv2.calcHist([region], [0, 1, 2], ring, bins, ranges)
    d = cv2.compareHist(
        cv2.normalize(ht, None, 1, 0, cv2.NORM_L1),
        cv2.normalize(hr, None, 1, 0, cv2.NORM_L1),
        cv2.HISTCMP_BHATTACHARYYA,
    )
    return float(1.0 - d * d)


# Where the target was drawn: (x, y) of its top-left pixel and its unblurred alpha there.
_TargetAlpha = tuple[int, int, np.ndarray]
# What ``_composite`` placed: the frame's rows and columns and the alpha over them.
_Placed = tuple[slice, slice, np.ndarray]


def _blank_geometry(n: int) -> Geometry:
    """The geometry of ``n`` frames before any is rendered: NaN, but zero centres and infinite distractor
    distances (none seen yet)."""
    start = {
        "boxes": np.full((n, 4), np.nan),
        "full_boxes": np.full((n, 4), np.nan),
        "centre": np.zeros((n, 2)),
        "distractor_distance": np.full(n, np.inf),
    }
    return Geometry(**{f.name: start[f.name] if f.name in start else np.full(n, np.nan) for f in fields(Geometry)})


def _radius2(x: float | np.ndarray, y: float | np.ndarray, width: int, height: int) -> float | np.ndarray:
    """Squared distance of image point(s) (x, y) from the image centre, over that of the corners."""
    return ((x - (width - 1) / 2) ** 2 + (y - (height - 1) / 2) ** 2) / (
        ((width - 1) / 2) ** 2 + ((height - 1) / 2) ** 2
    )


@dataclass(frozen=True)
class _Shading:
    """The plan's light (global gain, cloud shadows, vignetting, white balance; none: unit light), sampled on
    a low-resolution image grid that is stretched over the frame. Makes no random draws."""

    lighting: Lighting | None
    width: int
    height: int
    grid: np.ndarray  # (gh * gw, 2) image points
    vignette: np.ndarray  # (gh, gw)
    white_balance: np.ndarray  # BGR gains

    @classmethod
    def of(cls, lighting: Lighting | None, width: int, height: int) -> _Shading:
        gw, gh = max(2, width // 8), max(2, height // 8)
        gu, gv = np.meshgrid(np.linspace(0, width - 1, gw), np.linspace(0, height - 1, gh))
        grid = np.stack([gu, gv], axis=-1).reshape(-1, 2)
        vignette = 1.0 - (lighting.vignette if lighting else 0.0) * _radius2(gu, gv, width, height)
        wb = np.array(lighting.white_balance if lighting else (1.0, 1.0, 1.0), np.float64)
        return cls(lighting, width, height, grid, vignette, wb)

    def light_at(self, t: int, world: np.ndarray) -> np.ndarray:
        """Gain times cloud shadow at ground points ``world`` (N, 2) in frame t."""
        lighting = self.lighting
        g = np.full(len(world), lighting.gain[t] if lighting else 1.0)
        for c in lighting.clouds if lighting else ():
            cc = np.asarray(c.centre) + np.asarray(c.velocity) * t
            g *= 1.0 - c.depth * np.exp(-np.sum((world - cc) ** 2, axis=1) / (2 * c.sigma**2))
        return g

    def on_target(self, t: int, world: np.ndarray, image: np.ndarray) -> float:
        """The light falling on the target at ground point ``world`` (1, 2), seen at image point ``image``."""
        vignette = self.lighting.vignette if self.lighting else 0.0
        return float(self.light_at(t, world)[0]) * float(
            1.0 - vignette * _radius2(image[0], image[1], self.width, self.height)
        )

    def apply(self, frame: np.ndarray, t: int, inv: np.ndarray) -> None:
        """Multiplies ``frame`` in place by the light of frame t (``inv``: its image-to-ground homography)."""
        gh, gw = self.vignette.shape
        shade = self.light_at(t, project(inv, self.grid)).reshape(gh, gw) * self.vignette
        shade3 = (shade[..., None] * self.white_balance).astype(np.float32)
        cv2.multiply(frame, cv2.resize(shade3, (self.width, self.height), interpolation=cv2.INTER_LINEAR), dst=frame)


def _below_camera(camera: CameraTrack) -> np.ndarray:
    """(T, 2) the ground point below the camera per frame (for the view angle). Makes no random draws."""
    return camera.aim - camera.altitude[:, None] * np.array(
        [
            (lambda a: a[:2] / a[2])(gimbal_rotation(y, ti).T @ np.array([0.0, 0.0, 1.0]))
            for y, ti in zip(camera.yaw, camera.tilt, strict=True)
        ]
    )


def _ground_frame(
    plan: ScenePlan, homs: np.ndarray, inv: np.ndarray, t: int, exposure: float, geo: Geometry
) -> np.ndarray:
    """Frame t's ground: the mosaic (the coarser level when zoomed out) warped into the image and blurred with
    the camera's line kernel at the image centre; records that kernel. Float32 BGR. Makes no random draws."""
    width, height = plan.intrinsics.width, plan.intrinsics.height
    centre_ground = project(inv, np.array([[(width - 1) / 2, (height - 1) / 2]]))[0]
    level = 1 if local_scale(homs[t], centre_ground) < 1.0 / 1.6 else 0
    frame_u8 = cv2.warpPerspective(
        plan.ground.levels[level],
        homs[t] @ plan.ground.level_to_world(level),
        (width, height),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REFLECT101,
    )
    bg_len, bg_ang = _kernel_of(_velocity(homs, centre_ground, t), exposure)
    geo.blur_background[t], geo.blur_background_angle[t] = bg_len, bg_ang
    return blur(frame_u8, bg_len, bg_ang).astype(np.float32)


def _camera_motion(
    homs: np.ndarray, t: int, width: int, height: int, prev: np.ndarray | None, geo: Geometry
) -> np.ndarray | None:
    """Records the camera's speed (and, from frame 2 on, its jerk): the mean image displacement since frame
    t - 1 of a 3 x 3 grid of image points, and its change. Returns the displacements (None at t = 0).
    Makes no random draws."""
    if t == 0:
        return prev
    cam_grid = np.stack(
        np.meshgrid(np.linspace(0.1, 0.9, 3) * (width - 1), np.linspace(0.1, 0.9, 3) * (height - 1)), -1
    ).reshape(-1, 2)
    moved = project(homs[t], project(np.linalg.inv(homs[t - 1]), cam_grid)) - cam_grid
    geo.camera_speed[t] = float(np.linalg.norm(moved, axis=1).mean())
    if prev is not None:
        geo.camera_jerk[t] = float(np.linalg.norm(moved - prev, axis=1).mean())
    return moved


def _draw(
    frame: np.ndarray, actor: Actor, homs: np.ndarray, t: int, kernel: tuple[float, float]
) -> tuple[int, int, np.ndarray, _Placed | None] | None:
    """Warps ``actor`` into its region of interest, blurs it with ``kernel`` (length, angle) and composites it
    over ``frame`` in place. Returns (x0, y0, unblurred premultiplied BGRA region, what ``_composite`` placed)
    or None where the region misses the frame. Makes no random draws."""
    height, width = frame.shape[:2]
    length, ang = kernel
    got = _sprite_roi(actor, t, homs[t], width, height, math.ceil(length / 2) + 2)
    if not got:
        return None
    x0, y0, roi = got
    return x0, y0, roi, _composite(frame, x0, y0, blur(roi, length, ang, cv2.BORDER_CONSTANT))


def _actor_kernel(homs: np.ndarray, actor: Actor, t: int, exposure: float) -> tuple[float, float]:
    """The blur kernel (length, angle) of ``actor`` in frame t: camera plus object motion over the exposure."""
    return _kernel_of(_velocity(homs, actor.path.centre, t), exposure)


def _target_outline(
    plan: ScenePlan, hom: np.ndarray, t: int, below_camera: np.ndarray, geo: Geometry
) -> tuple[np.ndarray, np.ndarray]:
    """Projects the target's outline into frame t and records its area, in-frame share, centre, rotation
    and view angle. Returns the outline polygon and that polygon clipped to the frame. Makes no random
    draws."""
    width, height = plan.intrinsics.width, plan.intrinsics.height
    target = plan.target
    s_img = hom @ target.sprite_to_world(t)
    poly = project(s_img, target.sprite.outline)
    full_area = polygon_area(poly)
    clipped = clip_polygon(poly, -0.5, -0.5, width - 0.5, height - 0.5)
    in_area = polygon_area(clipped)
    w_s, h_s = target.sprite.size
    cs = np.array([(w_s - 1) / 2, (h_s - 1) / 2])
    c_img, ax_img = project(s_img, np.array([cs, cs + (1.0, 0.0)]))
    geo.centre[t] = c_img
    geo.area[t] = full_area
    geo.in_frame[t] = in_area / full_area if full_area > 0 else 0.0
    geo.rotation[t] = math.atan2(ax_img[1] - c_img[1], ax_img[0] - c_img[0])
    geo.view_angle[t] = math.atan2(np.linalg.norm(target.path.centre[t] - below_camera[t]), plan.camera.altitude[t])
    return poly, clipped


def _draw_target(
    frame: np.ndarray, target: Actor, homs: np.ndarray, t: int, exposure: float, geo: Geometry
) -> _TargetAlpha | None:
    """Draws the target into ``frame`` and records its blur kernel. Returns (x, y, alpha): its unblurred alpha
    over the part of the frame it was drawn on, or None where it was not drawn. Makes no random draws."""
    t_len, t_ang = _actor_kernel(homs, target, t, exposure)
    geo.blur_target[t], geo.blur_target_angle[t] = t_len, t_ang
    drawn = _draw(frame, target, homs, t, (t_len, t_ang))
    if not drawn or not drawn[3]:
        return None
    x0, y0, roi, (ys, xs, _) = drawn
    return xs.start, ys.start, roi[ys.start - y0 : ys.stop - y0, xs.start - x0 : xs.stop - x0, 3].copy()


def _draw_occluders(
    frame: np.ndarray, occluders: list[Actor], homs: np.ndarray, t: int, exposure: float, t_alpha: _TargetAlpha | None
) -> np.ndarray | None:
    """Draws the occluders over ``frame`` in order. Returns the share of each target-alpha pixel they cover
    (alpha-composited, same shape as ``t_alpha``'s alpha), or None when the target was not drawn. Makes no
    random draws."""
    cover = np.zeros_like(t_alpha[2]) if t_alpha else None
    for actor in occluders:
        drawn = _draw(frame, actor, homs, t, _actor_kernel(homs, actor, t, exposure))
        if not drawn or not drawn[3] or not t_alpha:
            continue
        ys, xs, a = drawn[3]
        tx, ty, ta = t_alpha
        ox0, oy0 = max(xs.start, tx), max(ys.start, ty)
        ox1, oy1 = min(xs.stop, tx + ta.shape[1]), min(ys.stop, ty + ta.shape[0])
        if ox1 > ox0 and oy1 > oy0:
            c = cover[oy0 - ty : oy1 - ty, ox0 - tx : ox1 - tx]
            c += a[oy0 - ys.start : oy1 - ys.start, ox0 - xs.start : ox1 - xs.start] * (1.0 - c)
    return cover


def _visibility_and_box(
    geo: Geometry, t: int, poly: np.ndarray, clipped: np.ndarray, t_alpha: _TargetAlpha | None, cover: np.ndarray | None
) -> None:
    """Records frame t's occluded and visible shares and, where at least MIN_VISIBLE is visible and the clipped
    outline spans a pixel each way, its box (clipped and full). Makes no random draws."""
    if t_alpha is not None and float(t_alpha[2].sum()) > 1e-6:
        geo.occluded[t] = float((t_alpha[2] * cover).sum() / t_alpha[2].sum())
    occluded = 0.0 if math.isnan(geo.occluded[t]) else geo.occluded[t]
    geo.visible[t] = geo.in_frame[t] * (1.0 - occluded)
    if len(clipped) >= 3 and geo.visible[t] >= MIN_VISIBLE:
        lo, hi = clipped.min(axis=0), clipped.max(axis=0)
        if hi[0] - lo[0] >= 1.0 and hi[1] - lo[1] >= 1.0:
            geo.boxes[t] = (lo[0] + 0.5, lo[1] + 0.5, hi[0] - lo[0], hi[1] - lo[1])
            flo, fhi = poly.min(axis=0), poly.max(axis=0)
            geo.full_boxes[t] = (flo[0] + 0.5, flo[1] + 0.5, fhi[0] - flo[0], fhi[1] - flo[1])


def _measure_clutter(frame: np.ndarray, geo: Geometry, t: int, t_alpha: _TargetAlpha | None) -> None:
    """Records the clutter around the target every _CLUTTER_EVERY frames where it has a box and at least half
    of it is visible. Makes no random draws."""
    if t_alpha is not None and np.isfinite(geo.boxes[t, 0]) and geo.visible[t] >= 0.5 and t % _CLUTTER_EVERY == 0:
        geo.clutter[t] = _clutter(frame, geo.boxes[t], t_alpha[2], t_alpha[0], t_alpha[1])


def _add_noise(frame: np.ndarray, plan: ScenePlan, t: int, rng: np.random.Generator, buf: np.ndarray) -> None:
    """Adds Gaussian sensor noise to ``frame`` in place, stronger in dim light. Random draws: one
    ``rng.integers`` (the seed of OpenCV's generator for this frame), none when the plan has no noise."""
    if plan.noise_sigma <= 0:
        return
    lighting = plan.lighting
    sigma = plan.noise_sigma / math.sqrt(max(lighting.gain[t] if lighting else 1.0, 0.2))
    # OpenCV's generator is 3x faster than numpy's here; seeded per frame, so still deterministic.
    cv2.setRNGSeed(int(rng.integers(1, 2**31 - 1)))
    cv2.randn(buf, (0.0, 0.0, 0.0), (sigma, sigma, sigma))
    frame += buf


def _encode(frame: np.ndarray, plan: ScenePlan, t: int) -> bytes:
    """Frame t rounded to 8 bits and JPEG-encoded at the plan's quality. Makes no random draws."""
    out = np.clip(frame + 0.5, 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(plan.jpeg_quality)])
    if not ok:
        raise RuntimeError(f"JPEG encoding failed for frame {t + 1} of {plan.name}")
    return buf.tobytes()


def _distractor_distances(plan: ScenePlan, homs: np.ndarray, geo: Geometry) -> None:
    """Records, per frame with a box, the distance from the target to the nearest in-frame look-alike, in box
    diagonals (inf: none in the frame). Makes no random draws."""
    width, height = plan.intrinsics.width, plan.intrinsics.height
    for d in plan.distractors:
        for t in range(plan.frames):
            if not np.isfinite(geo.boxes[t, 0]):
                continue
            p = project(homs[t], d.path.centre[t])[0]
            if 0 <= p[0] < width and 0 <= p[1] < height:
                diag = math.hypot(geo.boxes[t, 2], geo.boxes[t, 3])
                geo.distractor_distance[t] = min(
                    geo.distractor_distance[t], float(np.linalg.norm(p - geo.centre[t])) / diag
                )


def render(
    plan: ScenePlan,
    seed: int,
    progress: Callable[[int], None] | None = None,
    keep_target_alpha: bool = False,
    noise: bool = True,
) -> Rendered:
    """Renders every frame of ``plan``; ``seed`` drives the sensor noise only.

    Per frame, in this order: the blurred ground, the camera's motion, the bystanders and look-alikes, the
    target (geometry from its outline, pixels from its sprite), the occluders over it, its visibility and box,
    the light, the clutter, the sensor noise and the JPEG. Then the distances to the look-alikes. The only
    random draws are the noise seeds: one per frame, in frame order, when ``noise`` is on and the plan has any.
    """
    intr = plan.intrinsics
    width, height, n = intr.width, intr.height, plan.frames
    homs = plan.camera.homographies(intr)
    exposure = plan.exposure if plan.exposure is not None else np.zeros(n)
    rng = np.random.default_rng(seed)
    shading = _Shading.of(plan.lighting, width, height)
    below_camera = _below_camera(plan.camera)
    geo = _blank_geometry(n)
    jpegs: list[bytes] = []
    alphas: list[_TargetAlpha] = []
    prev_disp = None
    noise_buf = np.empty((height, width, 3), np.float32)
    for t in range(n):
        inv = np.linalg.inv(homs[t])
        frame = _ground_frame(plan, homs, inv, t, exposure[t], geo)
        prev_disp = _camera_motion(homs, t, width, height, prev_disp, geo)
        for actor in (*plan.bystanders, *plan.distractors):
            _draw(frame, actor, homs, t, _actor_kernel(homs, actor, t, exposure[t]))
        poly, clipped = _target_outline(plan, homs[t], t, below_camera, geo)
        t_alpha = _draw_target(frame, plan.target, homs, t, exposure[t], geo)
        cover = _draw_occluders(frame, plan.occluders, homs, t, exposure[t], t_alpha)
        _visibility_and_box(geo, t, poly, clipped, t_alpha, cover)
        if keep_target_alpha:
            alphas.append(t_alpha if t_alpha else (0, 0, np.zeros((0, 0), np.float32)))
        shading.apply(frame, t, inv)
        geo.illumination[t] = shading.on_target(t, plan.target.path.centre[t : t + 1], geo.centre[t])
        _measure_clutter(frame, geo, t, t_alpha)
        if noise:
            _add_noise(frame, plan, t, rng, noise_buf)
        jpegs.append(_encode(frame, plan, t))
        if progress:
            progress(1)
    _distractor_distances(plan, homs, geo)
    geo.rotation = np.unwrap(geo.rotation)
    return Rendered(jpegs, geo, alphas)


def decode(jpeg: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise RuntimeError("a rendered JPEG frame cannot be decoded")
    return image

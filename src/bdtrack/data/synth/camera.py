"""A pinhole camera on a UAV over the ground plane Z = 0, and its flight: pan, altitude, yaw, shake, manoeuvres.

World frame: X and Y on the ground (mosaic pixels, Y pointing "down" the mosaic), Z pointing into the ground,
so the frame is right-handed and a nadir camera with zero yaw sees the mosaic upright. The camera at
C = (Cx, Cy, -h) maps a ground point P = (X, Y, 0) to ``K R (P - C)``, which on the plane is the homography
``H = K R [[1, 0, -Cx], [0, 1, -Cy], [0, 0, h]]``. Image pixel centres sit at integer coordinates (OpenCV).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from bdtrack.data.synth.ground import smooth_noise


@dataclass(frozen=True)
class Intrinsics:
    """Image size and focal length in pixels; the principal point is the image centre."""

    width: int
    height: int
    focal: float

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float) -> Intrinsics:
        return cls(width, height, width / (2.0 * math.tan(math.radians(hfov_deg) / 2.0)))

    @property
    def matrix(self) -> np.ndarray:
        return np.array(
            [[self.focal, 0, (self.width - 1) / 2], [0, self.focal, (self.height - 1) / 2], [0, 0, 1]],
            dtype=np.float64,
        )


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=np.float64)


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=np.float64)


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)


def gimbal_rotation(yaw: float, tilt: float) -> np.ndarray:
    """World-to-camera rotation of the stabilised gimbal: yaw about the vertical, then tilt forward."""
    # Tilt by -tilt about the camera x axis puts the far ground at the top of the image.
    return _rx(-tilt) @ _rz(yaw)


def _shaken(r0: np.ndarray, shake: np.ndarray) -> np.ndarray:
    """The gimbal's rotation ``r0`` with the (roll, pitch, yaw) jitter ``shake`` applied after it."""
    return _rz(shake[0]) @ _rx(shake[1]) @ _ry(shake[2]) @ r0


def homography(
    intr: Intrinsics, aim: np.ndarray, altitude: float, yaw: float, tilt: float, shake: np.ndarray
) -> np.ndarray:
    """Ground-to-image homography of a camera whose gimbal aims its optical axis at ``aim``.

    ``shake`` (roll, pitch, yaw jitter in radians) is applied after the aim: it moves the picture, as a
    gust does, without moving the camera. The matrix is scaled to ``h[2, 2] = 1``; ``h[2, 2]`` is the depth
    of the world origin, so the scale is negative while the origin lies behind the camera (a tilted camera
    far from where the flight started): :func:`ground_footprint` reads the orientation back from the
    determinant.
    """
    r0 = gimbal_rotation(yaw, tilt)
    axis = r0.T @ np.array([0.0, 0.0, 1.0])
    centre = np.asarray(aim, dtype=np.float64) - altitude * axis[:2] / axis[2]
    r = _shaken(r0, shake)
    m = np.array([[1, 0, -centre[0]], [0, 1, -centre[1]], [0, 0, altitude]], dtype=np.float64)
    h = intr.matrix @ r @ m
    return h / h[2, 2]


def project(h: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Applies a 3x3 homography to (N, 2) points."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 1, 2)
    return cv2.perspectiveTransform(pts, h).reshape(-1, 2)


def local_scale(h: np.ndarray, point: np.ndarray, eps: float = 0.5) -> float:
    """Image pixels per world unit at the ground ``point`` (square root of the Jacobian's determinant)."""
    p = np.asarray(point, dtype=np.float64)
    q = project(h, np.array([p, p + (eps, 0.0), p + (0.0, eps)]))
    jac = np.stack([q[1] - q[0], q[2] - q[0]], axis=1) / eps
    return float(math.sqrt(abs(np.linalg.det(jac))))


def _image_corners(intr: Intrinsics) -> np.ndarray:
    """(4, 2) centres of the corner pixels, clockwise from the top left."""
    w, hh = intr.width - 1, intr.height - 1
    return np.array([[0, 0], [w, 0], [w, hh], [0, hh]], dtype=np.float64)


def ground_footprint(h: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """World corners of the image (4, 2); raises if a corner ray does not reach the ground."""
    corners = np.concatenate([_image_corners(intr), np.ones((4, 1))], axis=1)
    world = (np.linalg.inv(h) @ corners.T).T
    # A corner ray meets the ground in front of the camera when its w has the sign of h's scale c. A camera
    # above the ground has h = c K R M (module docstring) with det(K R M) = focal^2 * altitude > 0, so
    # det(h) has the sign of c^3, that is of c; h[2, 2] = 1 does not fix it (see homography()).
    if np.any(world[:, 2] * np.sign(np.linalg.det(h)) <= 1e-9 * np.abs(world).max()):
        raise ValueError("camera sees the horizon: an image corner does not map onto the ground plane")
    return world[:, :2] / world[:, 2:3]


def smoothstep(t: np.ndarray, start: float, duration: float) -> np.ndarray:
    x = np.clip((np.asarray(t, dtype=np.float64) - start) / max(duration, 1e-9), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclass
class CameraTrack:
    """The flight, one row per frame.

    Attributes:
        aim: (T, 2) ground point the gimbal points at.
        altitude: (T,) height above the ground, world units.
        yaw: (T,) radians.
        tilt: (T,) forward tilt from nadir, radians.
        shake: (T, 3) roll, pitch, yaw jitter in radians.
    """

    aim: np.ndarray
    altitude: np.ndarray
    yaw: np.ndarray
    tilt: np.ndarray
    shake: np.ndarray

    def __len__(self) -> int:
        return len(self.altitude)

    def horizon_margin(self, intr: Intrinsics) -> np.ndarray:
        """(T,) how far below the horizon the image corner nearest to it looks, radians: the smallest
        depression of the four corner rays (the footprint is finite while it is above zero)."""
        rays_cam = np.linalg.inv(intr.matrix) @ np.concatenate([_image_corners(intr), np.ones((4, 1))], axis=1).T
        rays_cam /= np.linalg.norm(rays_cam, axis=0)
        out = np.empty(len(self))
        for t in range(len(self)):
            # World directions of the rays; world Z points into the ground.
            down = (_shaken(gimbal_rotation(self.yaw[t], self.tilt[t]), self.shake[t]).T @ rays_cam)[2]
            out[t] = math.asin(float(np.clip(down.min(), -1.0, 1.0)))
        return out

    def homographies(self, intr: Intrinsics) -> np.ndarray:
        return np.stack(
            [
                homography(intr, self.aim[t], self.altitude[t], self.yaw[t], self.tilt[t], self.shake[t])
                for t in range(len(self))
            ]
        )

    @classmethod
    def static(
        cls, frames: int, aim: tuple[float, float], altitude: float, yaw: float = 0.0, tilt: float = 0.0
    ) -> CameraTrack:
        """A hovering camera (for tests and calibration)."""
        return cls(
            np.tile(np.asarray(aim, np.float64), (frames, 1)),
            np.full(frames, float(altitude)),
            np.full(frames, float(yaw)),
            np.full(frames, float(tilt)),
            np.zeros((frames, 3)),
        )


@dataclass(frozen=True)
class FlightStyle:
    """The random knobs of one flight (drawn by the scene sampler, recorded in meta.json).

    Attributes:
        scale0: Image pixels per world unit at the start (sets the altitude).
        stiffness: Gain of the operator's follow loop on the target (per frame^2).
        framing: Amplitude of the operator's framing error, in world units.
        altitude_events: (start, duration, log-factor) climbs (< 0) and dives (> 0).
        yaw_events: (start, duration, radians) turns.
        manoeuvres: (start, duration, vx, vy) sudden pans: velocity kicks in world units per frame,
            spread over the duration.
        lose_target: (start, duration, dx, dy) the operator looks away: out of view.
        reframes: (start, duration, dx, dy) lasting shifts of the operator's framing (the long split pairs
            one with each look-away, so the target comes back elsewhere in the frame).
        shake_sigma: Per-frame shake innovation, radians.
        gusts: (start, duration, factor) stronger shake.
        tilt0: Forward tilt, radians.
        yaw0: Initial yaw, radians.
        yaw_drift: Per-frame sigma of the yaw-rate random walk, radians.
    """

    scale0: float
    stiffness: float
    framing: float
    altitude_events: tuple[tuple[float, float, float], ...] = ()
    yaw_events: tuple[tuple[float, float, float], ...] = ()
    manoeuvres: tuple[tuple[float, float, float, float], ...] = ()
    lose_target: tuple[tuple[float, float, float, float], ...] = ()
    reframes: tuple[tuple[float, float, float, float], ...] = ()
    shake_sigma: float = 0.001
    gusts: tuple[tuple[float, float, float], ...] = ()
    tilt0: float = 0.0
    yaw0: float = 0.0
    yaw_drift: float = 0.0


def _smooth(rng: np.random.Generator, n: int, amplitude: float, period: float, dims: int = 1) -> np.ndarray:
    """(n, dims) smooth random wander within +-amplitude, about one swing per ``period`` frames."""
    cells = max(2.0, n / period)
    return np.stack([(smooth_noise(rng, n, 1, cells)[0] - 0.5) * 2.0 * amplitude for _ in range(dims)], axis=1)


def fly(rng: np.random.Generator, intr: Intrinsics, target: np.ndarray, style: FlightStyle) -> CameraTrack:
    """Flies the camera after the target's ground path (T, 2) with the given style."""
    n = len(target)
    t = np.arange(n, dtype=np.float64)
    altitude0 = intr.focal / style.scale0
    log_alt = _smooth(rng, n, 0.08, 80.0)[:, 0]
    for start, dur, amount in style.altitude_events:
        log_alt = log_alt + amount * smoothstep(t, start, dur)
    # Zoom at most 2.5x either way, and keep the ground within [0.3, 3] image px per world unit (textures
    # stay sharp, targets stay findable).
    lo = max(math.log(style.scale0 / 3.0), -0.92)
    hi = min(math.log(style.scale0 / 0.3), 0.92)
    log_alt = np.clip(log_alt, lo, hi)
    altitude = altitude0 * np.exp(log_alt)

    rate = np.cumsum(rng.normal(0.0, style.yaw_drift, n)) * 0.5
    yaw = style.yaw0 + np.cumsum(np.clip(rate, -0.02, 0.02))
    for start, dur, amount in style.yaw_events:
        yaw = yaw + amount * smoothstep(t, start, dur)
    tilt = np.clip(style.tilt0 + _smooth(rng, n, math.radians(2.0), 60.0)[:, 0], 0.0, math.radians(25))

    sigma = np.full(n, style.shake_sigma)
    for start, dur, factor in style.gusts:
        sigma = sigma * (1.0 + (factor - 1.0) * ((t >= start) & (t < start + dur)))
    shake = np.zeros((n, 3))
    s = np.zeros(3)
    for i in range(n):
        s = 0.6 * s + rng.normal(0.0, 1.0, 3) * sigma[i] * np.array([0.5, 1.0, 1.0])
        shake[i] = s

    framing = _smooth(rng, n, style.framing, 70.0, dims=2)
    look_away = np.zeros((n, 2))
    for start, dur, dx, dy in style.lose_target:
        bump = smoothstep(t, start, dur * 0.3) * (1.0 - smoothstep(t, start + dur * 0.6, dur * 0.4))
        look_away += bump[:, None] * np.array([dx, dy])
    for start, dur, dx, dy in style.reframes:
        look_away += smoothstep(t, start, dur)[:, None] * np.array([dx, dy])
    push = np.zeros((n, 2))
    for start, dur, vx, vy in style.manoeuvres:
        on = (t >= start) & (t < start + dur)
        push[on] += np.array([vx, vy]) / max(int(on.sum()), 1)
    k = style.stiffness
    damping = 2.0 * math.sqrt(k)
    # The operator frames in image terms: framing errors shrink on the ground as the camera descends.
    zoom = (altitude / altitude0)[:, None]
    goal = target + (framing + look_away) * zoom
    goal_vel = np.gradient(goal, axis=0) if n > 1 else np.zeros_like(goal)
    aim = np.zeros((n, 2))
    pos = target[0] + framing[0] * 0.2
    vel = np.zeros(2)
    for i in range(n):
        # A PD follow loop with the goal's velocity as feed-forward: no lag at constant speed, some lag
        # whenever the target or the framing accelerates.
        vel = vel + k * (goal[i] - pos) + damping * (goal_vel[i] - vel) + push[i]
        pos = pos + vel
        aim[i] = pos
    return CameraTrack(aim, altitude, yaw, tilt, shake)

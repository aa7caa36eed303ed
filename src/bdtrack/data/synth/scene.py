"""The plan of one synthetic sequence: every random decision, drawn once from the sequence's seed.

:func:`sample_scene` draws a :class:`ScenePlan` (its first draws, up to the camera's flight, are
:func:`sample_flight`); :mod:`bdtrack.data.synth.render` turns it into frames and geometry. A plan can also
be assembled by hand from the same parts (tests do), so the renderer never knows whether its input was random.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bdtrack.data.synth.camera import (
    CameraTrack,
    FlightStyle,
    Intrinsics,
    fly,
    ground_footprint,
    local_scale,
    smoothstep,
)
from bdtrack.data.synth.ground import Ground, Patch, Road, bake_shadows, build_ground, smooth_noise
from bdtrack.data.synth.sources import ImageSource, SourcePool, load_source
from bdtrack.data.synth.targets import (
    Actor,
    GroundPath,
    cut_out,
    recolour,
    slab_sprite,
    speed_profile,
    tree_sprite,
    walk,
)

SPLIT_CODES = {"train": 1, "test": 2, "long": 3}
# The long split (UAV20L-like) plans this many frames per full occlusion and per out-of-view exit.
LONG_FRAMES_PER_OCCLUSION = 500
LONG_FRAMES_PER_EXIT = 700
# Scenario probabilities: how often each event is planned. The attributes are measured afterwards from
# the geometry, so these set the mix of the benchmark, not its labels.
SCENARIO_PROBS = {
    "small_target": 0.3,
    "road": 0.5,
    "bursts": 0.45,
    "manoeuvre": 0.35,
    "altitude_change": 0.5,
    "yaw_turn": 0.35,
    "target_turns": 0.5,
    "lose_target": 0.2,
    "full_occlusion": 0.4,
    "partial_occlusion": 0.4,
    "bridge": 0.15,
    "distractors": 0.4,
    "illumination_change": 0.3,
    "cloud_shadows": 0.25,
    "long_exposure": 0.45,
    "gusts": 0.3,
    "tilted": 0.5,
}


@dataclass(frozen=True)
class Cloud:
    """A soft cloud shadow drifting over the ground (world units): centre at frame 0, velocity, sigma, depth."""

    centre: tuple[float, float]
    velocity: tuple[float, float]
    sigma: float
    depth: float


@dataclass
class Lighting:
    """Illumination: global gain per frame, cloud shadows, vignetting and white balance (BGR gains)."""

    gain: np.ndarray
    clouds: tuple[Cloud, ...] = ()
    vignette: float = 0.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)

    @classmethod
    def constant(cls, frames: int) -> Lighting:
        return cls(np.ones(frames))


@dataclass
class ScenePlan:
    """Everything needed to render one sequence.

    Attributes:
        name: Sequence name (``synth_test_0001``).
        intrinsics: Image size and focal length.
        camera: The flight.
        ground: The ground mosaic.
        target: The tracked object.
        distractors: Look-alikes cut from the target's photo (similar objects).
        bystanders: Other moving objects from other photos of the split.
        occluders: Static trees and slabs drawn above everything else.
        lighting: Illumination.
        exposure: (T,) exposure time as a fraction of the frame interval (blur length = exposure x motion).
        noise_sigma: Sensor noise sigma at unit gain, grey levels.
        jpeg_quality: JPEG quality of the written frames.
        info: What was drawn, for meta.json (sources, crops, planned events).
    """

    name: str
    intrinsics: Intrinsics
    camera: CameraTrack
    ground: Ground
    target: Actor
    distractors: list[Actor] = field(default_factory=list)
    bystanders: list[Actor] = field(default_factory=list)
    occluders: list[Actor] = field(default_factory=list)
    lighting: Lighting | None = None
    exposure: np.ndarray | None = None
    noise_sigma: float = 0.0
    jpeg_quality: int = 90
    info: dict = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return len(self.camera)


def sequence_name(split: str, index: int) -> str:
    return f"synth_{split}_{index + 1:04d}"


def sequence_rng(seed: int, split: str, index: int) -> np.random.Generator:
    """The sequence's own stream: independent of worker count, order and the other sequences."""
    return np.random.default_rng(np.random.SeedSequence(entropy=int(seed), spawn_key=(SPLIT_CODES[split], int(index))))


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _pick_crop(
    rng: np.random.Generator, image: np.ndarray, aspect: float, frac: tuple[float, float]
) -> tuple[int, int, int, int]:
    """A textured crop (x, y, w, h) with width / height = ``aspect``; the most textured of a few tries."""
    h_img, w_img = image.shape[:2]
    gray = image[..., :3].mean(axis=2) if image.ndim == 3 else image
    best, best_score = None, -1.0
    for _ in range(12):
        side = rng.uniform(*frac) * min(h_img, w_img)
        w = int(max(6, min(w_img, side * math.sqrt(aspect))))
        h = int(max(4, min(h_img, side / math.sqrt(aspect))))
        x, y = int(rng.integers(0, w_img - w + 1)), int(rng.integers(0, h_img - h + 1))
        patch = gray[y : y + h, x : x + w]
        mean, std = float(patch.mean()), float(patch.std())
        score = std * (1.0 if 35 < mean < 225 else 0.3)
        if image.ndim == 3 and image.shape[2] == 4:
            score *= float((image[y : y + h, x : x + w, 3] > 127).mean())
        if score > best_score:
            best, best_score = (x, y, w, h), score
        if score > 28:
            break
    return best


def _crop_for(
    rng: np.random.Generator, source: ImageSource, image: np.ndarray, aspect: float
) -> tuple[int, int, int, int]:
    if source.name.startswith("user:objects") and image.shape[2] == 4:
        return (0, 0, image.shape[1], image.shape[0])  # an object with its own alpha: the whole image
    if source.kind == "texture":  # aerial photo: vehicle-sized crops
        return _pick_crop(rng, image, aspect, (0.04, 0.12))
    return _pick_crop(rng, image, aspect, (0.15, 0.45))


def _events(
    rng: np.random.Generator, frames: int, count: int, dur: tuple[float, float], first: float = 8.0
) -> list[tuple[float, float]]:
    out = []
    for _ in range(count):
        d = rng.uniform(*dur)
        start = rng.uniform(first, max(first + 1.0, frames - d * 0.5))
        out.append((float(start), float(d)))
    return out


def _plan_flight(
    rng: np.random.Generator, n: int, intr: Intrinsics, scale0: float, flags: dict, long: bool = False
) -> FlightStyle:
    view = intr.width / scale0  # world width seen at the start
    sign = lambda: float(rng.choice([-1.0, 1.0]))  # noqa: E731
    alt = (
        tuple((s, d, sign() * rng.uniform(0.55, 1.1)) for s, d in _events(rng, n, int(rng.integers(1, 3)), (20, 60)))
        if flags["altitude_change"]
        else ()
    )
    yaw = (
        tuple(
            (s, d, sign() * math.radians(rng.uniform(45, 140)))
            for s, d in _events(rng, n, int(rng.integers(1, 3)), (15, 50))
        )
        if flags["yaw_turn"]
        else ()
    )
    stiffness = rng.uniform(0.02, 0.12)
    man = ()
    if flags["manoeuvre"]:
        # A velocity kick the follow loop then takes back: a critically damped loop with natural frequency
        # w peaks at kick / (w e), so the kick is sized for an excursion of `frac` of the half view.
        kicks = []
        for (s, d), a in zip(
            _events(rng, n, int(rng.integers(1, 4)), (2, 6)), rng.uniform(0, 2 * math.pi, 3), strict=False
        ):
            frac = rng.uniform(0.3, 0.9)
            kick = frac * (view / 2) * math.sqrt(stiffness) * math.e
            kicks.append((s, d, kick * math.cos(a), kick * math.sin(a)))
        man = tuple(kicks)
    lose = ()
    reframes = ()
    if long:
        # Several exits, spread over the sequence, each followed by a new framing: the target re-enters
        # elsewhere in the frame (a quarter to a third of the view off the old spot).
        count = max(2, n // LONG_FRAMES_PER_EXIT)
        exits, shifts = [], []
        for k in range(count):
            a = rng.uniform(0, 2 * math.pi)
            d = rng.uniform(30, 80)
            s = (k + rng.uniform(0.2, 0.7)) * n / count
            mag = rng.uniform(0.8, 1.1) * view
            exits.append((float(s), float(d), mag * math.cos(a), mag * math.sin(a)))
            b, shift = rng.uniform(0, 2 * math.pi), rng.uniform(0.25, 0.33) * view
            shifts.append((float(s + 0.5 * d), float(0.4 * d), shift * math.cos(b), shift * math.sin(b)))
        lose, reframes = tuple(exits), tuple(shifts)
    elif flags["lose_target"]:
        a = rng.uniform(0, 2 * math.pi)
        ((s, d),) = _events(rng, n, 1, (20, 50), first=0.2 * n)
        mag = rng.uniform(0.7, 1.1) * view
        lose = ((s, d, mag * math.cos(a), mag * math.sin(a)),)
    gusts = (
        tuple((s, d, rng.uniform(3, 7)) for s, d in _events(rng, n, int(rng.integers(1, 3)), (8, 30)))
        if flags["gusts"]
        else ()
    )
    return FlightStyle(
        scale0=scale0,
        stiffness=stiffness,
        framing=rng.uniform(0.04, 0.15) * view,
        altitude_events=alt,
        yaw_events=yaw,
        manoeuvres=tuple((float(a), float(b), float(c), float(d)) for a, b, c, d in man),
        lose_target=tuple((float(a), float(b), float(c), float(d)) for a, b, c, d in lose),
        reframes=reframes,
        shake_sigma=math.radians(rng.uniform(0.02, 0.12) * (2.0 if flags["long_exposure"] else 1.0)),
        gusts=gusts,
        tilt0=math.radians(rng.uniform(5, 20) if flags["tilted"] else rng.uniform(0, 4)),
        yaw0=rng.uniform(0, 2 * math.pi),
        yaw_drift=math.radians(rng.uniform(0.0, 0.05)),
    )


def _heading_of(centre: np.ndarray, fallback: float) -> np.ndarray:
    """Heading along a path's own motion; keeps the last heading while it stands still."""
    d = np.diff(centre, axis=0, prepend=centre[:1])
    heading = np.empty(len(centre))
    last = fallback
    for i, (dx, dy) in enumerate(d):
        if dx * dx + dy * dy > 1e-4:
            last = math.atan2(dy, dx)
        heading[i] = last
    return np.unwrap(heading)


@dataclass(frozen=True)
class TargetFlight:
    """What a sequence draws first: the scenario, the camera, the target's look, its path and the flight.

    Attributes:
        flags: The planned scenario (``SCENARIO_PROBS`` keys, plus ``gusts`` forced by long exposures).
        intrinsics: Image size and focal length.
        scale0: Image pixels per world unit at the start.
        source: The target's photo; ``image`` its pixels, ``crop`` (x, y, w, h) the cut-out's rectangle.
        long_px: The target's length in image pixels at the start; ``aspect`` its length over its width.
        shape: ``rect`` or ``ellipse``.
        sprite_long: The sprite's length in pixels; ``feather`` its edge softness.
        base_speed: The target's cruising speed, world units per frame; ``speed`` (T,) its speed profile.
        heading0: The target's first heading, radians.
        path: The target's ground path.
        camera: The flight after it.
    """

    flags: dict
    intrinsics: Intrinsics
    scale0: float
    source: ImageSource
    image: np.ndarray
    crop: tuple[int, int, int, int]
    long_px: float
    aspect: float
    shape: str
    sprite_long: float
    feather: float
    base_speed: float
    speed: np.ndarray
    heading0: float
    path: GroundPath
    camera: CameraTrack


def _target_scale(width: int) -> float:
    """Target sizes are quoted for 640-pixel-wide frames and scale with the frame width."""
    return float(np.clip(width / 640.0, 0.25, 3.0))


def sample_flight(
    rng: np.random.Generator,
    pool: SourcePool,
    size: tuple[int, int] = (640, 360),
    frames: int = 200,
    long: bool = False,
) -> TargetFlight:
    """The first draws of :func:`sample_scene` (same arguments, same stream): the camera track of a
    sequence without its ground, look-alikes or occluders, which take most of a plan's time."""
    width, height = size
    n = int(frames)
    flags = {k: bool(rng.random() < p) for k, p in SCENARIO_PROBS.items()}
    if long:
        flags["full_occlusion"] = flags["lose_target"] = True
    # Long exposures come with a shaky platform (wind): that is what blurs real UAV footage.
    flags["gusts"] = flags["gusts"] or (flags["long_exposure"] and rng.random() < 0.8)
    intr = Intrinsics.from_fov(width, height, rng.uniform(55, 75))
    scale0 = rng.uniform(0.6, 1.5)

    # The target: a cut-out of a photo of this split.
    source = pool.target_photos[int(rng.integers(len(pool.target_photos)))]
    image = load_source(source)
    px = _target_scale(width)
    long_px = px * (_log_uniform(rng, 10, 28) if flags["small_target"] else _log_uniform(rng, 30, 95))
    aspect = rng.uniform(1.0, max(1.0, min(2.4, long_px / 6.0)))
    crop = _crop_for(rng, source, image, aspect)
    if image.shape[2] == 4:
        aspect = crop[2] / crop[3]
    shape = "ellipse" if rng.random() < 0.4 else "rect"
    zoom_room = 2.6 if flags["altitude_change"] else 1.4
    sprite_long = float(np.clip(long_px * zoom_room, 24, 220))
    feather = rng.uniform(1.0, 2.5)

    # Its path on the ground (world units = image px at scale 1).
    base = _log_uniform(rng, 0.4, 3.5) / scale0
    # Bursts speed the target up to 3-6x, but to no more than 12 px / frame at the starting scale.
    burst_max = max(1.5, 12.0 / (base * scale0))
    bursts = (
        tuple(
            (s, d, min(burst_max, rng.uniform(3.0, 6.0))) for s, d in _events(rng, n, int(rng.integers(1, 4)), (8, 30))
        )
        if flags["bursts"]
        else ()
    )
    stops = tuple(_events(rng, n, 1, (15, 40))) if rng.random() < 0.15 else ()
    speed = speed_profile(rng, n, base, bursts, stops)
    turn_sigma = rng.uniform(0.0005, 0.002) if flags["road"] else rng.uniform(0.001, 0.006)
    turns = (
        tuple(
            (s, d, float(rng.choice([-1, 1])) * math.radians(rng.uniform(60, 150)))
            for s, d in _events(rng, n, int(rng.integers(1, 3)), (12, 40))
        )
        if flags["target_turns"]
        else ()
    )
    heading0 = rng.uniform(0, 2 * math.pi)
    path = walk(rng, np.zeros(2), heading0, speed, turn_sigma, turns)

    style = _plan_flight(rng, n, intr, scale0, flags, long)
    camera = fly(rng, intr, path.centre, style)
    return TargetFlight(
        flags=flags,
        intrinsics=intr,
        scale0=scale0,
        source=source,
        image=image,
        crop=crop,
        long_px=long_px,
        aspect=aspect,
        shape=shape,
        sprite_long=sprite_long,
        feather=feather,
        base_speed=base,
        speed=speed,
        heading0=heading0,
        path=path,
        camera=camera,
    )


def sample_scene(
    rng: np.random.Generator,
    pool: SourcePool,
    name: str,
    size: tuple[int, int] = (640, 360),
    frames: int = 200,
    long: bool = False,
) -> ScenePlan:
    """Draws one sequence's plan from ``pool`` (the split's images).

    ``long`` (the long split): at least three full occlusions (one per ``LONG_FRAMES_PER_OCCLUSION``
    frames) and two out-of-view exits (one per ``LONG_FRAMES_PER_EXIT``) with re-entries elsewhere.

    The steps draw from ``rng`` in this order: the flight (:func:`sample_flight`), the ground, the
    look-alikes, the bystanders, the occluders (scattered trees, then the planned occlusions), their
    shadows, the lighting and exposure, the sensor noise and the JPEG quality.
    """
    width = size[0]
    n = int(frames)
    drawn = sample_flight(rng, pool, size, frames, long)
    intr, path = drawn.intrinsics, drawn.path
    sprite = cut_out(
        drawn.image,
        drawn.crop,
        (drawn.sprite_long, drawn.sprite_long / drawn.aspect),
        drawn.shape,
        drawn.feather,
        drawn.source.name,
    )
    homs = drawn.camera.homographies(intr)
    s_target = local_scale(homs[0], path.centre[0])
    target = Actor(sprite, path, (drawn.long_px / s_target) / drawn.sprite_long, "target")
    t_len = drawn.long_px / s_target  # target length in world units
    t_wid = t_len / drawn.aspect

    # The ground must cover every frame's footprint.
    corners = np.concatenate([ground_footprint(h, intr) for h in homs])
    margin = 48.0
    extent = (*(corners.min(axis=0) - margin), *(corners.max(axis=0) + margin))
    photos_other = [p for p in pool.photos if p.name != drawn.source.name] or list(pool.photos)

    ground = _sample_ground(rng, pool, drawn, extent, photos_other, t_wid, n)
    distractors = _sample_distractors(rng, drawn, target, t_len, t_wid, n) if drawn.flags["distractors"] else []
    bystanders = _sample_bystanders(rng, drawn, photos_other, _target_scale(width), n)
    # Occluders: scattered trees, plus planned occlusions of the target's path.
    occlusions = _Occlusions(rng, pool, drawn, n, t_len, t_wid, long)
    occluders = occlusions.scattered_trees(extent)
    events = [
        *(occlusions.full() if drawn.flags["full_occlusion"] else []),
        *(occlusions.partial() if drawn.flags["partial_occlusion"] else []),
        *(occlusions.bridge() if drawn.flags["bridge"] else []),
    ]
    occluders += [actor for actor, _ in events]
    planned = [event for _, event in events]
    _bake_occluder_shadows(rng, ground, occluders)

    lighting = _plan_lighting(rng, n, drawn.flags, path.centre, intr.width / drawn.scale0)
    e0 = rng.uniform(0.7, 1.0) if drawn.flags["long_exposure"] else rng.uniform(0.08, 0.45)
    exposure = np.clip(e0 / np.sqrt(lighting.gain), 0.03, 1.0)

    info = {
        "flags": drawn.flags,
        "target": {
            "source": drawn.source.name,
            "crop": list(drawn.crop),
            "shape": drawn.shape,
            "long_px": round(drawn.long_px, 2),
            "aspect": round(drawn.aspect, 3),
        },
        "distractor_sources": sorted({d.sprite.source for d in distractors}),
        "bystander_sources": sorted({b.sprite.source for b in bystanders}),
        "ground_sources": ground.sources,
        "planned_occlusions": [[kind, int(t)] for kind, t in planned],
        "hfov_deg": round(math.degrees(2 * math.atan(width / 2 / intr.focal)), 2),
        "scale0": round(drawn.scale0, 4),
        "exposure0": round(float(e0), 3),
    }
    return ScenePlan(
        name=name,
        intrinsics=intr,
        camera=drawn.camera,
        ground=ground,
        target=target,
        distractors=distractors,
        bystanders=bystanders,
        occluders=occluders,
        lighting=lighting,
        exposure=exposure,
        noise_sigma=rng.uniform(1.0, 4.5),
        jpeg_quality=int(rng.integers(60, 96)),
        info=info,
    )


def _sample_ground(
    rng: np.random.Generator,
    pool: SourcePool,
    drawn: TargetFlight,
    extent: tuple[float, float, float, float],
    photos_other: list[ImageSource],
    t_wid: float,
    n: int,
) -> Ground:
    """The ground mosaic over ``extent``: a road under the target's path (when planned), up to two other
    roads, up to two photo patches."""
    path, scale0 = drawn.path, drawn.scale0
    roads = []
    if drawn.flags["road"]:
        step = max(1, n // 30)
        pts = path.centre[::step]
        ext = 3000.0
        head = pts[0] - ext * np.array([math.cos(path.heading[0]), math.sin(path.heading[0])])
        tail = pts[-1] + ext * np.array([math.cos(path.heading[-1]), math.sin(path.heading[-1])])
        roads.append(Road(np.vstack([head, pts, tail]), t_wid * rng.uniform(2.5, 4.0), bool(rng.random() < 0.7)))
    for _ in range(int(rng.integers(0, 3))):
        c = np.array([rng.uniform(extent[0], extent[2]), rng.uniform(extent[1], extent[3])])
        a = rng.uniform(0, math.pi)
        d = 5000.0 * np.array([math.cos(a), math.sin(a)])
        roads.append(Road(np.stack([c - d, c + d]), rng.uniform(20, 60) / scale0, bool(rng.random() < 0.5)))
    patches = []
    for _ in range(int(rng.integers(0, 3))):
        # Roof- or plaza-sized photo patches: clutter on the ground, never dominating the view.
        src = photos_other[int(rng.integers(len(photos_other)))]
        img = load_source(src)
        pc = _pick_crop(rng, img, rng.uniform(0.7, 1.5), (0.2, 0.5))
        side = rng.uniform(50, 160) / scale0
        centre = (rng.uniform(extent[0], extent[2]), rng.uniform(extent[1], extent[3]))
        patches.append(Patch(src, pc, centre, (side, side * pc[3] / pc[2]), rng.uniform(0, math.pi)))
    return build_ground(rng, pool.textures, extent, roads, patches, scale0)


def _sample_distractors(
    rng: np.random.Generator, drawn: TargetFlight, target: Actor, t_len: float, t_wid: float, n: int
) -> list[Actor]:
    """One to four look-alikes: the same photo, recoloured, rescaled, or a neighbouring crop; in a convoy
    on the target's road or wandering beside it."""
    image, path, aspect = drawn.image, drawn.path, drawn.aspect
    distractors: list[Actor] = []
    for _ in range(int(rng.integers(1, 5))):
        x, y, w, h = drawn.crop
        if rng.random() < 0.5 and image.shape[2] != 4:
            dx, dy = (rng.uniform(-1, 1, 2) * np.array([w, h]) * 0.6).astype(int)
            x = int(np.clip(x + dx, 0, image.shape[1] - w))
            y = int(np.clip(y + dy, 0, image.shape[0] - h))
        look = image.copy()
        look[..., :3] = recolour(
            np.ascontiguousarray(image[..., :3]),
            rng.uniform(-35, 35),
            rng.uniform(0.7, 1.3),
            rng.uniform(0.75, 1.25),
        )
        spr = cut_out(
            look,
            (x, y, w, h),
            (drawn.sprite_long, drawn.sprite_long / aspect),
            drawn.shape,
            rng.uniform(1.0, 2.5),
            drawn.source.name,
        )
        lag = int(rng.integers(8, 40))
        side = float(rng.choice([-1, 1])) * rng.uniform(1.2, 3.5) * t_wid * 2
        normal = np.stack([-np.sin(path.heading), np.cos(path.heading)], axis=1)
        if drawn.flags["road"] and rng.random() < 0.6:
            # A convoy on the same road, ahead or behind.
            idx = np.clip(np.arange(n) + (lag if rng.random() < 0.5 else -lag), 0, n - 1)
            centre = path.centre[idx] + normal[idx] * rng.uniform(-0.3, 0.3) * t_wid
            if idx[0] == 0:
                back = (lag + 2) * drawn.base_speed * np.array([math.cos(drawn.heading0), math.sin(drawn.heading0)])
                centre = centre - back * (idx == 0)[:, None]
        else:
            wander = np.stack([smooth_noise(rng, n, 1, max(2, n / 60))[0] - 0.5 for _ in range(2)], axis=1)
            centre = path.centre + normal * side + wander * rng.uniform(2.0, 6.0) * t_len
        heading = _heading_of(centre, float(path.heading[0]))
        distractors.append(Actor(spr, GroundPath(centre, heading), target.scale * rng.uniform(0.8, 1.25), "distractor"))
    return distractors


def _sample_bystanders(
    rng: np.random.Generator, drawn: TargetFlight, photos_other: list[ImageSource], px: float, n: int
) -> list[Actor]:
    """Up to three other moving objects cut from other photos of the split, walking near the target's path;
    ``px`` scales their sizes with the frame width."""
    path, scale0, width = drawn.path, drawn.scale0, drawn.intrinsics.width
    bystanders: list[Actor] = []
    for _ in range(int(rng.integers(0, 4))):
        src = photos_other[int(rng.integers(len(photos_other)))]
        img = load_source(src)
        asp = rng.uniform(1.0, 2.2)
        bc = _crop_for(rng, src, img, asp)
        b_long = px * _log_uniform(rng, 14, 90)
        spr = cut_out(
            img,
            bc,
            (min(200.0, b_long * 1.5), min(200.0, b_long * 1.5) / asp),
            "rect" if rng.random() < 0.6 else "ellipse",
            rng.uniform(1, 2.5),
            src.name,
        )
        start = path.centre[int(rng.integers(n))] + rng.normal(0, 1.0, 2) * width / scale0 * 0.4
        sp = speed_profile(rng, n, _log_uniform(rng, 0.2, 3.0) / scale0, ())
        bpath = walk(rng, start, rng.uniform(0, 2 * math.pi), sp, rng.uniform(0.003, 0.02))
        bystanders.append(Actor(spr, bpath, (b_long / scale0) / spr.size[0], "bystander"))
    return bystanders


class _Occlusions:
    """The occluders of one plan: scattered trees, then the planned full and partial occlusions and the
    bridge, none hiding the target for more than ``max_hidden`` frames or touching it in the first frames."""

    def __init__(
        self,
        rng: np.random.Generator,
        pool: SourcePool,
        drawn: TargetFlight,
        n: int,
        t_len: float,
        t_wid: float,
        long: bool,
    ) -> None:
        self.rng, self.pool, self.path, self.speed, self.scale0 = rng, pool, drawn.path, drawn.speed, drawn.scale0
        self.n, self.t_len, self.t_wid, self.long = n, t_len, t_wid, long
        self.foliage = load_source(next((s for s in pool.textures if s.name == "skimage:grass"), pool.textures[0]))
        # No occluder may hide the target for longer than this (UAV123's full occlusions are short).
        self.max_hidden = max(10, min(40, int(0.2 * n))) if not long else 90  # UAV20L's last longer
        self.half_diag = 0.5 * math.hypot(t_len, t_wid)
        self.first_event = max(6, int(0.15 * n))

    def hidden_frames(self, centre: np.ndarray, half: tuple[float, float], angle: float) -> int:
        """Frames in which the target's centre lies inside the occluder's (half-length, half-width) box;
        a large number when the occluder would touch the target in the first frames (the tracker's
        initialisation frame must show the whole target)."""
        c, s_ = math.cos(angle), math.sin(angle)
        rel = self.path.centre - centre
        u, v = rel @ np.array([c, s_]), rel @ np.array([-s_, c])
        grow = self.half_diag * 1.2
        start = rel[: min(self.n, 6)]
        if (
            (np.abs(start @ np.array([c, s_])) < half[0] + grow) & (np.abs(start @ np.array([-s_, c])) < half[1] + grow)
        ).any():
            return 1 << 30
        return int(((np.abs(u) < half[0]) & (np.abs(v) < half[1])).sum())

    def event_time(self, fast: bool = False) -> int:
        """A frame for a planned occlusion; ``fast`` favours frames where the target moves quickly, which
        keeps a full occlusion short."""
        n, rng = self.n, self.rng
        lo = min(self.first_event, n - 1)
        hi = max(lo + 1, n - 5)
        if not fast:
            return int(min(n - 1, rng.integers(lo, hi)))
        w = self.speed[lo:hi] ** 2
        return int(min(n - 1, lo + rng.choice(len(w), p=w / w.sum())))

    def scattered_trees(self, extent: tuple[float, float, float, float]) -> list[Actor]:
        """Trees over the ground, away from the target's first frames."""
        rng, n, t_len = self.rng, self.n, self.t_len
        trees: list[Actor] = []
        area = (extent[2] - extent[0]) * (extent[3] - extent[1])
        early = self.path.centre[: min(n, 6)]
        for _ in range(int(min(40, rng.uniform(0, 3) * area / 1e6))):
            radius = rng.uniform(0.6, 2.0) * t_len + rng.uniform(8, 30) / self.scale0
            c = np.array([rng.uniform(extent[0], extent[2]), rng.uniform(extent[1], extent[3])])
            if np.min(np.linalg.norm(early - c, axis=1)) < radius * 1.4 + t_len:
                continue
            if self.hidden_frames(c, (radius * 0.8, radius * 0.8), 0.0) > self.max_hidden:
                continue
            trees.append(_tree(rng, self.foliage, c, radius, n))
        return trees

    def full(self) -> list[tuple[Actor, tuple[str, int]]]:
        """A tree that hides the whole target for a few frames; the long split one in each of ``wanted``
        equal parts of the sequence."""
        rng, n, speed, path, half_diag = self.rng, self.n, self.speed, self.path, self.half_diag
        made = []
        wanted = max(3, n // LONG_FRAMES_PER_OCCLUSION) if self.long else 1
        for part in range(wanted):
            for _ in range(10):
                if self.long:
                    # Fast frames of the part, as event_time(fast=True) favours them over the sequence.
                    lo = max(self.first_event, part * n // wanted)
                    w = speed[lo : max(lo + 1, (part + 1) * n // wanted - 5)] ** 2
                    te = int(lo + rng.choice(len(w), p=w / w.sum()))
                else:
                    te = self.event_time(fast=True)
                # Sized so that the target stays fully hidden for about `hidden` frames at its speed there.
                hidden = rng.uniform(4, 30)
                radius = max(1.3 * half_diag, math.hypot(self.t_len / 2 + speed[te] * hidden / 2, self.t_wid / 2) * 1.1)
                if self.hidden_frames(path.centre[te], (radius - half_diag * 0.5,) * 2, 0.0) <= self.max_hidden:
                    made.append((_tree(rng, self.foliage, path.centre[te], radius, n), ("full", te)))
                    break
        return made

    def partial(self) -> list[tuple[Actor, tuple[str, int]]]:
        """A tree beside the target's path that hides part of it."""
        rng, path, t_wid = self.rng, self.path, self.t_wid
        for _ in range(6):
            te = self.event_time()
            radius = self.t_len * rng.uniform(0.7, 1.4)
            normal = np.array([-math.sin(path.heading[te]), math.cos(path.heading[te])])
            offset = radius + t_wid * rng.uniform(-0.45, 0.2)
            centre = path.centre[te] + normal * offset * float(rng.choice([-1, 1]))
            if self.hidden_frames(centre, (radius, radius), 0.0) <= self.max_hidden:
                return [(_tree(rng, self.foliage, centre, radius, self.n), ("partial", te))]
        return []

    def bridge(self) -> list[tuple[Actor, tuple[str, int]]]:
        """A slab across the target's path that it passes under."""
        rng, path, t_len, textures = self.rng, self.path, self.t_len, self.pool.textures
        for _ in range(6):
            te = self.event_time()
            along = t_len * rng.uniform(1.1, 1.4) + self.speed[te] * rng.uniform(4, 30)
            across = t_len * rng.uniform(3, 5)
            angle = float(path.heading[te])
            if self.hidden_frames(path.centre[te], (along / 2, across / 2), angle) > self.max_hidden:
                continue
            slab_src = textures[int(rng.integers(len(textures)))]
            slab_img = load_source(slab_src)
            sc = _pick_crop(rng, slab_img, along / across, (0.3, 0.6))
            px = max(along, across) / 200.0  # world units per sprite pixel: at most 200 px
            spr = slab_sprite(slab_img, sc, (along / px, across / px), slab_src.name)
            slab = Actor(spr, GroundPath.still(self.n, tuple(path.centre[te]), angle), px, "occluder")
            return [(slab, ("bridge", te))]
        return []


def _bake_occluder_shadows(rng: np.random.Generator, ground: Ground, occluders: list[Actor]) -> None:
    """Every occluder's shadow, cast by one sun, baked into the ground."""
    sun = rng.uniform(0, 2 * math.pi)
    shadow_len = rng.uniform(0.15, 0.5)
    shadows = []
    for occ in occluders:
        m = occ.sprite_to_world(0).copy()
        m[:2, 2] += shadow_len * occ.radius * np.array([math.cos(sun), math.sin(sun)])
        shadows.append((m, occ.sprite.levels[0][..., 3]))
    bake_shadows(ground, shadows, rng.uniform(0.25, 0.5))


def _tree(rng: np.random.Generator, foliage: np.ndarray, centre: np.ndarray, radius: float, frames: int) -> Actor:
    px = float(np.clip(radius, 6, 90))  # sprite resolution: at most 90 px radius
    spr = tree_sprite(rng, foliage, px)
    return Actor(spr, GroundPath.still(frames, tuple(centre), rng.uniform(0, 2 * math.pi)), radius / px, "occluder")


def _plan_lighting(rng: np.random.Generator, n: int, flags: dict, centre: np.ndarray, view: float) -> Lighting:
    t = np.arange(n, dtype=np.float64)
    log_gain = 0.05 * (smooth_noise(rng, n, 1, max(2.0, n / 50))[0] - 0.5)
    if flags["illumination_change"]:
        for start, dur in _events(rng, n, int(rng.integers(1, 3)), (10, 40), first=0.1 * n):
            amount = math.log(rng.uniform(0.4, 0.65)) if rng.random() < 0.6 else math.log(rng.uniform(1.5, 1.9))
            ramp = smoothstep(t, start, dur)
            hold = rng.uniform(20, 80)
            back = smoothstep(t, start + dur + hold, dur) if rng.random() < 0.5 else 0.0
            log_gain = log_gain + amount * (ramp - back)
    log_gain = np.clip(log_gain, math.log(0.4), math.log(1.9))
    clouds = []
    if flags["cloud_shadows"]:
        for _ in range(int(rng.integers(1, 3))):
            tc = rng.uniform(0.2, 0.8) * n
            v = rng.uniform(1.0, 5.0)
            a = rng.uniform(0, 2 * math.pi)
            vel = v * np.array([math.cos(a), math.sin(a)])
            # Positioned so that the shadow passes over the target at frame tc.
            c0 = centre[int(tc)] - vel * tc
            clouds.append(Cloud(tuple(c0), tuple(vel), rng.uniform(0.3, 0.9) * view, rng.uniform(0.3, 0.6)))
    wb = tuple(float(v) for v in rng.uniform(0.9, 1.1, 3))
    return Lighting(np.exp(log_gain), tuple(clouds), rng.uniform(0.0, 0.3), wb)

"""Per-sequence attribute flags measured from the generation's geometry.

The first 12 are UAV123's, in UAV123's column order; the 13th is UAVDT's motion blur (MB). Where UAV123
or UAVTrack112 define an attribute by a number, that number is used (SV, ARC, LR, FM); the others are
measured from quantities only a generator knows exactly (visible shares, light on the target, blur
kernel lengths) with the thresholds below, documented in docs/synthetic.md.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from bdtrack.data.synth.render import Geometry

UAV123_ATTRIBUTES = ("SV", "ARC", "LR", "FM", "FOC", "POC", "OV", "BC", "IV", "VC", "CM", "SOB")
ATTRIBUTES = (*UAV123_ATTRIBUTES, "MB")


@dataclass(frozen=True)
class AttributeThresholds:
    """Thresholds of the flags (a flag is set when *some* frame, or the stated share of frames, passes).

    Attributes:
        scale_range: SV when the box area over the first frame's leaves this range (UAV123: [0.5, 2]).
        aspect_range: ARC when the aspect ratio (w / h) over the first frame's leaves it (UAV123: [0.5, 2]).
        low_res_area: LR when a box is smaller than this many px^2 (UAV123 / UAVTrack112: 400).
            SV, ARC and LR use the footprint's box before clipping to the frame, in visible frames.
        fast_motion_px: FM when the box centre moves more than this between two frames (UAV123: 20).
        full_occlusion: FOC when occluders cover at least this share of the in-frame footprint.
        partial_occlusion: POC when they cover at least this share, but less than ``full_occlusion``.
        out_of_view: OV when at least this share of the footprint lies outside the frame.
        clutter: BC when the median colour similarity of target and surroundings reaches this.
        illumination_ratio: IV when brightest / darkest light on the visible target reaches this.
        rotation_deg: VC when the target turns in the image by more than this from the first frame ...
        view_angle_deg: ... or the camera-to-target ray swings by more than this off its first direction.
        camera_speed_px: CM when the ground moves more than this between frames (mean over a 3x3 grid) ...
        camera_jerk_px: ... or that motion changes by more than this from one frame to the next.
        similar_distance: SOB counts frames with a look-alike centre within this many target box diagonals,
        similar_share: ... and needs at least this share of the visible frames.
        blur_px: MB counts frames whose target blur kernel is at least this long ...
        blur_share: ... and needs at least this share of the visible frames.
    """

    scale_range: tuple[float, float] = (0.5, 2.0)
    aspect_range: tuple[float, float] = (0.5, 2.0)
    low_res_area: float = 400.0
    fast_motion_px: float = 20.0
    full_occlusion: float = 0.95
    partial_occlusion: float = 0.10
    out_of_view: float = 0.10
    clutter: float = 0.45
    illumination_ratio: float = 1.5
    rotation_deg: float = 90.0
    view_angle_deg: float = 20.0
    camera_speed_px: float = 20.0
    camera_jerk_px: float = 15.0
    similar_distance: float = 3.0
    similar_share: float = 0.10
    blur_px: float = 5.0
    blur_share: float = 0.10

    def to_dict(self) -> dict:
        return asdict(self)


def attribute_values(geo: Geometry, thr: AttributeThresholds) -> dict[str, float]:
    """The measured quantity behind each flag (recorded in meta.json beside the flags)."""
    boxes = geo.boxes
    valid = np.isfinite(boxes).all(axis=1)
    n_vis = max(int(valid.sum()), 1)
    first = int(np.argmax(valid)) if valid.any() else 0
    # Size and shape from the unclipped footprint: a box cut by the frame edge is OV, not SV, ARC or LR.
    full = geo.full_boxes
    area = full[:, 2] * full[:, 3]
    aspect = full[:, 2] / full[:, 3]
    centre = boxes[:, :2] + boxes[:, 2:] / 2
    motion = np.linalg.norm(np.diff(centre, axis=0), axis=1)[valid[1:] & valid[:-1]]
    occluded = geo.occluded[np.isfinite(geo.occluded)]
    partial = occluded[occluded < thr.full_occlusion]
    light = geo.illumination[valid]

    def ext(values: np.ndarray, fn, empty: float = 0.0) -> float:
        values = values[np.isfinite(values)]
        return float(fn(values)) if values.size else empty

    return {
        "scale_ratio_min": ext(area / area[first], np.min, 1.0),
        "scale_ratio_max": ext(area / area[first], np.max, 1.0),
        "aspect_ratio_min": ext(aspect / aspect[first], np.min, 1.0),
        "aspect_ratio_max": ext(aspect / aspect[first], np.max, 1.0),
        "area_min": ext(area, np.min, math.inf),
        "motion_max": ext(motion, np.max),
        "occluded_max": ext(occluded, np.max),
        "partial_occluded_max": ext(partial, np.max),
        "outside_max": float(1.0 - np.min(geo.in_frame)) if len(geo.in_frame) else 0.0,
        "clutter_median": ext(geo.clutter, np.median),
        "illumination_ratio": float(light.max() / max(light.min(), 1e-6)) if light.size else 1.0,
        "rotation_max_deg": ext(np.degrees(np.abs(geo.rotation - geo.rotation[first]))[valid], np.max),
        "view_angle_change_deg": ext(np.degrees(np.abs(geo.view_angle - geo.view_angle[first]))[valid], np.max),
        "camera_speed_max": ext(geo.camera_speed, np.max),
        "camera_jerk_max": ext(geo.camera_jerk, np.max),
        "blur_target_max": ext(geo.blur_target[valid], np.max),
        "similar_share": float((geo.distractor_distance[valid] <= thr.similar_distance).sum() / n_vis),
        "blur_share": float((geo.blur_target[valid] >= thr.blur_px).sum() / n_vis),
    }


def compute_attributes(
    geo: Geometry, thr: AttributeThresholds | None = None
) -> tuple[dict[str, bool], dict[str, float]]:
    """The 13 flags (UAV123's 12 in UAV123's order, then MB) and the measured values behind them."""
    thr = thr or AttributeThresholds()
    v = attribute_values(geo, thr)
    flags = {
        "SV": v["scale_ratio_min"] < thr.scale_range[0] or v["scale_ratio_max"] > thr.scale_range[1],
        "ARC": v["aspect_ratio_min"] < thr.aspect_range[0] or v["aspect_ratio_max"] > thr.aspect_range[1],
        "LR": v["area_min"] < thr.low_res_area,
        "FM": v["motion_max"] > thr.fast_motion_px,
        "FOC": v["occluded_max"] >= thr.full_occlusion,
        "POC": v["partial_occluded_max"] >= thr.partial_occlusion,
        "OV": v["outside_max"] >= thr.out_of_view,
        "BC": v["clutter_median"] >= thr.clutter,
        "IV": v["illumination_ratio"] >= thr.illumination_ratio,
        "VC": v["rotation_max_deg"] > thr.rotation_deg or v["view_angle_change_deg"] > thr.view_angle_deg,
        "CM": v["camera_speed_max"] > thr.camera_speed_px or v["camera_jerk_max"] > thr.camera_jerk_px,
        "SOB": v["similar_share"] >= thr.similar_share,
        "MB": v["blur_share"] >= thr.blur_share,
    }
    return {k: bool(flags[k]) for k in ATTRIBUTES}, {k: round(float(x), 4) for k, x in v.items()}

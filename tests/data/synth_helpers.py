"""Hand-built scene plans for the synthetic-benchmark tests: every part real, every parameter known."""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math

import numpy as np

from bdtrack.data.synth.camera import CameraTrack, Intrinsics, ground_footprint
from bdtrack.data.synth.ground import build_ground
from bdtrack.data.synth.scene import Lighting, ScenePlan
from bdtrack.data.synth.sources import PACKAGE_SOURCES, load_source
from bdtrack.data.synth.targets import Actor, GroundPath, cut_out, tree_sprite

SIZE = (160, 120)


def source(name: str):
    return next(s for s in PACKAGE_SOURCES if s.name == name)


def coffee_sprite(size: tuple[float, float] = (30.0, 14.0), shape: str = "rect", feather: float = 1.5):
    image = load_source(source("skimage:coffee"))
    return cut_out(image, (200, 150, 180, 90), size, shape, feather, "skimage:coffee")


def plan(
    frames: int = 8,
    size: tuple[int, int] = SIZE,
    centres: np.ndarray | None = None,
    headings: np.ndarray | None = None,
    camera: CameraTrack | None = None,
    sprite=None,
    target_scale: float = 1.0,
    occluders: list[Actor] | None = None,
    distractors: list[Actor] | None = None,
    exposure: float = 0.0,
    lighting: Lighting | None = None,
) -> ScenePlan:
    """A plan over a grass field: by default a hovering nadir camera at scale 1 (one image px per world
    unit) looking at the origin, and a still coffee cut-out there."""
    intr = Intrinsics.from_fov(size[0], size[1], 60.0)
    camera = camera or CameraTrack.static(frames, (0.0, 0.0), intr.focal)
    centres = np.zeros((frames, 2)) if centres is None else np.asarray(centres, np.float64)
    headings = np.zeros(frames) if headings is None else np.asarray(headings, np.float64)
    corners = np.concatenate([ground_footprint(h, intr) for h in camera.homographies(intr)])
    extent = (*(corners.min(axis=0) - 16), *(corners.max(axis=0) + 16))
    ground = build_ground(np.random.default_rng(0), (source("skimage:grass"),), extent, [], [], 1.0)
    target = Actor(sprite or coffee_sprite(), GroundPath(centres, headings), target_scale, "target")
    return ScenePlan(
        name="synth_test_case",
        intrinsics=intr,
        camera=camera,
        ground=ground,
        target=target,
        distractors=distractors or [],
        occluders=occluders or [],
        lighting=lighting,
        exposure=np.full(frames, float(exposure)),
        noise_sigma=0.0,
        jpeg_quality=95,
    )


def tree(frames: int, centre: tuple[float, float], radius: float) -> Actor:
    foliage = load_source(source("skimage:grass"))
    px = 40.0
    return Actor(
        tree_sprite(np.random.default_rng(1), foliage, px), GroundPath.still(frames, centre), radius / px, "occluder"
    )


def line(frames: int, start: tuple[float, float], step: tuple[float, float]) -> np.ndarray:
    return np.asarray(start, np.float64) + np.arange(frames)[:, None] * np.asarray(step, np.float64)


def tilted_camera(frames: int, intr_focal: float, yaw_deg: float = 30.0, tilt_deg: float = 15.0) -> CameraTrack:
    return CameraTrack.static(frames, (0.0, 0.0), intr_focal, math.radians(yaw_deg), math.radians(tilt_deg))


# ---------------------------------------------------------------- hashes of generator output


def _feed(h, obj) -> None:
    """Every field, array (dtype, shape and bytes), key and value of ``obj``, in order."""
    if dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            h.update(f.name.encode())
            _feed(h, getattr(obj, f.name))
    elif isinstance(obj, np.ndarray):
        h.update(str((obj.dtype, obj.shape)).encode())
        h.update(np.ascontiguousarray(obj).tobytes())
    elif isinstance(obj, dict):
        for k, v in obj.items():
            h.update(repr(k).encode())
            _feed(h, v)
    elif isinstance(obj, (list, tuple)):
        h.update(b"[%d" % len(obj))
        for v in obj:
            _feed(h, v)
    elif isinstance(obj, bytes):
        h.update(obj)
    else:
        h.update(repr(obj).encode())


def digest(obj) -> str:
    h = hashlib.sha256()
    _feed(h, obj)
    return h.hexdigest()[:16]


def numpy_family() -> str:
    """The vector instructions NumPy dispatches to here: ``avx512`` (AVX-512F with the Skylake-X set),
    ``avx2`` (AVX2 with FMA) or ``other``. Its transcendental functions (sin, cos, exp) differ in the last
    bits between those paths, so the generator's floats, and the hashes of plans, geometry and some JPEG
    frames, differ."""
    from numpy._core._multiarray_umath import __cpu_features__ as features

    if features.get("AVX512F") and features.get("AVX512_SKX"):
        return "avx512"
    if features.get("AVX2") and features.get("FMA3"):
        return "avx2"
    return "other"


# OpenBLAS's kernel names by the vector width of their double-precision GEMM (SapphireRapids and Cooperlake
# use SkylakeX's). Haswell was seen on the EPYC 26/2; the AVX2-only EPYC 25/1's name was not recorded (its
# OpenBLAS takes Haswell's or Zen's kernels, both AVX2).
_BLAS_FAMILIES = {
    "SkylakeX": "avx512",
    "Cooperlake": "avx512",
    "SapphireRapids": "avx512",
    "Haswell": "avx2",
    "Zen": "avx2",
}


@functools.cache
def blas_core() -> str:
    """The kernel NumPy's OpenBLAS picked for this CPU (threadpoolctl's ``architecture``), or why it is
    unknown. OpenBLAS chooses by CPU model, not by the instruction set alone: on the AMD EPYC of family 26
    (AVX-512 present) it runs its Haswell (AVX2) kernel, and the generator's geometry, which goes through
    ``@``, hashes differently from the Xeon's."""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return "unknown (threadpoolctl is not installed)"
    cores = [i.get("architecture") for i in threadpool_info() if i.get("internal_api") == "openblas"]
    if not cores:
        return "unknown (NumPy's BLAS is not OpenBLAS)"
    return str(cores[0])


def simd_family() -> tuple[str, str]:
    """The (NumPy, OpenBLAS) vector families the generator's hashes depend on here (``other`` where a
    family is not known). Recorded: (avx512, avx512) on the Xeon with AMX (sessions 6-10), (avx2, avx2) on
    the AVX2-only AMD EPYC 25/1, (avx512, avx2) on the AMD EPYC 26/2 with AVX-512."""
    return numpy_family(), _BLAS_FAMILIES.get(blas_core(), "other")


def recorded(tables: dict):
    """This CPU family's table of recorded hashes; the test is skipped, saying why, where none was recorded."""
    import pytest

    family = simd_family()
    if family not in tables:
        pytest.skip(
            f"no generator hashes recorded for this CPU's (NumPy SIMD, OpenBLAS kernel) families {family} "
            f"(OpenBLAS kernel: {blas_core()}); recorded: {sorted(tables)}"
        )
    return tables[family]

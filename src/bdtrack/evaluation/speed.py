"""Tracker speed: the benchmark behind ``bdtrack bench`` (every backend × precision × exit policy on one
clip) and the ``track()`` step time of ``bdtrack profile`` (:func:`track_step_ms`; the network's own cost
by depth is :mod:`bdtrack.models.profile`).

For each configuration a :class:`~bdtrack.tracking.Tracker` runs a synthetic clip (a textured target
moving over a textured background, 1280×720 by default); per frame we time ``track()`` end to end and,
inside it, the engine's ``run()`` (the network, with whatever conversion the engine does). The
difference is the work around the network (crop, channel order, window, map-back). OpenCV's KCF and
CSRT, and this package's two trackers without tracking training (the correlation baseline and the online
filter), run the same clip in the same process. The machine's matmul peak (PyTorch and OpenVINO, fp32 and
bf16) is measured in the same run, so that each row can say what share of it the network reaches.

A runtime with no bf16 on this CPU has its bf16 rows and peak skipped, with the reason (``bf16="auto"``
asks each: PyTorch's oneDNN check, OpenVINO's CPU capabilities): PyTorch would emulate bf16 (one 2048³ bf16
matmul took 59 s on a 2-core AVX2 EPYC, against 0.10 s in fp32) and OpenVINO would compile it as f32, the
same as its fp32 rows.

Timings on a shared machine move between runs; compare rows of one run, not numbers across runs.
"""

from __future__ import annotations

import logging
import os
import platform
import re
import statistics
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
import torch

from bdtrack.config import ExitPolicy, TrackConfig, parse_exit_policy, track_config
from bdtrack.data.crops import warp_crop
from bdtrack.models.bdtrack import BDTrackNet
from bdtrack.models.profile import exit_depths, macs_at_depth
from bdtrack.tracking.backend import BackendChoice
from bdtrack.tracking.engine import Engine, EngineOutput, TorchEngine
from bdtrack.tracking.engines_export import build_export_engine
from bdtrack.tracking.frames import to_rgb
from bdtrack.tracking.tracker import Tracker
from bdtrack.utils.env import TORCH_NO_BF16, torch_cpu_bf16

log = logging.getLogger(__name__)


# ---------------------------------------------------------------------- the clip
class MovingTargetClip:
    """A deterministic synthetic clip: a textured rectangle gliding over a smooth textured background.

    Frames are drawn on demand (a full-HD clip of a few hundred frames would not fit in memory);
    ``frame(i)`` always gives the same BGR image.

    Args:
        frames: Number of frames.
        size: (height, width).
        target: (width, height) of the target in pixels.
        seed: Random seed of the textures.
    """

    def __init__(
        self, frames: int = 300, size: tuple[int, int] = (720, 1280), target: tuple[int, int] = (64, 48), seed: int = 0
    ) -> None:
        self.frames = frames
        self.size = size
        self.target_size = target
        rng = np.random.default_rng(seed)
        h, w = size
        coarse = rng.integers(0, 256, (max(h // 24, 2), max(w // 24, 2), 3), dtype=np.uint8)
        bg = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
        self.background = cv2.add(bg, rng.integers(0, 40, (h, w, 3), dtype=np.uint8))
        tw, th = target
        patch = np.zeros((th, tw, 3), np.uint8)
        cv2.rectangle(patch, (0, 0), (tw - 1, th - 1), (40, 200, 240), -1)
        cv2.circle(patch, (tw // 2, th // 2), min(tw, th) // 3, (200, 30, 60), -1)
        cv2.line(patch, (0, th - 1), (tw - 1, 0), (20, 20, 20), max(1, th // 10))
        self.patch = patch

    def __len__(self) -> int:
        return self.frames

    def box(self, i: int) -> tuple[float, float, float, float]:
        """Ground-truth (x, y, w, h) of frame ``i`` (used only to start the trackers)."""
        h, w = self.size
        tw, th = self.target_size
        cx = 0.5 * w + 0.3 * w * np.sin(2 * np.pi * i / 240)
        cy = 0.5 * h + 0.25 * h * np.sin(2 * np.pi * i / 170 + 1.0)
        return float(round(cx - tw / 2)), float(round(cy - th / 2)), float(tw), float(th)

    def frame(self, i: int) -> np.ndarray:
        img = self.background.copy()
        x, y, tw, th = (int(v) for v in self.box(i))
        img[y : y + th, x : x + tw] = self.patch
        return img

    def __iter__(self) -> Iterator[np.ndarray]:
        for i in range(self.frames):
            yield self.frame(i)


def spread_exit_gates(net: BDTrackNet, clip: MovingTargetClip, centre: float = -1.0, spread: float = 2.0) -> BDTrackNet:
    """Rescales each exit gate of a (random) network so that exits vary from frame to frame.

    An untrained gate gives e ≈ 0.5 on every frame, so the rule always exits after the same number of
    gates. Here each gate's logit is shifted and scaled to mean ``centre`` and standard deviation
    ``spread`` over the frames of ``clip`` (tracked at full depth), so the cumulative score crosses
    1 − ε after a varying number of gates. Only for speed and parity checks of random networks: it
    changes the gates' weights in place.
    """
    if net.exit_gates is None:
        return net
    logits: dict[str, list[float]] = {b: [] for b in net.exit_gates}
    hooks = [
        g.fc.register_forward_hook(lambda m, i, o, b=b: logits[b].append(float(o.reshape(-1)[0])))
        for b, g in net.exit_gates.items()
    ]
    try:
        device = str(next(net.parameters()).device)
        tracker = Tracker.from_net(net, TrackConfig(exit_policy="full"), device=device, backend="torch")  # hooks
        tracker.initialize(clip.frame(0), clip.box(0))
        for i in range(1, len(clip)):
            tracker.track(clip.frame(i))
    finally:
        for h in hooks:
            h.remove()
    with torch.no_grad():
        for b, gate in net.exit_gates.items():
            m, s = float(np.mean(logits[b])), float(np.std(logits[b])) + 1e-6
            scale = spread / s
            gate.fc.weight.mul_(scale)
            gate.fc.bias.copy_(gate.fc.bias * scale - m * scale + centre)
    return net.eval()


# ---------------------------------------------------------------------- one track() step
def track_step_ms(net: BDTrackNet, runs: int = 30, warmup: int = 5, policy: str = "full") -> float:
    """Median ms of one ``Tracker.track()`` step on a 1280×720 frame (crop, network, window, map-back)."""
    device = next(net.parameters()).device
    tracker = Tracker.from_net(net, TrackConfig(exit_policy=policy), device=str(device))
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 255, (720, 1280, 3), dtype=np.uint8)
    tracker.initialize(frame, (600, 320, 60, 50))
    times = []
    for i in range(warmup + runs):
        t0 = time.perf_counter()
        tracker.track(frame)
        if i >= warmup:
            times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


# ---------------------------------------------------------------------- the machine
def physical_cores(cpuinfo: str) -> int:
    """Physical cores in a ``/proc/cpuinfo`` text: distinct (physical id, core id) pairs over its processors
    (core ids repeat on every socket); 0 when it names none."""
    cores = set()
    for block in cpuinfo.split("\n\n"):
        core = re.search(r"^core id\s*:\s*(\d+)$", block, re.M)
        if core:
            socket = re.search(r"^physical id\s*:\s*(\d+)$", block, re.M)
            cores.add((socket.group(1) if socket else "0", core.group(1)))
    return len(cores)


def hardware_info() -> dict[str, Any]:
    """CPU model, core count and matrix-unit flags (from /proc/cpuinfo and ``os``), plus versions."""
    from bdtrack.utils.env import environment_info

    info: dict[str, Any] = {"machine": platform.machine(), "cpu_count": os.cpu_count()}
    try:
        with open("/proc/cpuinfo") as f:
            text = f.read()
    except OSError:
        text = ""
    model = re.search(r"^model name\s*:\s*(.+)$", text, re.M)
    flags = re.search(r"^flags\s*:\s*(.+)$", text, re.M)
    flag_set = set(flags.group(1).split()) if flags else set()
    info["cpu_model"] = model.group(1).strip() if model else platform.processor()
    family = re.search(r"^cpu family\s*:\s*(\d+)$", text, re.M)
    number = re.search(r"^model\s*:\s*(\d+)$", text, re.M)
    if family and number:
        info["cpu_family_model"] = f"{family.group(1)}/{number.group(1)}"
    info["cores"] = physical_cores(text) or os.cpu_count()
    info["amx_bf16"] = "amx_bf16" in flag_set
    info["int8_dot"] = bool({"avx512_vnni", "avx_vnni", "amx_int8"} & flag_set)
    info["avx512_bf16"] = "avx512_bf16" in flag_set
    info["hypervisor"] = "hypervisor" in flag_set
    info.update(environment_info())
    for pkg in ("onnxruntime", "openvino"):
        try:
            info[pkg] = __import__(pkg).__version__
        except ImportError:
            info[pkg] = None
    info["bf16"] = bf16_support("auto")
    return info


def bf16_support(mode: str = "auto") -> dict[str, bool]:
    """Which runtimes time bf16: ``auto`` asks each (PyTorch's oneDNN check, OpenVINO's CPU capabilities)."""
    if mode not in ("auto", "yes", "no"):
        raise ValueError(f"bf16 {mode!r} is not one of auto, yes, no")
    if mode != "auto":
        return {"torch": mode == "yes", "openvino": mode == "yes"}
    from bdtrack.export import MissingDependencyError
    from bdtrack.export.openvino import cpu_bf16

    try:
        openvino = cpu_bf16()
    except MissingDependencyError:
        openvino = False
    return {"torch": torch_cpu_bf16(), "openvino": openvino}


def matmul_peak(
    threads: int,
    n: int = 2048,
    repeats: int = 12,
    bf16: tuple[str, ...] = ("torch", "openvino"),
    int8: bool = False,
) -> dict[str, float]:
    """Best-of-``repeats`` TFLOP/s of an n×n×n matmul: PyTorch and OpenVINO in fp32, in bf16 for ``bf16``,
    and with ``int8`` OpenVINO's int8 matmul (``openvino_int8``, tera-operations per second: both sides
    quantised by FakeQuantize, u8 activations by s8 weights, which the CPU plugin runs as an int8
    FullyConnected; the peak of the int8 rows' linear layers)."""
    out: dict[str, float] = {}
    prev = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        for name, dtype in (("torch_fp32", torch.float32), ("torch_bf16", torch.bfloat16)):
            if dtype == torch.bfloat16 and "torch" not in bf16:
                continue
            a = torch.randn(n, n, dtype=dtype)
            b = torch.randn(n, n, dtype=dtype)

            def product(a: torch.Tensor = a, b: torch.Tensor = b) -> torch.Tensor:
                return a @ b

            out[name] = 2 * n**3 / _best_time(product, repeats) / 1e12
    finally:
        torch.set_num_threads(prev)
    try:
        import openvino as ov
        import openvino.opset13 as ops

        from bdtrack.export.openvino import compile_config
    except ImportError:
        return out
    a = ops.parameter([n, n], np.float32)
    b = ops.constant(np.random.default_rng(0).standard_normal((n, n)).astype(np.float32))
    model = ov.Model([ops.matmul(a, b, False, False)], [a])
    x = np.random.default_rng(1).standard_normal((n, n)).astype(np.float32)
    core = ov.Core()
    for name, prec in (("openvino_fp32", "fp32"), ("openvino_bf16", "bf16")):
        if prec == "bf16" and "openvino" not in bf16:
            continue
        req = core.compile_model(model, "CPU", compile_config(prec, threads)).create_infer_request()
        req.set_input_tensor(ov.Tensor(x))
        out[name] = 2 * n**3 / _best_time(req.infer, repeats) / 1e12
    if int8:
        req = core.compile_model(_int8_matmul(ov, ops, b, n), "CPU", compile_config("fp32", threads))
        req = req.create_infer_request()
        req.set_input_tensor(ov.Tensor(np.abs(x)))
        out["openvino_int8"] = 2 * n**3 / _best_time(req.infer, repeats) / 1e12
    return out


def _int8_matmul(ov, ops, weights, n: int):
    """x (n, n) → FakeQuantize (u8, [0, 4]) @ FakeQuantize (s8, [-4, 4]) of ``weights``."""

    def fake_quantize(x, lo: float, hi: float, levels: int):
        lo_c, hi_c = (ops.constant(np.array(v, dtype=np.float32)) for v in (lo, hi))
        return ops.fake_quantize(x, lo_c, hi_c, lo_c, hi_c, levels)

    a = ops.parameter([n, n], np.float32)
    product = ops.matmul(fake_quantize(a, 0.0, 4.0, 256), fake_quantize(weights, -4.0, 4.0, 255), False, False)
    return ov.Model([product], [a])


def _time(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _best_time(fn: Callable[[], object], repeats: int, budget_s: float = 2.0) -> float:
    """The fastest of ``repeats`` timed calls after a warm-up call; fewer once ``budget_s`` is spent.

    Only slow products reach the budget: emulated bf16 takes about a minute per 2048³ call on AVX2.
    """
    spent = _time(fn)
    best = float("inf")
    for _ in range(repeats):
        t = _time(fn)
        best, spent = min(best, t), spent + t
        if spent > budget_s:
            break
    return best


# ---------------------------------------------------------------------- timing trackers
class TimedEngine:
    """Wraps an engine and records how long each ``run()`` takes (seconds)."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self.times: list[float] = []
        # The wrapped engine's policy, so that the tracker's config is checked against it.
        self.exit_policy: ExitPolicy | None = getattr(engine, "exit_policy", None)

    def set_template(self, template: np.ndarray) -> None:
        self.engine.set_template(template)

    def run(self, search: np.ndarray) -> EngineOutput:
        t0 = time.perf_counter()
        out = self.engine.run(search)
        self.times.append(time.perf_counter() - t0)
        return out

    def run_batch(self, searches: np.ndarray) -> list[EngineOutput]:
        t0 = time.perf_counter()
        out = self.engine.run_batch(searches)
        self.times.append(time.perf_counter() - t0)
        return out


@dataclass
class Row:
    """One configuration's timings (ms per frame over the timed frames) and exit depths."""

    name: str
    backend: str
    precision: str
    policy: str
    net_ms: list[float] = field(default_factory=list)
    track_ms: list[float] = field(default_factory=list)
    exit_layers: list[int] = field(default_factory=list)
    boxes: list[tuple[float, float, float, float]] = field(default_factory=list)
    searched: list[bool] = field(default_factory=list)  # per timed frame: re-detection ran
    extra: dict[str, Any] = field(default_factory=dict)
    error: str | None = None

    def summary(self) -> dict[str, Any]:
        s: dict[str, Any] = {
            "name": self.name,
            "backend": self.backend,
            "precision": self.precision,
            "policy": self.policy,
            "error": self.error,
            **self.extra,
        }
        if self.error:
            return s
        s["track_ms"] = _stats(self.track_ms)
        s["fps"] = 1000.0 / s["track_ms"]["median"]
        if self.net_ms:
            s["net_ms"] = _stats(self.net_ms)
            around = [t - n for t, n in zip(self.track_ms, self.net_ms, strict=True)]
            s["around_ms"] = _stats(around)
            s["around_share"] = statistics.median(around) / s["net_ms"]["median"]
        if self.exit_layers:
            s["exit_mean"] = float(np.mean(self.exit_layers))
            s["exit_hist"] = {str(k): v for k, v in sorted(Counter(self.exit_layers).items())}
        return s


def _stats(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms)
    return {
        "median": float(np.median(a)),
        "p10": float(np.percentile(a, 10)),
        "p90": float(np.percentile(a, 90)),
        "mean": float(a.mean()),
        "n": int(a.size),
    }


def time_tracker(tracker: Tracker, timed: TimedEngine, clip: MovingTargetClip, warmup: int, row: Row) -> Row:
    """Runs ``clip`` (its first frame starts the track); records frames after ``warmup``."""
    tracker.initialize(clip.frame(0), clip.box(0))
    for i in range(1, len(clip)):
        frame = clip.frame(i)
        lost = tracker.state == "lost" and tracker.config.redetect  # this frame runs re-detection
        t0 = time.perf_counter()
        res = tracker.track(frame)
        dt = time.perf_counter() - t0
        if i > warmup:
            row.track_ms.append(dt * 1e3)
            row.net_ms.append(timed.times[-1] * 1e3)
            row.exit_layers.append(res.exit_layer)
            row.boxes.append(res.box)
            row.searched.append(lost)
    row.extra["redetect_share"] = sum(row.searched) / max(len(row.track_ms), 1)
    return row


def time_whole_frame_search(tracker: Tracker, clip: MovingTargetClip, runs: int = 5) -> dict[str, Any]:
    """Median ms of one whole-frame search of a clip frame as re-detection runs it (its windows,
    :meth:`Tracker.whole_frame_windows`: the tiles, or the appearance proposals found in the frame, cropped,
    then one batch through the engine), with the track started on the clip's first box; the window count
    and what the windows are (``tiles`` or ``proposals``)."""
    tracker.initialize(clip.frame(0), clip.box(0))
    frame = clip.frame(1)
    image = to_rgb(frame, tracker.config.color, "frame")
    times = []
    for _ in range(runs + 1):  # the first one warms up the batch shape
        t0 = time.perf_counter()
        tiles = tracker.whole_frame_windows(image)
        tracker.engine.run_batch(np.stack([warp_crop(image, w) for w in tiles]))
        times.append((time.perf_counter() - t0) * 1e3)
    kind = "tiles" if tracker.proposals is None else "proposals"
    ms = statistics.median(times[1:])
    return {"whole_frame_search_ms": ms, "whole_frame_tiles": len(tiles), "whole_frame_kind": kind}


def time_cnn_stem(net: BDTrackNet, frames: int, warmup: int) -> Row:
    """The CNN patch embedding alone on one search crop per frame (PyTorch fp32; the template's runs once
    per track): what the stem adds to every frame, as its own row."""
    row = Row(f"torch fp32 CNN stem only ({net.cfg.stem}, one search crop)", "torch", "fp32", "-")
    x = torch.zeros(1, 3, net.cfg.search_size, net.cfg.search_size)
    with torch.inference_mode():
        for i in range(frames + warmup):
            t0 = time.perf_counter()
            net.backbone.patch_embed(x)
            if i >= warmup:
                row.track_ms.append((time.perf_counter() - t0) * 1e3)
    return row


def _time_updates(row: Row, update: Callable[[np.ndarray], object], clip: MovingTargetClip, warmup: int) -> Row:
    """Times ``update(frame)`` (which returns the box) on every frame after the first; fills ``row``."""
    for i in range(1, len(clip)):
        frame = clip.frame(i)
        t0 = time.perf_counter()
        box = update(frame)
        dt = time.perf_counter() - t0
        if i > warmup:
            row.track_ms.append(dt * 1e3)
            row.boxes.append(tuple(float(v) for v in box))
    return row


def time_opencv(kind: str, clip: MovingTargetClip, warmup: int) -> Row:
    """OpenCV's KCF or CSRT on the clip: ``update()`` time per frame."""
    factory = {"KCF": cv2.TrackerKCF.create, "CSRT": cv2.TrackerCSRT.create}[kind]
    tracker = factory()
    x, y, w, h = clip.box(0)
    tracker.init(clip.frame(0), (int(x), int(y), int(w), int(h)))
    return _time_updates(Row(kind, "opencv", "-", "-"), lambda frame: tracker.update(frame)[1], clip, warmup)


def time_feature_peer(
    kind: str, clip: MovingTargetClip, warmup: int, threads: int, overrides: tuple[str, ...] = ()
) -> Row:
    """A tracker of this package without tracking training (``correlation`` or ``dcf``, on the ImageNet
    EfficientNet-Lite0 features) on the clip: ``track()`` time per frame; ``threads`` are OpenVINO's when
    the filter computes its features there. The filter takes those of the bench's ``key=value`` overrides
    whose key is one of its options (``redetect=false`` turns off both trackers' re-detection)."""
    from bdtrack.evaluation.runner import TrackerSpec, build_tracker

    own: tuple[str, ...] = ()
    if kind == "dcf":
        from bdtrack.tracking.dcf import dcf_defaults

        own = tuple(o for o in overrides if o.partition("=")[0] in dcf_defaults())
    tracker = build_tracker(TrackerSpec(kind, "", track_overrides=own, device="cpu", threads=threads))
    runtime = getattr(tracker, "runtime", "torch")
    # Not a backend row: a "torch" label would make it the reference of the agreement column.
    row = Row(f"{kind} (no tracking training, features in {runtime})", "peer", "-", "-")
    tracker.initialize(clip.frame(0), clip.box(0))
    states: list[str] = []

    def update(frame: np.ndarray) -> tuple[float, ...]:
        result = tracker.track(frame)
        states.append(result.state)
        return result.box

    _time_updates(row, update, clip, warmup)
    if hasattr(tracker, "frame_candidates"):  # the filter's re-detection: one whole-frame search
        row.searched = [s == "lost" for s in states[warmup:]]
        row.extra["redetect_share"] = sum(row.searched) / max(len(row.track_ms), 1)
        image = to_rgb(clip.frame(1), "bgr", "frame")
        times = []
        for _ in range(6):  # the first one warms up the frame's shape
            t0 = time.perf_counter()
            found = tracker.frame_candidates(image)
            times.append((time.perf_counter() - t0) * 1e3)
        row.extra.update(
            whole_frame_search_ms=statistics.median(times[1:]),
            whole_frame_tiles=len(found),
            whole_frame_kind="candidates",
        )
    return row


def box_iou(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    """IoU of two (x, y, w, h) boxes."""
    ax2, ay2, bx2, by2 = a[0] + a[2], a[1] + a[3], b[0] + b[2], b[1] + b[3]
    iw = max(0.0, min(ax2, bx2) - max(a[0], b[0]))
    ih = max(0.0, min(ay2, by2) - max(a[1], b[1]))
    inter = iw * ih
    union = a[2] * a[3] + b[2] * b[3] - inter
    return inter / union if union > 0 else 0.0


# ---------------------------------------------------------------------- the whole run
NO_BF16 = {
    "torch": f"skipped: {TORCH_NO_BF16}; --bf16 yes times it anyway",
    "openvino": "skipped: OpenVINO compiles bf16 as f32 on this CPU (no BF16 among its CPU capabilities), the same "
    "as its fp32 rows; --bf16 yes times it anyway",
}


@dataclass
class BenchConfig:
    frames: int = 300
    warmup: int = 30
    size: tuple[int, int] = (720, 1280)
    threads: int = 0
    backends: tuple[str, ...] = ("torch", "onnxruntime", "openvino")
    precisions: tuple[str, ...] = ("fp32", "bf16")
    policies: tuple[ExitPolicy | str, ...] = (ExitPolicy("dynamic"), ExitPolicy("full"))
    sweep: bool = True
    opencv: tuple[str, ...] = ("KCF", "CSRT")
    # This package's trackers without tracking training (:func:`time_feature_peer`).
    feature_peers: tuple[str, ...] = ("correlation", "dcf")
    export_dir: str | None = None
    peak_size: int = 2048
    peak_repeats: int = 12
    # Whether to time bf16 (rows and peaks): auto asks each runtime (bf16_support), yes always, no never.
    bf16: str = "auto"
    # TrackConfig ``key=value`` overrides of the timed trackers, on top of the weights' own defaults.
    track_overrides: tuple[str, ...] = ()


def _engine(net: BDTrackNet, backend: str, precision: str, policy: ExitPolicy, threads: int, export_dir: str | None):
    if backend == "torch":
        return TorchEngine(net, "cpu", policy, precision)
    engine = build_export_engine(net, backend, precision, policy, export_dir, threads=threads)
    engine.prepare()  # no compile inside the timed frames
    return engine


def run_bench(net: BDTrackNet, cfg: BenchConfig, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Times every configuration on one clip and returns plain data (see :func:`format_table`)."""
    threads = cfg.threads or os.cpu_count() or 1
    torch.set_num_threads(threads)
    net = net.eval()
    say = progress or (lambda msg: None)
    clip = MovingTargetClip(cfg.frames + cfg.warmup + 1, cfg.size)
    bf16 = bf16_support(cfg.bf16)
    say("matmul peak")
    bf16_peaks = tuple(k for k, ok in bf16.items() if ok and k in cfg.backends and "bf16" in cfg.precisions)
    int8_peak = "int8" in cfg.precisions and any(b in cfg.backends for b in ("openvino", "onnxruntime"))
    peak = matmul_peak(threads, cfg.peak_size, cfg.peak_repeats, bf16_peaks, int8_peak)
    macs = {k: macs_at_depth(net, k)[0] for k in exit_depths(net)}
    if net.cfg.depth not in macs:
        macs[net.cfg.depth] = macs_at_depth(net, net.cfg.depth)[0]

    policies = [parse_exit_policy(pol, source="bench policies") for pol in cfg.policies]
    plan = [(b, p, pol) for b in cfg.backends for p in cfg.precisions for pol in policies]
    if cfg.sweep and net.exit_gates is not None and "openvino" in cfg.backends:
        prec = "bf16" if bf16["openvino"] and "bf16" in cfg.precisions else "fp32"
        plan += [("openvino", prec, ExitPolicy("fixed", k)) for k in exit_depths(net) if k != net.cfg.depth]
    sizes = (net.cfg.template_size, net.cfg.search_size)
    rows: list[Row] = []
    for backend, precision, policy in plan:
        name = f"{backend} {precision} {policy}"
        row = Row(name, backend, precision, str(policy))
        if backend == "onnxruntime" and precision == "bf16":
            row.error = "no bf16 kernels in the ONNX Runtime CPU provider"
            rows.append(row)
            continue
        if precision == "int8" and backend == "torch":
            row.error = "int8 runs in the openvino and onnxruntime backends (bdtrack.export.quantize)"
            rows.append(row)
            continue
        if precision == "bf16" and not bf16[backend]:
            row.error = NO_BF16[backend]
            rows.append(row)
            continue
        say(name)
        try:
            engine = _engine(net, backend, precision, policy, threads, cfg.export_dir)
        except (ImportError, RuntimeError, ValueError) as err:
            row.error = str(err)
            rows.append(row)
            continue
        timed = TimedEngine(engine)
        # The tracker a user of these weights gets, with the bench's track overrides on top.
        config = track_config(net.track_defaults, cfg.track_overrides, exit_policy=policy)
        # Its backend and threads: where the re-detection proposals' features run (Tracker.from_net's choice).
        choice = BackendChoice(backend, backend, "asked for", precision)
        tracker = Tracker(timed, config, *sizes, backend=choice, threads=threads)
        time_tracker(tracker, timed, clip, cfg.warmup, row)
        if policy == policies[0]:
            searcher = Tracker(engine, config, *sizes, backend=choice, threads=threads)
            row.extra.update(time_whole_frame_search(searcher, clip))
        compiled = getattr(getattr(engine, "runtime", None), "effective_precision", None)
        if compiled and compiled != precision:  # OpenVINO with --bf16 yes where it has no bf16
            row.extra["compiled_as"] = compiled
        if hasattr(engine, "stats"):
            st = engine.stats
            row.extra["requests_per_frame"] = st["requests"] / max(st["frames"], 1)
            if policy.kind == "dynamic":
                row.extra["speculation_hit"] = st["hits"] / max(st["frames"], 1)
        # ONNX Runtime's rows are held to OpenVINO's peak: the fastest matmul of that precision measured here.
        peak_key = f"{'openvino' if backend != 'torch' else 'torch'}_{precision}"
        # Of one-pass frames only: a re-detection frame runs the network on many tiles.
        one_pass = [(ms, k) for ms, k, s in zip(row.net_ms, row.exit_layers, row.searched, strict=True) if not s]
        if one_pass and peak.get(peak_key):
            flop = 2 * float(np.mean([macs[k] for _, k in one_pass]))
            net_s = statistics.median([ms for ms, _ in one_pass]) * 1e-3
            row.extra["peak_share"] = flop / net_s / (peak[peak_key] * 1e12)
        rows.append(row)
    if net.cfg.stem != "patch":
        say("CNN stem")
        rows.append(time_cnn_stem(net, cfg.frames, cfg.warmup))
    for kind in cfg.opencv:
        say(kind)
        rows.append(time_opencv(kind, clip, cfg.warmup))
    for kind in cfg.feature_peers:
        say(kind)
        rows.append(time_feature_peer(kind, clip, cfg.warmup, threads, tuple(cfg.track_overrides)))

    # Agreement with PyTorch fp32 under the same policy, frame by frame along each tracker's own path.
    ref = {r.policy: r for r in rows if r.backend == "torch" and r.precision == "fp32" and not r.error and r.boxes}
    for r in rows:
        base = ref.get(r.policy)
        if base is None or r is base or r.error or not r.boxes:
            continue
        r.extra["iou_vs_torch_fp32"] = float(np.mean([box_iou(a, b) for a, b in zip(r.boxes, base.boxes, strict=True)]))
        r.extra["same_exit_vs_torch_fp32"] = float(np.mean(np.equal(r.exit_layers, base.exit_layers)))
    return {
        "hardware": hardware_info(),
        "threads": threads,
        "clip": {"frames": cfg.frames, "warmup": cfg.warmup, "size": list(cfg.size), "target": list(clip.target_size)},
        "model": net.cfg.name,
        "gmacs_by_depth": {str(k): v / 1e9 for k, v in sorted(macs.items())},
        "matmul_peak_tflops": peak,
        "matmul_peak_size": cfg.peak_size,
        "bf16_timed": bf16,
        "track_overrides": list(cfg.track_overrides),
        "rows": [r.summary() for r in rows],
    }


def format_table(result: dict[str, Any]) -> str:
    """The bench result as a Markdown table with the hardware and peak lines above it."""
    hw = result["hardware"]
    peak = result["matmul_peak_tflops"]
    lines = [
        f"hardware: {hw['cpu_model']} (family/model {hw.get('cpu_family_model', '?')}), {hw['cores']} cores, "
        f"{hw['cpu_count']} logical CPUs, "
        f"AMX-bf16 {'yes' if hw['amx_bf16'] else 'no'}, int8 dot products (VNNI/AMX-int8) "
        f"{'yes' if hw.get('int8_dot') else 'no'}{' (virtual machine)' if hw.get('hypervisor') else ''}; "
        f"bf16 in PyTorch {'yes' if hw['bf16']['torch'] else 'no'}, in OpenVINO "
        f"{'yes' if hw['bf16']['openvino'] else 'no'}; "
        f"threads {result['threads']}; torch {hw['torch']}, onnxruntime {hw.get('onnxruntime')}, "
        f"openvino {hw.get('openvino')}, opencv {hw['opencv']}",
        f"matmul peak ({result['matmul_peak_size']}³ matmul, best of several), TFLOP/s: "
        + ", ".join(f"{k} {v:.2f}" for k, v in peak.items()),
        f"model {result['model']}, GMACs by depth: "
        + ", ".join(f"{k}: {v:.2f}" for k, v in result["gmacs_by_depth"].items()),
        f"clip: {result['clip']['size'][1]}x{result['clip']['size'][0]}, {result['clip']['frames']} timed frames "
        f"after {result['clip']['warmup']} warm-up; ms are median (p10-p90)",
        "",
        "| configuration | network ms | track() ms | FPS | around net | exit mean | exits | peak share "
        "| IoU / same exit vs torch fp32 |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        if r.get("error"):
            lines.append(f"| {r['name']} | n/a: {r['error']} | | | | | | | |")
            continue

        def ms(s: dict[str, float]) -> str:
            return f"{s['median']:.2f} ({s['p10']:.2f}-{s['p90']:.2f})"

        net = ms(r["net_ms"]) if "net_ms" in r else "-"
        around = f"{r['around_ms']['median']:.2f} ms ({100 * r['around_share']:.1f}%)" if "around_ms" in r else "-"
        exit_mean = f"{r['exit_mean']:.2f}" if "exit_mean" in r else "-"
        hist = " ".join(f"{k}:{v}" for k, v in r.get("exit_hist", {}).items()) or "-"
        if "speculation_hit" in r:
            hist += f" (guess hit {100 * r['speculation_hit']:.0f}%)"
        share = f"{100 * r['peak_share']:.0f}%" if "peak_share" in r else "-"
        agree = (
            f"{r['iou_vs_torch_fp32']:.3f} / {100 * r['same_exit_vs_torch_fp32']:.0f}%"
            if "iou_vs_torch_fp32" in r
            else "-"
        )
        name = f"{r['name']} (compiled as {r['compiled_as']})" if "compiled_as" in r else r["name"]
        if r.get("redetect_share"):
            name += f" (re-detection on {100 * r['redetect_share']:.0f}% of frames)"
        lines.append(
            f"| {name} | {net} | {ms(r['track_ms'])} | {r['fps']:.1f} | {around} | {exit_mean} | "
            f"{hist} | {share} | {agree} |"
        )
    searches = [r for r in result["rows"] if "whole_frame_search_ms" in r]
    if searches:
        lines.append("")
        lines.append(
            "one whole-frame search of re-detection (its tiles or proposals' crops, one batch): "
            + "; ".join(
                f"{r['name'] if r['backend'] == 'peer' else r['backend'] + ' ' + r['precision']} "
                f"{r['whole_frame_search_ms']:.1f} ms "
                f"({r['whole_frame_tiles']} {r.get('whole_frame_kind', 'tiles')})"
                for r in searches
            )
        )
    if result.get("track_overrides"):
        lines.append(f"track overrides: {' '.join(result['track_overrides'])}")
    return "\n".join(lines)

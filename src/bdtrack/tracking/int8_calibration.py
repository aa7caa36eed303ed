"""Calibration crops for the int8 graphs of :mod:`bdtrack.export.quantize`, cut as the tracker cuts them.

The crops come from :mod:`bdtrack.data.crops`: the template around the first box of each sequence,
search crops around the previous frame's box. The default calibration set is generated: sequences of the
synthetic *train* split (:func:`bdtrack.data.synth.generate_sequence`), so no data is needed;
:func:`calibration_crops` takes any sequences (a training split of the registry, a ``folder`` tree of your
own frames).
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Iterable, Iterator

import numpy as np

from bdtrack.config import TrackConfig
from bdtrack.data.crops import crop_window, warp_crop
from bdtrack.export.quantize import CalibrationCrops, DeferredCrops
from bdtrack.tracking.frames import to_rgb

log = logging.getLogger(__name__)

# Synthetic train sequences of the default calibration set, and frames taken from each.
DEFAULT_SEQUENCES, DEFAULT_FRAMES = 8, 8
DEFAULT_CALIBRATION = f"synth train seed 0, {DEFAULT_SEQUENCES} sequences x {DEFAULT_FRAMES} frames"


def calibration_crops(
    sequences: Iterable[tuple[str, list[np.ndarray], np.ndarray]],
    template_size: int,
    search_size: int,
    frames_per_sequence: int = DEFAULT_FRAMES,
    config: TrackConfig | None = None,
    source: str = "",
) -> CalibrationCrops:
    """Template and search crops from annotated sequences, cut as the tracker cuts them.

    Args:
        sequences: (name, BGR frames, (N, 4) boxes with NaN where absent) per sequence.
        template_size: The network's template side.
        search_size: The network's search side.
        frames_per_sequence: Search crops per sequence, spread evenly over its visible frames.
        config: Crop factors and mode (default :class:`~bdtrack.config.TrackConfig`).
        source: Name of the set, for the key.
    """
    config = config or TrackConfig()
    templates, searches = [], []
    for name, frames, boxes in sequences:
        boxes = np.asarray(boxes, np.float64)
        ok = np.isfinite(boxes).all(axis=1) & (boxes[:, 2] > 0) & (boxes[:, 3] > 0)
        visible = np.flatnonzero(ok)
        if len(visible) < 2:
            log.warning("calibration: sequence %s has fewer than two visible boxes; skipped", name)
            continue
        first = int(visible[0])
        win = crop_window(boxes[first], config.template_factor, template_size, config.crop_mode)
        templates.append(warp_crop(to_rgb(frames[first], config.color, name), win).copy())
        pairs = [(int(p), int(i)) for p, i in itertools.pairwise(visible)]
        picks = np.linspace(0, len(pairs) - 1, min(frames_per_sequence, len(pairs))).round().astype(int)
        crops = []
        for p, i in (pairs[k] for k in picks):
            win = crop_window(boxes[p], config.search_factor, search_size, config.crop_mode)
            crops.append(warp_crop(to_rgb(frames[i], config.color, name), win).copy())
        searches.append(tuple(crops))
    if not templates:
        raise ValueError(f"calibration set {source!r} has no sequence with two visible boxes")
    return CalibrationCrops(tuple(templates), tuple(searches), source)


def synthetic_calibration(
    template_size: int,
    search_size: int,
    sequences: int = DEFAULT_SEQUENCES,
    frames_per_sequence: int = DEFAULT_FRAMES,
    seed: int = 0,
) -> CalibrationCrops:
    """Calibration crops from ``sequences`` generated sequences of the synthetic train split."""
    from bdtrack.data.synth import generate_sequence

    frames = 2 * frames_per_sequence + 1

    def generated() -> Iterator[tuple[str, list[np.ndarray], np.ndarray]]:
        for i in range(sequences):
            clip = generate_sequence(seed, "train", i, (640, 360), frames)
            yield f"synth-train-{i}", list(clip.frames), clip.boxes

    source = f"synth train seed {seed}, {sequences} sequences x {frames_per_sequence} frames"  # DEFAULT_CALIBRATION
    return calibration_crops(generated(), template_size, search_size, frames_per_sequence, source=source)


def default_calibration(template_size: int, search_size: int) -> DeferredCrops:
    """The default set (:func:`synthetic_calibration`), generated only if the int8 graphs are missing."""
    return DeferredCrops(DEFAULT_CALIBRATION, lambda: synthetic_calibration(template_size, search_size))

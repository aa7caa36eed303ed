"""A paired bootstrap over sequences: how sure is a mean per-sequence difference between two trackers?

Both trackers' numbers are taken on the same sequences; the sequences are resampled with replacement
(one draw for both), and the 2.5 and 97.5 percentiles of the resampled mean differences give a 95 %
interval. On a benchmark of 30 sequences a few points of mean AUC are often inside such an interval.
"""

from __future__ import annotations

import numpy as np


def paired_bootstrap(a: np.ndarray, b: np.ndarray, resamples: int = 10000, seed: int = 0) -> dict[str, float]:
    """Mean of a − b over paired entries with a 95 % percentile interval over resampled entries.

    Returns:
        ``diff`` (mean of a − b), ``lo`` and ``hi`` (the interval), ``wins`` (entries where a > b) and ``sd``
        (the spread of a − b, ddof 0).
    """
    diff = np.asarray(a, np.float64) - np.asarray(b, np.float64)
    if diff.ndim != 1 or len(diff) < 2:
        raise ValueError(f"a paired bootstrap needs at least 2 paired values; got shape {diff.shape}")
    if resamples < 100:
        raise ValueError(f"resamples {resamples}: use at least 100")
    rng = np.random.default_rng(seed)
    means = diff[rng.integers(0, len(diff), (resamples, len(diff)))].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    wins = int((diff > 0).sum())
    return {"diff": float(diff.mean()), "lo": float(lo), "hi": float(hi), "wins": wins, "sd": float(diff.std())}

"""How sure is "tracker A beats tracker B"? A paired bootstrap over sequences of ``bdtrack analyze``'s scores.

Reads the ``scores.json`` that ``bdtrack analyze`` writes, takes each sequence's AUC and P@20 for the two
trackers, and resamples the sequences (with replacement, the same draw for both trackers) to give the
mean difference A - B in points with a 95 % interval, the number of sequences A wins, and the spread of
the per-sequence differences. On a benchmark of 30 sequences a few points of mean AUC are often inside
the interval: then the table's ranking is not a measured difference.

The resampling is :func:`bdtrack.evaluation.bootstrap.paired_bootstrap` (``bdtrack analyze`` uses it to
compare a dynamic exit policy with the fixed-depth curve).

Usage: ``python benchmarks/paired_bootstrap.py ANALYSIS/scores.json TRACKER_A TRACKER_B [--dataset uav123]
[--resamples 10000]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from bdtrack.evaluation.bootstrap import paired_bootstrap

METRICS = (("auc", "AUC"), ("precision_20", "P@20"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scores", type=Path, help="scores.json written by bdtrack analyze")
    ap.add_argument("a", help="tracker A (a name in scores.json)")
    ap.add_argument("b", help="tracker B")
    ap.add_argument("--dataset", default="uav123")
    ap.add_argument("--resamples", type=int, default=10000)
    args = ap.parse_args()
    if args.resamples < 100:
        raise SystemExit(f"--resamples {args.resamples}: use at least 100")
    scores = json.loads(args.scores.read_text())
    per_seq = {}
    for name in (args.a, args.b):
        if name not in scores:
            raise SystemExit(f"{args.scores}: no tracker {name!r}; it has {', '.join(sorted(scores))}")
        if args.dataset not in scores[name]:
            raise SystemExit(f"{args.scores}: {name} has no {args.dataset!r} scores; it has {', '.join(scores[name])}")
        per_seq[name] = scores[name][args.dataset]["sequences"]
    names = sorted(set(per_seq[args.a]) & set(per_seq[args.b]))
    if len(names) < 2:
        raise SystemExit(f"{args.a} and {args.b} share {len(names)} scored sequences; at least 2 are needed")
    counts = f"{args.a} has {len(per_seq[args.a])}, {args.b} {len(per_seq[args.b])}"
    print(f"{args.a} - {args.b} on the {len(names)} {args.dataset} sequences both have ({counts})")
    print(f"{args.resamples} paired resamples; per-sequence sd with ddof 0")
    for key, label in METRICS:
        a = np.array([per_seq[args.a][n][key] for n in names]) * 100
        b = np.array([per_seq[args.b][n][key] for n in names]) * 100
        for name, values in ((args.a, a), (args.b, b)):
            if not np.isfinite(values).all():
                bad = names[int(np.flatnonzero(~np.isfinite(values))[0])]
                raise SystemExit(f"{args.scores}: {name} has no finite {key} for sequence {bad}")
        r = paired_bootstrap(a, b, args.resamples)
        print(
            f"{label:5s} {a.mean():5.1f} vs {b.mean():5.1f}: {r['diff']:+5.1f} points, 95 % interval "
            f"[{r['lo']:+.1f}, {r['hi']:+.1f}]; A ahead on {r['wins']}/{len(names)} sequences; "
            f"per-sequence sd {r['sd']:.1f}"
        )


if __name__ == "__main__":
    main()

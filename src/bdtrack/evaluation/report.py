"""Scores result folders against a benchmark and turns the scores into the paper's tables.

Where results are looked for, for each ``RESULTS_DIR`` R and dataset D (first match wins):

1. ``R/D/<seq>.txt``: R is one tracker's folder (tracker name = R's name);
2. ``R/<tracker>/D/<seq>.txt`` or ``R/<tracker>/<param>/D/<seq>.txt``: R holds several trackers (the
   second form is the pytracking/AVTrack ``<tracker>/<param>/<dataset>`` layout; the name is then
   ``<tracker>/<param>``);
3. ``R/<seq>.txt``: a flat folder of one tracker on one dataset (only with a single dataset; the name
   is R's, or R's parent's when R is named after the dataset).

Files may be comma- or tab-separated, floats or integers; ``uav_<seq>.txt`` names are found too.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import bdtrack.evaluation.results as rf
from bdtrack.data.sequence import Sequence, valid_boxes
from bdtrack.evaluation.metrics import (
    Convention,
    SequenceScore,
    Summary,
    get_convention,
    score_sequence,
    summarize,
    summarize_attributes,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ResultSet:
    """One tracker's result folder for one dataset."""

    tracker: str
    dataset: str
    folder: Path


def _has_results(folder: Path) -> bool:
    return folder.is_dir() and any(p.suffix == ".txt" for p in folder.iterdir())


def discover(results_dirs: list[Path], datasets: list[str]) -> list[ResultSet]:
    """Result sets for every (tracker, dataset) found under ``results_dirs`` (see the module docstring)."""
    found: list[ResultSet] = []
    for root in (Path(r) for r in results_dirs):
        if not root.is_dir():
            raise FileNotFoundError(f"results folder {str(root)!r} does not exist")
        for dataset in datasets:
            if _has_results(root / dataset):
                found.append(ResultSet(root.resolve().name, dataset, root / dataset))
                continue
            nested = sorted(p for p in root.glob(f"*/{dataset}") if _has_results(p))
            nested += sorted(p for p in root.glob(f"*/*/{dataset}") if _has_results(p))
            if nested:
                found.extend(ResultSet("/".join(p.relative_to(root).parts[:-1]), dataset, p) for p in nested)
                continue
            if len(datasets) == 1 and _has_results(root):
                name = root.resolve().name
                if name == dataset:
                    name = root.resolve().parent.name
                found.append(ResultSet(name, dataset, root))
    names = [(r.tracker, r.dataset) for r in found]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"results of {dupes[0][0]!r} on {dupes[0][1]!r} found twice; rename one results folder")
    return found


@dataclass
class Speed:
    """Timing of one tracker on one dataset, from ``<seq>_time.txt``.

    Attributes:
        frames / seconds: Totals over the timed sequences.
        fps: frames / seconds (our definition).
        fps_mean_inv: The BDTrack group's number: per sequence mean of 1/t over frames with t > 0, then the
            mean over sequences (AVTrack/TATrack ``extract_results``, got10k).
        sequences: How many sequences had a time file.
    """

    frames: int = 0
    seconds: float = 0.0
    fps: float = math.nan
    fps_mean_inv: float = math.nan
    sequences: int = 0


@dataclass
class Exits:
    """Executed Transformer blocks per tracked frame (init frames excluded).

    Attributes:
        frames: Tracked frames with an exit record.
        mean: Mean blocks per frame.
        histogram: Frames per block count.
        head_calls: Mean head calls per frame (1 without ``<seq>_heads.txt`` files).
        per_sequence: Mean blocks per frame of each sequence.
    """

    frames: int
    mean: float
    histogram: dict[int, int]
    head_calls: float = 1.0
    per_sequence: dict[str, float] = field(default_factory=dict)


@dataclass
class TrackerScore:
    tracker: str
    dataset: str
    convention: str
    summary: Summary
    attributes: dict[str, Summary]
    sequences: list[SequenceScore]
    speed: Speed
    exits: Exits | None = None
    fallbacks: int | None = None
    missing: list[str] = field(default_factory=list)
    run: rf.RunRecord | None = None
    gmacs: float | None = None


def _absent(seq: Sequence) -> np.ndarray | None:
    """Frames the dataset flags absent although their box is a box (LaSOT, GOT-10k)."""
    if seq.visible is None:
        return None
    flags = valid_boxes(seq.boxes) & ~np.asarray(seq.visible, bool)
    return flags if flags.any() else None


def scoreable(sequences: list[Sequence]) -> list[Sequence]:
    """Sequences whose ground truth goes beyond frame 1 (GOT-10k test and VisDrone test-challenge do not)."""
    return [s for s in sequences if len(s.boxes) < 2 or not np.isnan(s.boxes[1:]).all()]


def score_results(
    result: ResultSet,
    sequences: list[Sequence],
    convention: str | Convention = "bdtrack",
    allow_missing: bool = False,
) -> TrackerScore:
    """Scores one result set against the benchmark's sequences.

    Raises:
        FileNotFoundError: a sequence has no result and ``allow_missing`` is False.
    """
    conv = get_convention(convention)
    rf.check_names((s.name for s in sequences), result.folder)  # two sequences must not score one file
    usable = scoreable(sequences)
    if not usable:
        raise ValueError(
            f"{result.dataset}: no sequence has ground truth beyond frame 1; these results can only "
            "be scored by the benchmark's server"
        )
    scores: list[SequenceScore] = []
    missing: list[str] = []
    speed = Speed()
    inv_means: list[float] = []
    exits: dict[str, np.ndarray] = {}
    heads: list[np.ndarray] = []
    fallbacks: list[float] = []
    for seq in usable:
        path = rf.find_result(result.folder, seq.name)
        if path is None:
            missing.append(seq.name)
            continue
        scores.append(score_sequence(rf.read_result(path), seq.boxes, conv, _absent(seq), seq.name))
        times = rf.read_companion(path, "time")
        if times is not None and len(times):
            speed.frames += len(times)
            speed.seconds += float(times.sum())
            speed.sequences += 1
            positive = times[times > 0]
            if len(positive):
                inv_means.append(float(np.mean(1.0 / positive)))
        e = rf.read_companion(path, "exit")
        if e is not None and len(e) > 1:
            exits[seq.name] = e[1:]
            h = rf.read_companion(path, "heads")
            if h is not None and len(h) != len(e):
                raise ValueError(
                    f"{result.tracker} on {result.dataset}: {seq.name} has {len(e)} exit lines and "
                    f"{len(h)} head-call lines in {result.folder}; one of the two files is cut short"
                )
            heads.append(np.ones(len(e) - 1) if h is None else h[1:])
        f = rf.read_companion(path, "fallback")
        if f is not None:
            fallbacks.append(float(f.sum()))
    if missing and not allow_missing:
        raise FileNotFoundError(
            f"{result.tracker} on {result.dataset}: {len(missing)} of {len(usable)} sequences have no result in "
            f"{result.folder} (first: {', '.join(missing[:5])}); pass --allow-missing to score the others"
        )
    if not scores:
        raise FileNotFoundError(f"{result.tracker} on {result.dataset}: no result files in {result.folder}")
    if missing:
        log.warning(
            "%s on %s: scoring %d sequences, %d missing", result.tracker, result.dataset, len(scores), len(missing)
        )
    if speed.seconds > 0:
        speed.fps = speed.frames / speed.seconds
    if inv_means:
        speed.fps_mean_inv = float(np.mean(inv_means))
    exit_stats = None
    if exits:
        pooled = np.concatenate(list(exits.values())).astype(int)
        values, counts = np.unique(pooled, return_counts=True)
        exit_stats = Exits(
            len(pooled),
            float(pooled.mean()),
            {int(v): int(c) for v, c in zip(values, counts, strict=True)},
            float(np.concatenate(heads).mean()),
            {name: float(e.mean()) for name, e in exits.items()},
        )
    run = rf.read_run_record(result.folder)
    gmacs = None
    if run is not None and run.model_config is not None and exit_stats is not None:
        from bdtrack.evaluation.costs import mean_frame_macs

        gmacs = mean_frame_macs(run.model_config, run.exit_policy, exit_stats.histogram, exit_stats.head_calls) / 1e9
    elif run is not None and exit_stats is not None:
        log.info(
            "%s on %s: its run record has no model config (written by an older bdtrack eval), so no GMACs; "
            "rerun the same bdtrack eval command to rewrite the record (finished sequences are skipped)",
            result.tracker,
            result.dataset,
        )
    attributes = {s.name: s.attributes for s in usable if s.attributes}
    return TrackerScore(
        tracker=result.tracker,
        dataset=result.dataset,
        convention=conv.name,
        summary=summarize(scores, conv),
        attributes=summarize_attributes(scores, attributes, conv),
        sequences=scores,
        speed=speed,
        exits=exit_stats,
        fallbacks=int(sum(fallbacks)) if fallbacks else None,
        missing=missing,
        run=run,
        gmacs=gmacs,
    )


# ----------------------------------------------------------------------------------------------------
# Tables


def _pct(v: float | None) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{100 * v:.1f}"


def _num(v: float | None, digits: int = 1) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def _ranks(values: list[float | None]) -> list[int | None]:
    """1, 2, 3 for the three best distinct values (higher is better), None otherwise."""
    distinct = sorted({round(v, 6) for v in values if v is not None and math.isfinite(v)}, reverse=True)[:3]
    return [distinct.index(round(v, 6)) + 1 if v is not None and round(v, 6) in distinct else None for v in values]


def main_table(
    scores: list[TrackerScore], datasets: list[str], labels: dict[str, str] | None = None
) -> tuple[list[str], list[list[float | None]], list[str]]:
    """(trackers, rows of [prec, succ] per dataset (+ average), column labels)."""
    labels = labels or {}
    trackers = list(dict.fromkeys(s.tracker for s in scores))
    by = {(s.tracker, s.dataset): s for s in scores}
    columns = [labels.get(d, d) for d in datasets] + (["Avg."] if len(datasets) > 1 else [])
    rows = []
    for t in trackers:
        row: list[float | None] = []
        for d in datasets:
            s = by.get((t, d))
            row += [s.summary.precision_20, s.summary.auc] if s else [None, None]
        if len(datasets) > 1:
            precs, succs = row[0::2], row[1::2]
            complete = all(v is not None for v in row)
            row += [float(np.mean(precs)), float(np.mean(succs))] if complete else [None, None]
        rows.append(row)
    return trackers, rows, columns


def markdown_main(scores: list[TrackerScore], datasets: list[str], labels: dict[str, str] | None = None) -> str:
    trackers, rows, columns = main_table(scores, datasets, labels)
    head = "| Tracker | " + " | ".join(f"{c} Prec. | {c} Succ." for c in columns) + " |"
    sep = "|---|" + "---:|" * (2 * len(columns))
    ranks = [_ranks([r[j] for r in rows]) for j in range(2 * len(columns))]
    lines = [head, sep]
    for i, (t, row) in enumerate(zip(trackers, rows, strict=True)):
        cells = [f"**{_pct(v)}**" if ranks[j][i] == 1 else _pct(v) for j, v in enumerate(row)]
        lines.append(f"| {t} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _tex(text: str) -> str:
    return text.replace("\\", "\\textbackslash{}").replace("_", "\\_").replace("&", "\\&").replace("%", "\\%")


def latex_main(
    scores: list[TrackerScore], datasets: list[str], labels: dict[str, str] | None = None, convention: str = "bdtrack"
) -> str:
    """A booktabs table in the paper's layout; first/second/third place in red/blue/green as the paper."""
    trackers, rows, columns = main_table(scores, datasets, labels)
    colors = {1: "FE0000", 2: "3531FF", 3: "009901"}
    ranks = [_ranks([r[j] for r in rows]) for j in range(2 * len(columns))]
    lines = [
        f"% bdtrack analyze, convention {convention}; needs \\usepackage{{booktabs,xcolor}}",
        "\\begin{tabular}{l" + "cc" * len(columns) + "}",
        "\\toprule",
        " & " + " & ".join(f"\\multicolumn{{2}}{{c}}{{{_tex(c)}}}" for c in columns) + " \\\\",
        "Method & " + " & ".join("Prec. & Succ." for _ in columns) + " \\\\",
        "\\midrule",
    ]
    for i, (t, row) in enumerate(zip(trackers, rows, strict=True)):
        cells = []
        for j, v in enumerate(row):
            text = _pct(v).replace("–", "--")
            r = ranks[j][i]
            cells.append(f"{{\\color[HTML]{{{colors[r]}}} \\textbf{{{text}}}}}" if r else text)
        lines.append(f"{_tex(t)} & " + " & ".join(cells) + " \\\\")
    lines += ["\\bottomrule", "\\end{tabular}"]
    return "\n".join(lines)


def markdown_detail(scores: list[TrackerScore], dataset: str) -> str:
    """Per tracker on one dataset: AUC, OP50, OP75, Prec., Norm. Prec., both FPS numbers, blocks, network
    GMACs per frame (BDTrack results whose run record names the model), fallbacks."""
    lines = [
        "| Tracker | Seqs | AUC | OP50 | OP75 | Prec. | Norm. Prec. | FPS (frames/time) | FPS (mean 1/t) "
        "| Mean blocks | GMACs/frame | Fallbacks |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for s in (x for x in scores if x.dataset == dataset):
        m = s.summary
        lines.append(
            f"| {s.tracker} | {m.sequences}{'*' if s.missing else ''} | {_pct(m.auc)} | {_pct(m.op50)} | "
            f"{_pct(m.op75)} | {_pct(m.precision_20)} | {_pct(m.norm_precision)} | {_num(s.speed.fps)} | "
            f"{_num(s.speed.fps_mean_inv)} | {_num(s.exits.mean, 2) if s.exits else '–'} | {_num(s.gmacs, 3)} | "
            f"{s.fallbacks if s.fallbacks is not None else '–'} |"
        )
    return "\n".join(lines)


def markdown_attributes(scores: list[TrackerScore], dataset: str, metric: str = "auc") -> str:
    """Trackers × attributes on one dataset; ``metric`` is ``auc`` or ``precision_20``."""
    subset = [s for s in scores if s.dataset == dataset]
    names = list(dict.fromkeys(a for s in subset for a in s.attributes))
    if not names:
        return ""
    counts = {a: next(s.attributes[a].sequences for s in subset if a in s.attributes) for a in names}
    lines = ["| Tracker | " + " | ".join(f"{a} ({counts[a]})" for a in names) + " |", "|---|" + "---:|" * len(names)]
    for s in subset:
        cells = [_pct(getattr(s.attributes[a], metric)) if a in s.attributes else "–" for a in names]
        lines.append(f"| {s.tracker} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown_sequences(scores: list[TrackerScore], dataset: str) -> str:
    """Sequences × trackers on one dataset: each cell AUC / P@20 of that tracker on that sequence ("–" where
    it has no result), so that a mean can be traced to the targets behind it."""
    subset = [s for s in scores if s.dataset == dataset]
    per = [{q.name: q for q in s.sequences} for s in subset]
    names = sorted({name for p in per for name in p})
    if not names:
        return ""
    lines = [
        "| Sequence | " + " | ".join(f"{s.tracker} AUC / P@20" for s in subset) + " |",
        "|---|" + "---:|" * len(subset),
    ]
    for name in names:
        cells = [f"{_pct(p[name].auc)} / {_pct(p[name].precision_at_20)}" if name in p else "–" for p in per]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def speed_lines(scores: list[TrackerScore]) -> list[str]:
    out = []
    for s in scores:
        line = (
            f"{s.tracker} on {s.dataset}: {s.speed.frames} frames in {s.speed.seconds:.2f} s: "
            f"{_num(s.speed.fps)} FPS (total frames / total time), {_num(s.speed.fps_mean_inv)} FPS "
            "(mean of 1/t per frame, averaged over sequences)"
        )
        if s.exits:
            line += f"; mean executed blocks {s.exits.mean:.2f} over {s.exits.frames} tracked frames"
        if s.fallbacks is not None:
            line += f"; {s.fallbacks} frames kept the last box after an OpenCV failure"
        out.append(line)
    return out


def as_json(scores: list[TrackerScore]) -> dict:
    out: dict = {}
    for s in scores:
        entry = {
            "convention": s.convention,
            "overall": s.summary.as_dict(),
            "attributes": {a: m.as_dict(curves=False) for a, m in s.attributes.items()},
            "speed": vars(s.speed),
            "exits": vars(s.exits) if s.exits else None,
            "exit_policy": s.run.exit_policy if s.run else None,
            "gmacs_per_frame": s.gmacs,
            "fallbacks": s.fallbacks,
            "missing": s.missing,
            "sequences": {
                q.name: {
                    "auc": q.auc,
                    "precision_20": q.precision_at_20,
                    "frames": q.frames,
                    "invalid_frames": q.invalid_frames,
                    "repaired": q.repaired,
                    "length_fixed": q.length_fixed,
                }
                for q in s.sequences
            },
        }
        out.setdefault(s.tracker, {})[s.dataset] = entry
    return out

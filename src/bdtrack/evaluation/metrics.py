"""One-pass evaluation (OPE) metrics under the conventions of the field's toolkits.

Per frame: IoU with the continuous formula, centre location error (CLE) with centres at
``x + (w − 1)/2``, and the CLE normalised by the ground-truth size. Per sequence: the success curve
S(t) = fraction of frames with IoU > t for 21 thresholds ``linspace(0, 1, 21)`` (strict; AUC = the plain
mean, so a perfect tracker scores 20/21), the precision curve P(d) = fraction with CLE ≤ d for
d = 0..50 px (score at 20 px), and the normalised precision curve over 0..0.50 (score at 0.20).
Sequences are averaged with equal weight.

The toolkits disagree on the first frame, on which ground-truth rows are valid, on what an invalid row
counts as, and on degenerate predictions. A :class:`Convention` names each choice;
:data:`CONVENTIONS` holds the ones this package reproduces. ``bdtrack`` (the default) is the BDTrack
group's line (OSTrack → Aba-ViTrack/AVTrack ``extract_results`` with their UAV loaders' keys).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

log = logging.getLogger(__name__)

SUCCESS_THRESHOLDS = np.linspace(0.0, 1.0, 21)
PRECISION_THRESHOLDS = np.arange(0, 51, dtype=np.float64)
NORM_PRECISION_THRESHOLDS = np.arange(0, 51, dtype=np.float64) / 100.0
PRECISION_AT = 20  # index of 20 px in PRECISION_THRESHOLDS
NORM_PRECISION_AT = 20  # index of 0.20


@dataclass(frozen=True)
class Convention:
    """How a toolkit turns boxes into curves.

    Attributes:
        name: Key in :data:`CONVENTIONS`.
        description: One line naming the toolkit, printed with every report.
        first_frame_gt: Overwrite frame 1 of the prediction with the ground truth (it then counts as a hit).
        valid_rule: Which ground-truth rows are valid: ``wh`` (finite, w > 0 and h > 0), ``xywh`` (all four
            > 0, OTB-MATLAB), ``finite`` (no NaN, got10k), ``pysot`` (success: w, h > 0; precision: both GT
            centre coordinates > 0; normalised precision: both normalised centre coordinates > 0).
        invalid_success / invalid_precision / invalid_norm_precision: What an invalid frame counts as in
            each metric: ``miss``, ``hit`` or ``drop`` (removed from numerator and denominator).
        repair_predictions: Replace a prediction that is NaN or has w ≤ 0 or h ≤ 0 by the previous one
            (frames whose ground truth has no NaN; pytracking and OTB-MATLAB).
        length_mismatch: ``pad`` (truncate a longer prediction, pad a shorter one with zero boxes, as
            pytracking) or ``error``.
        iou_eps: Added to the IoU denominator (got10k's ``rect_iou`` adds machine epsilon).
        norm_denominator: Normalisation of the centre difference: ``wh`` (pytracking, pysot) or ``max1``
            (``max(1, gt_wh)``, got10k's GitHub toolkit).
        norm_precision_score: ``at20`` (the curve at 0.20, pysot/pytracking) or ``mean`` (mean over the 51
            points, got10k's LaSOT experiment).
    """

    name: str
    description: str
    first_frame_gt: bool = True
    valid_rule: str = "wh"
    invalid_success: str = "miss"
    invalid_precision: str = "miss"
    invalid_norm_precision: str = "hit"
    repair_predictions: bool = True
    length_mismatch: str = "pad"
    iou_eps: float = 0.0
    norm_denominator: str = "wh"
    norm_precision_score: str = "at20"

    def __post_init__(self) -> None:
        if self.valid_rule not in ("wh", "xywh", "finite", "pysot"):
            raise ValueError(f"convention {self.name}: valid_rule {self.valid_rule!r} is unknown")
        for key in ("invalid_success", "invalid_precision", "invalid_norm_precision"):
            if getattr(self, key) not in ("miss", "hit", "drop"):
                raise ValueError(f"convention {self.name}: {key}={getattr(self, key)!r} is not miss, hit or drop")
        if self.length_mismatch not in ("pad", "error"):
            raise ValueError(f"convention {self.name}: length_mismatch {self.length_mismatch!r} is unknown")


CONVENTIONS: dict[str, Convention] = {
    c.name: c
    for c in (
        Convention(
            "bdtrack",
            "BDTrack group's line: OSTrack/AVTrack extract_results with the UAV loaders' keys; frame 1 = GT; "
            "invalid GT (NaN, w<=0 or h<=0) stays in the denominator as a miss for success and precision "
            "(a hit for normalised precision); zero-size predictions take the previous box",
        ),
        Convention(
            "ostrack_uav",
            "OSTrack extract_results with the 'uav' key: as bdtrack, but invalid GT is a hit for precision",
            invalid_precision="hit",
        ),
        Convention(
            "pytracking_uav",
            "OTB-MATLAB / pytracking 'uav' key: frame 1 = GT; valid GT needs x, y, w, h all > 0; invalid GT "
            "is a miss for success and a hit for precision; degenerate predictions take the previous box",
            valid_rule="xywh",
            invalid_precision="hit",
        ),
        Convention(
            "pysot",
            "pysot toolkit (STVIR / vision4robotics): result file used as written (frame 1 too); success "
            "needs GT w, h > 0, precision needs GT centre > 0; invalid GT is a miss for success and a hit "
            "for precision; predictions used as-is",
            first_frame_gt=False,
            valid_rule="pysot",
            invalid_precision="hit",
            repair_predictions=False,
            length_mismatch="error",
        ),
        Convention(
            "got10k",
            "got10k toolkit ExperimentUAV123/OTB: frame 1 = GT; rows with NaN dropped from numerator and "
            "denominator; every other row scored as a box (IoU with eps); predictions used as-is",
            valid_rule="finite",
            invalid_success="drop",
            invalid_precision="drop",
            invalid_norm_precision="drop",
            repair_predictions=False,
            length_mismatch="error",
            iou_eps=float(np.finfo(float).eps),
            norm_denominator="max1",
            norm_precision_score="mean",
        ),
    )
}

DEFAULT_CONVENTION = "bdtrack"


def get_convention(name: str | Convention) -> Convention:
    if isinstance(name, Convention):
        return name
    if name not in CONVENTIONS:
        raise ValueError(f"convention {name!r} is not one of {', '.join(CONVENTIONS)}")
    return CONVENTIONS[name]


# ----------------------------------------------------------------------------------------------------
# Per frame


def _as_boxes(boxes: np.ndarray, what: str) -> np.ndarray:
    arr = np.asarray(boxes, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise ValueError(f"{what} has shape {arr.shape}; expected (N, 4) boxes x, y, w, h")
    return arr


def iou(pred: np.ndarray, gt: np.ndarray, eps: float = 0.0) -> np.ndarray:
    """Per-row IoU of (N, 4) ``x, y, w, h`` boxes, continuous convention, clipped to [0, 1].

    NaN in either box gives NaN; a zero union gives 0.
    """
    a = _as_boxes(pred, "prediction")
    b = _as_boxes(gt, "ground truth")
    iw = np.minimum(a[:, 0] + a[:, 2], b[:, 0] + b[:, 2]) - np.maximum(a[:, 0], b[:, 0])
    ih = np.minimum(a[:, 1] + a[:, 3], b[:, 1] + b[:, 3]) - np.maximum(a[:, 1], b[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        inter = np.maximum(iw, 0.0) * np.maximum(ih, 0.0)
        union = a[:, 2] * a[:, 3] + b[:, 2] * b[:, 3] - inter + eps
        out = np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)
    out = np.clip(out, 0.0, 1.0)
    out[~(np.isfinite(a).all(1) & np.isfinite(b).all(1))] = np.nan
    return out


def centers(boxes: np.ndarray) -> np.ndarray:
    """Box centres ``x + (w − 1)/2, y + (h − 1)/2`` (the OTB convention every toolkit shares)."""
    b = _as_boxes(boxes, "boxes")
    return b[:, :2] + 0.5 * (b[:, 2:] - 1.0)


def center_error(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Euclidean distance between box centres, in pixels."""
    return np.sqrt(((centers(pred) - centers(gt)) ** 2).sum(axis=1))


def normalized_center_error(pred: np.ndarray, gt: np.ndarray, denominator: str = "wh") -> np.ndarray:
    """Centre difference divided by the ground-truth size (``wh``, or ``max1`` = ``max(1, wh)``)."""
    g = _as_boxes(gt, "ground truth")
    size = g[:, 2:] if denominator == "wh" else np.maximum(g[:, 2:], 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        diff = (centers(pred) - centers(g)) / size
        return np.sqrt((diff**2).sum(axis=1))


# ----------------------------------------------------------------------------------------------------
# Per sequence


@dataclass
class SequenceScore:
    """One sequence's curves and per-frame values.

    Attributes:
        name: Sequence name.
        success / precision / norm_precision: The sequence's curves (21, 51 and 51 points); all zeros when
            no frame is left (every frame dropped).
        iou / center_error: Per-frame values after the convention's repairs; NaN on invalid frames.
        frames: Ground-truth frames.
        invalid_frames: Frames the convention treats as invalid.
        repaired: Predictions replaced by the previous one.
        length_fixed: Boxes padded or truncated to match the ground truth (0 when the lengths agree).
    """

    name: str
    success: np.ndarray
    precision: np.ndarray
    norm_precision: np.ndarray
    iou: np.ndarray
    center_error: np.ndarray
    frames: int
    invalid_frames: int
    repaired: int = 0
    length_fixed: int = 0

    @property
    def auc(self) -> float:
        return float(self.success.mean())

    @property
    def precision_at_20(self) -> float:
        return float(self.precision[PRECISION_AT])


def _valid_masks(gt: np.ndarray, rule: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    with np.errstate(invalid="ignore", divide="ignore"):
        if rule == "wh":
            v = np.isfinite(gt).all(1) & (gt[:, 2] > 0) & (gt[:, 3] > 0)
            return v, v, v
        if rule == "xywh":
            v = (gt > 0).all(1)
            return v, v, v
        if rule == "finite":
            v = ~np.isnan(gt).any(1)
            return v, v, v
        # pysot: each metric has its own mask (toolkit/utils/statistics.py).
        succ = (gt[:, 2] > 0) & (gt[:, 3] > 0)
        c = centers(gt)
        prec = (c > 0).all(1)
        norm = (c / (gt[:, 2:] + 1e-16) > 0).all(1)
        return succ, prec, norm


def _curve(values: np.ndarray, valid: np.ndarray, thresholds: np.ndarray, invalid: str, kind: str) -> np.ndarray:
    """Fraction of frames passing each threshold; ``kind`` is ``gt`` (value > t) or ``le`` (value ≤ t)."""
    v = values.astype(np.float64, copy=True)
    if invalid == "drop":
        v = v[valid]
    else:
        hit = np.inf if kind == "gt" else -np.inf
        v[~valid] = hit if invalid == "hit" else -hit
    if v.size == 0:
        return np.zeros(len(thresholds))
    with np.errstate(invalid="ignore"):
        passed = v[:, None] > thresholds[None, :] if kind == "gt" else v[:, None] <= thresholds[None, :]
    return passed.mean(axis=0)


def _repair(pred: np.ndarray, gt: np.ndarray) -> int:
    """Replaces degenerate predictions by the previous one, in place (pytracking / OTB-MATLAB)."""
    n = min(len(pred), len(gt))
    count = 0
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(pred).all(1) | (pred[:, 2] <= 0) | (pred[:, 3] <= 0)
    gt_nan = np.isnan(gt).any(1)
    for i in range(1, n):
        if bad[i] and not gt_nan[i]:
            pred[i] = pred[i - 1]
            count += 1
    return count


def score_sequence(
    pred: np.ndarray,
    gt: np.ndarray,
    convention: str | Convention = DEFAULT_CONVENTION,
    absent: np.ndarray | None = None,
    name: str = "",
) -> SequenceScore:
    """Scores one sequence.

    Args:
        pred: (N, 4) predicted boxes as written by the tracker (frame 1 = the init box).
        gt: (M, 4) ground truth; NaN rows allowed.
        convention: A name in :data:`CONVENTIONS` or a :class:`Convention`.
        absent: Optional (M,) flags of frames the dataset marks absent although their box is a box
            (LaSOT full occlusion / out of view, GOT-10k absence); they count as invalid.
        name: Sequence name for messages.
    """
    conv = get_convention(convention)
    pred = _as_boxes(pred, f"prediction of sequence {name!r}").copy()
    gt = _as_boxes(gt, f"ground truth of sequence {name!r}")
    m = len(gt)
    if m == 0:
        raise ValueError(f"sequence {name!r} has no ground-truth rows")
    repaired = _repair(pred, gt) if conv.repair_predictions else 0
    length_fixed = abs(len(pred) - m)
    if length_fixed:
        if conv.length_mismatch == "error":
            raise ValueError(
                f"result of sequence {name!r} has {len(pred)} boxes but the ground truth has {m} "
                f"(convention {conv.name} requires equal lengths)"
            )
        log.warning(
            "result of sequence %r has %d boxes, ground truth %d: %s",
            name,
            len(pred),
            m,
            "truncated" if len(pred) > m else "padded with zero boxes (misses)",
        )
        pred = pred[:m] if len(pred) > m else np.vstack([pred, np.zeros((m - len(pred), 4))])
    if conv.first_frame_gt:
        pred[0] = gt[0]
    v_succ, v_prec, v_norm = _valid_masks(gt, conv.valid_rule)
    if absent is not None:
        absent = np.asarray(absent, dtype=bool).reshape(-1)
        if absent.shape != (m,):
            raise ValueError(f"absent flags of sequence {name!r} have {absent.size} entries for {m} frames")
        v_succ, v_prec, v_norm = v_succ & ~absent, v_prec & ~absent, v_norm & ~absent
    ious = iou(pred, gt, conv.iou_eps)
    ces = center_error(pred, gt)
    nces = normalized_center_error(pred, gt, conv.norm_denominator)
    score = SequenceScore(
        name=name,
        success=_curve(ious, v_succ, SUCCESS_THRESHOLDS, conv.invalid_success, "gt"),
        precision=_curve(ces, v_prec, PRECISION_THRESHOLDS, conv.invalid_precision, "le"),
        norm_precision=_curve(nces, v_norm, NORM_PRECISION_THRESHOLDS, conv.invalid_norm_precision, "le"),
        iou=np.where(v_succ, ious, np.nan),
        center_error=np.where(v_prec, ces, np.nan),
        frames=m,
        invalid_frames=int((~(v_succ & v_prec)).sum()),
        repaired=repaired,
        length_fixed=length_fixed,
    )
    if conv.invalid_success == "drop" and not v_succ.any():
        log.warning(
            "sequence %r has no valid ground-truth frame under convention %s; its curves are zero", name, conv.name
        )
    return score


# ----------------------------------------------------------------------------------------------------
# Averages


@dataclass
class Summary:
    """Curves averaged over sequences with equal weight, and the numbers papers print.

    Attributes:
        convention: The convention's name.
        sequences: Number of sequences averaged.
        frames: Ground-truth frames in them.
        success / precision / norm_precision: Mean curves.
        auc: Success AUC (mean of the 21-point curve), 0..1.
        precision_20: Precision at 20 px.
        norm_precision: Normalised precision score (at 0.20, or the curve mean for ``got10k``).
        op50 / op75: Success at IoU 0.5 and 0.75.
        names: Sequence names averaged.
    """

    convention: str
    sequences: int
    frames: int
    success: np.ndarray
    precision: np.ndarray
    norm_precision_curve: np.ndarray
    auc: float
    precision_20: float
    norm_precision: float
    op50: float
    op75: float
    names: list[str] = field(default_factory=list)

    def as_dict(self, curves: bool = True) -> dict:
        out = {
            "convention": self.convention,
            "sequences": self.sequences,
            "frames": self.frames,
            "auc": self.auc,
            "precision_20": self.precision_20,
            "norm_precision": self.norm_precision,
            "op50": self.op50,
            "op75": self.op75,
        }
        if curves:
            out["success_curve"] = self.success.tolist()
            out["precision_curve"] = self.precision.tolist()
            out["norm_precision_curve"] = self.norm_precision_curve.tolist()
        return out


def summarize(scores: Iterable[SequenceScore], convention: str | Convention = DEFAULT_CONVENTION) -> Summary:
    """Equal-weight mean of per-sequence curves."""
    conv = get_convention(convention)
    scores = list(scores)
    if not scores:
        raise ValueError("no sequences to average")
    succ = np.mean([s.success for s in scores], axis=0)
    prec = np.mean([s.precision for s in scores], axis=0)
    norm = np.mean([s.norm_precision for s in scores], axis=0)
    norm_score = float(norm.mean()) if conv.norm_precision_score == "mean" else float(norm[NORM_PRECISION_AT])
    return Summary(
        convention=conv.name,
        sequences=len(scores),
        frames=int(sum(s.frames for s in scores)),
        success=succ,
        precision=prec,
        norm_precision_curve=norm,
        auc=float(succ.mean()),
        precision_20=float(prec[PRECISION_AT]),
        norm_precision=norm_score,
        op50=float(succ[10]),
        op75=float(succ[15]),
        names=[s.name for s in scores],
    )


def summarize_attributes(
    scores: Iterable[SequenceScore],
    attributes: Mapping[str, Mapping[str, bool]],
    convention: str | Convention = DEFAULT_CONVENTION,
) -> dict[str, Summary]:
    """Per attribute, the mean over the sequences flagged with it (attributes in first-seen order)."""
    scores = list(scores)
    names: list[str] = []
    for s in scores:
        for a in attributes.get(s.name, {}):
            if a not in names:
                names.append(a)
    out: dict[str, Summary] = {}
    for a in names:
        subset = [s for s in scores if attributes.get(s.name, {}).get(a)]
        if subset:
            out[a] = summarize(subset, convention)
    return out

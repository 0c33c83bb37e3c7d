"""Classifier metrics for the evaluator (numpy in, floats out).

Written here rather than taken from scikit-learn, which fpte would otherwise not need; they
follow scikit-learn's definitions (average precision: sum over thresholds of the recall step
times the precision there; ROC AUC: the Mann-Whitney statistic with tied scores counted half).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.stats import rankdata

from fpte.errors import ShapeError


def _check(scores: npt.ArrayLike, labels: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    y = np.asarray(labels).reshape(-1).astype(bool)
    if s.shape != y.shape:
        raise ShapeError(f"scores {s.shape} and labels {y.shape} differ in length")
    if not np.all(np.isfinite(s)):
        raise ShapeError("scores: hold NaN or infinite values")
    return s, y


def average_precision(scores: npt.ArrayLike, labels: npt.ArrayLike) -> float:
    """Area under the precision-recall curve (step-wise); NaN without positives."""
    s, y = _check(scores, labels)
    n_pos = int(y.sum())
    if n_pos == 0:
        return float("nan")
    order = np.argsort(-s, kind="mergesort")
    s, y = s[order], y[order]
    last = np.r_[np.flatnonzero(np.diff(s)), len(s) - 1]  # last index of each distinct score
    tp = np.cumsum(y)[last]
    precision = tp / (last + 1)
    recall_step = np.diff(np.r_[0, tp]) / n_pos
    return float(np.sum(recall_step * precision))


def roc_auc(scores: npt.ArrayLike, labels: npt.ArrayLike) -> float:
    """P(score of a random positive > that of a random negative), ties half; NaN if a class is empty."""
    s, y = _check(scores, labels)
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    r = rankdata(s)
    return float((r[y].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def classification_report(
    scores: npt.ArrayLike, labels: npt.ArrayLike, threshold: float = 0.5
) -> dict[str, float]:
    """Probabilities and labels -> ``{ap, auc, accuracy, precision, recall, brier, positive_rate, n}``."""
    s, y = _check(scores, labels)
    pred = s >= threshold
    tp = int((pred & y).sum())
    return {
        "ap": average_precision(s, y),
        "auc": roc_auc(s, y),
        "accuracy": float((pred == y).mean()) if len(y) else float("nan"),
        "precision": tp / int(pred.sum()) if pred.any() else float("nan"),
        "recall": tp / int(y.sum()) if y.any() else float("nan"),
        "brier": float(np.mean((s - y) ** 2)) if len(y) else float("nan"),
        "positive_rate": float(y.mean()) if len(y) else float("nan"),
        "n": float(len(y)),
    }

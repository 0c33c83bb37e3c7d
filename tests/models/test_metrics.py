"""Average precision and ROC AUC against their definitions, computed the slow way."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from fpte.errors import ShapeError
from fpte.models import average_precision, classification_report, roc_auc


def _ap_by_definition(s: np.ndarray, y: np.ndarray) -> float:
    """sum over distinct thresholds t (descending) of (R(t) - R(previous t)) * P(t)."""
    ap, prev_r = 0.0, 0.0
    for t in sorted(set(s.tolist()), reverse=True):
        sel = s >= t
        r = (sel & y).sum() / y.sum()
        ap += (r - prev_r) * (sel & y).sum() / sel.sum()
        prev_r = r
    return float(ap)


def _auc_by_pairs(s: np.ndarray, y: np.ndarray) -> float:
    pos, neg = s[y], s[~y]
    wins = sum(1.0 if a > b else 0.5 if a == b else 0.0 for a, b in itertools.product(pos, neg))
    return wins / (len(pos) * len(neg))


def test_known_ranking() -> None:
    s = np.array([0.9, 0.8, 0.7, 0.6])
    y = np.array([1, 0, 1, 0], bool)
    assert average_precision(s, y) == pytest.approx(0.5 * 1 + 0.5 * 2 / 3)
    assert roc_auc(s, y) == pytest.approx(0.75)
    assert average_precision(s, ~y) == pytest.approx(0.5 * 1 / 2 + 0.5 * 2 / 4)


@pytest.mark.parametrize("seed", range(5))
def test_random_with_ties_match_definitions(seed: int) -> None:
    rng = np.random.default_rng(seed)
    s = np.round(rng.random(60), 1)  # many ties
    y = rng.random(60) < 0.4
    assert average_precision(s, y) == pytest.approx(_ap_by_definition(s, y))
    assert roc_auc(s, y) == pytest.approx(_auc_by_pairs(s, y))


def test_edge_cases() -> None:
    assert np.isnan(average_precision([0.1, 0.2], [0, 0]))
    assert np.isnan(roc_auc([0.1, 0.2], [1, 1]))
    assert average_precision([0.3, 0.1], [1, 0]) == 1.0
    with pytest.raises(ShapeError):
        roc_auc([0.1, 0.2], [1])
    with pytest.raises(ShapeError):
        average_precision([0.1, np.nan], [1, 0])
    r = classification_report([0.9, 0.2, 0.6, 0.4], [1, 0, 0, 1])
    assert r["accuracy"] == 0.5 and r["precision"] == 0.5 and r["recall"] == 0.5
    assert r["brier"] == pytest.approx(np.mean([0.01, 0.04, 0.36, 0.36]))

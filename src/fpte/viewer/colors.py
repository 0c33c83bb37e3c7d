"""Colours of the viewer: evaluator scores on a red-yellow-green ramp, labels, plan outcomes."""

from __future__ import annotations

import numpy as np

UNKNOWN = (150, 150, 150)
POSITIVE = (40, 170, 60)
NEGATIVE = (210, 50, 40)
REACHED = (40, 170, 60)
STOPPED_SHORT = (240, 150, 20)
IN_COLLISION = (200, 30, 200)
TARGET_GHOST = (120, 170, 255)
STRATEGY = {"fpte": (230, 120, 30), "traditional": (60, 110, 220)}
OTHER_STRATEGY = (120, 120, 120)


def score_colors(scores: np.ndarray) -> np.ndarray:
    """[K] probabilities in [0, 1] (NaN: not scored) -> [K, 3] uint8 colours, red (0) to green (1)."""
    s = np.asarray(scores, dtype=float)
    x = np.clip(np.nan_to_num(s, nan=0.0), 0.0, 1.0)[:, None]
    red, yellow, green = np.array(NEGATIVE, float), np.array((240, 210, 40), float), np.array(POSITIVE, float)
    c = np.where(x < 0.5, red + (yellow - red) * (2 * x), yellow + (green - yellow) * (2 * x - 1))
    c[~np.isfinite(s)] = UNKNOWN
    return np.round(c).astype(np.uint8)


def label_colors(labels: np.ndarray) -> np.ndarray:
    """[K] bool -> [K, 3] uint8: green for a success, red for a failure."""
    lab = np.asarray(labels, dtype=bool)
    return np.where(lab[:, None], np.array(POSITIVE), np.array(NEGATIVE)).astype(np.uint8)


def strategy_color(name: str) -> tuple[int, int, int]:
    return STRATEGY.get(name, OTHER_STRATEGY)

"""Calibration of the evaluator: temperature scaling and the reliability of its probabilities.

An evaluator whose 0.9 means nine in ten is what an abstention threshold and the ranking among
trajectories need. `fit_temperature` divides the logit by the one scalar that minimises the
negative log-likelihood on held-out data (the validation split, never the test split);
`expected_calibration_error` and `reliability_bins` measure the result on any split.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import torch
from scipy.optimize import minimize_scalar

from fpte._figures import pyplot, save_figure
from fpte.errors import ConfigError, DataError
from fpte.models.evaluator import GraspEvaluator
from fpte.models.metrics import _check
from fpte.models.training_data import TrainingData

TEMPERATURE_RANGE = (0.05, 50.0)  # searched on a log scale


@dataclass(frozen=True)
class ReliabilityBins:
    """Equal-width probability bins: for each, how many predictions fell in it, their mean
    probability and the fraction of them that succeeded (NaN for an empty bin)."""

    edges: np.ndarray  # [n_bins + 1]
    counts: np.ndarray  # [n_bins] int
    mean_probability: np.ndarray  # [n_bins]
    success_rate: np.ndarray  # [n_bins]

    @property
    def ece(self) -> float:
        n = int(self.counts.sum())
        if n == 0:
            return float("nan")
        used = self.counts > 0
        gap = np.abs(self.mean_probability[used] - self.success_rate[used])
        return float(np.sum(self.counts[used] * gap) / n)

    def to_dict(self) -> dict[str, list[float]]:
        return {
            "edges": self.edges.tolist(),
            "counts": self.counts.tolist(),
            "mean_probability": self.mean_probability.tolist(),
            "success_rate": self.success_rate.tolist(),
        }


def reliability_bins(probs: npt.ArrayLike, labels: npt.ArrayLike, n_bins: int = 15) -> ReliabilityBins:
    """Bin probabilities into ``n_bins`` equal-width bins over [0, 1] (1.0 goes in the last)."""
    if n_bins < 1:
        raise ConfigError(f"n_bins must be >= 1, got {n_bins}")
    p, y = _check(probs, labels)
    if np.any((p < 0) | (p > 1)):
        raise DataError("reliability: probabilities must lie in [0, 1]")
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    idx = np.clip(np.searchsorted(edges, p, side="right") - 1, 0, n_bins - 1)
    counts = np.bincount(idx, minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_p = np.bincount(idx, weights=p, minlength=n_bins) / counts
        rate = np.bincount(idx, weights=y.astype(float), minlength=n_bins) / counts
    return ReliabilityBins(edges, counts, mean_p, rate)


def expected_calibration_error(probs: npt.ArrayLike, labels: npt.ArrayLike, n_bins: int = 15) -> float:
    """ECE: the count-weighted mean over bins of |mean probability - success rate|."""
    return reliability_bins(probs, labels, n_bins).ece


@dataclass(frozen=True)
class ChoiceCalibration:
    """How the evaluator's score reads at the grasp a strategy would choose: per scene, the
    attempt with the highest probability (what FPTE executes when every attempt is a terminal
    grasp). The mean top score against the top's success rate shows the winner's curse that a
    split-wide ECE hides; ``coverage``/``precision`` are the abstention trade-off at
    ``threshold`` (scenes whose top score reaches it, and their success rate)."""

    scenes: int
    top_mean_score: float
    top_success_rate: float
    threshold: float
    coverage: float
    precision: float  # NaN when no scene reaches the threshold

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.__dict__.items()}


def choice_calibration(
    probs: npt.ArrayLike, labels: npt.ArrayLike, scene: npt.ArrayLike, threshold: float = 0.9
) -> ChoiceCalibration:
    """`ChoiceCalibration` of probabilities and labels [A] grouped by ``scene`` [A] (any ids);
    ties within a scene go to the first attempt."""
    p, y = _check(probs, labels)
    sc = np.asarray(scene)
    if sc.shape != p.shape:
        raise DataError(f"choice calibration: scene ids {sc.shape} do not match probabilities {p.shape}")
    if not 0.0 <= threshold <= 1.0:
        raise ConfigError(f"threshold must lie in [0, 1], got {threshold}")
    if not len(p):
        raise DataError("choice calibration: no attempts")
    order = np.lexsort((-p, sc))  # by scene, best first within a scene
    first = np.ones(len(order), bool)
    first[1:] = sc[order][1:] != sc[order][:-1]
    top = order[first]
    p_top, y_top = p[top], y[top].astype(float)
    hit = p_top >= threshold
    return ChoiceCalibration(
        scenes=len(top),
        top_mean_score=float(p_top.mean()),
        top_success_rate=float(y_top.mean()),
        threshold=float(threshold),
        coverage=float(hit.mean()),
        precision=float(y_top[hit].mean()) if hit.any() else float("nan"),
    )


@torch.no_grad()
def raw_logits(evaluator: GraspEvaluator, data: TrainingData, batch_size: int = 4096) -> np.ndarray:
    """[N] the evaluator's logits before temperature scaling, one per row of ``data``."""
    was = evaluator.training
    evaluator.eval()
    out = []
    try:
        for a in range(0, len(data), batch_size):
            idx = torch.arange(a, min(a + batch_size, len(data)))
            bps, g, _ = (t.to(evaluator.device) for t in data.batch(idx))
            out.append(evaluator.raw_logits(bps, g).cpu().numpy())
    finally:
        evaluator.train(was)
    return np.concatenate(out).astype(np.float64) if out else np.zeros(0)


def _nll(logits: np.ndarray, y: np.ndarray, temperature: float) -> float:
    z = logits / temperature
    # log(1 + exp(-z)) for positives, log(1 + exp(z)) for negatives, stably
    return float(np.mean(np.logaddexp(0.0, np.where(y, -z, z))))


def _sigmoid(z: np.ndarray) -> np.ndarray:
    return np.asarray(0.5 * (1.0 + np.tanh(0.5 * z)))


@dataclass(frozen=True)
class CalibrationResult:
    temperature: float
    nll_before: float
    nll_after: float
    ece_before: float
    ece_after: float
    n: int

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.__dict__.items()}


def fit_temperature(
    evaluator: GraspEvaluator, data: TrainingData, n_bins: int = 15, apply: bool = True
) -> CalibrationResult:
    """The temperature that minimises the NLL of ``data``'s labels (1-D bounded search on log T);
    stored in ``evaluator`` when ``apply``. ``data`` must hold both outcomes."""
    y = data.labels.numpy() > 0.5
    if len(y) == 0 or y.all() or not y.any():
        raise DataError("fit_temperature: the calibration data needs both successes and failures")
    z = raw_logits(evaluator, data)
    lo, hi = (math.log(v) for v in TEMPERATURE_RANGE)
    res = minimize_scalar(lambda s: _nll(z, y, math.exp(s)), bounds=(lo, hi), method="bounded")
    T = float(math.exp(res.x))
    out = CalibrationResult(
        temperature=T,
        nll_before=_nll(z, y, 1.0),
        nll_after=_nll(z, y, T),
        ece_before=expected_calibration_error(_sigmoid(z), y, n_bins),
        ece_after=expected_calibration_error(_sigmoid(z / T), y, n_bins),
        n=len(y),
    )
    if apply:
        evaluator.set_temperature(T)
    return out


def plot_reliability(
    bins: dict[str, ReliabilityBins], path: str | Path, title: str = "evaluator reliability"
) -> Path:
    """A reliability diagram (success rate against mean probability per bin, one line per entry
    of ``bins``, with each bin's share of predictions below) as a PNG."""
    plt = pyplot()
    fig, (ax, axc) = plt.subplots(
        2, 1, figsize=(4.8, 5.6), sharex=True, gridspec_kw={"height_ratios": [3, 1]}
    )
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="perfectly calibrated")
    width = 0.0
    for name, b in bins.items():
        used = b.counts > 0
        ax.plot(b.mean_probability[used], b.success_rate[used], "o-", ms=4, label=f"{name} (ECE {b.ece:.3f})")
        centers = 0.5 * (b.edges[1:] + b.edges[:-1])
        width = float(b.edges[1] - b.edges[0])
        axc.bar(centers, b.counts / max(1, b.counts.sum()), width=width * 0.9, alpha=0.5, label=name)
    ax.set_ylabel("observed success rate")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_title(title)
    ax.legend(fontsize=8, loc="upper left")
    axc.set_xlabel("predicted probability of success")
    axc.set_ylabel("share")
    return save_figure(fig, path)


def fit_choice_temperature(scores: npt.ArrayLike, successes: npt.ArrayLike) -> float:
    """The temperature that makes chosen grasps' scores calibrated: scores [N] of the grasps
    a strategy executed (probabilities, as `GraspEvaluator.score` gave them with a choice
    temperature of 1) and their outcomes [N] -> the T minimising the NLL of
    sigmoid(logit(score) / T). Fit it on validation scenes (`fpte eval --objects val`)."""
    p, yb = _check(scores, successes)
    y = yb.astype(np.float64)
    if len(p) < 10 or yb.all() or not yb.any():
        raise DataError("fit_choice_temperature needs >= 10 executed grasps with both outcomes")
    z = np.log(np.clip(p, 1e-9, 1.0)) - np.log(np.clip(1.0 - p, 1e-9, 1.0))

    def nll(log_t: float) -> float:
        q = 1.0 / (1.0 + np.exp(-z / math.exp(log_t)))
        q = np.clip(q, 1e-12, 1.0 - 1e-12)
        return float(-np.mean(y * np.log(q) + (1.0 - y) * np.log(1.0 - q)))

    lo, hi = (math.log(v) for v in TEMPERATURE_RANGE)
    res = minimize_scalar(nll, bounds=(lo, hi), method="bounded")
    return float(math.exp(res.x))

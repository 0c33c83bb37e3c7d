"""Why FPTE evaluates the terminal grasp: the evaluator's precision as the planner misses its
target by more.

For every stored attempt the label belongs to the executed trajectory, whose end is the
*result* grasp; the traditional pipeline scores the *target* instead. Binned by the terminal
palm position error, the average precision of the evaluator's scores on targets and on results
(the paper's IK-threshold ablation, read off recorded attempts instead of re-planning).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from fpte.errors import ConfigError
from fpte.models.evaluator import GraspEvaluator
from fpte.models.metrics import average_precision, roc_auc


@dataclass(frozen=True)
class SensitivityRow:
    lo: float  # m, position error bin [lo, hi)
    hi: float
    attempts: int
    positive_rate: float
    ap_target: float  # evaluator on the planner's targets (traditional)
    ap_result: float  # evaluator on the terminal grasps (FPTE)
    auc_target: float
    auc_result: float


def _scores(ev: GraspEvaluator, bps: torch.Tensor, grasps: torch.Tensor, batch: int = 4096) -> np.ndarray:
    out = [ev.predict(bps[a : a + batch], grasps[a : a + batch]) for a in range(0, len(grasps), batch)]
    return torch.cat(out).cpu().numpy() if out else np.zeros(0)


def evaluator_sensitivity(
    evaluator: GraspEvaluator, path: str, edges: tuple[float, ...] = (0.0, 0.005, 0.01, 0.02, 0.05, math.inf)
) -> list[SensitivityRow]:
    """Rows per position-error bin [lo, hi) of the dataset at ``path`` (edges in m, increasing;
    a last edge of inf also takes infinite errors)."""
    from fpte.data.dataset import GraspDataset

    e = np.asarray(edges, dtype=float)
    if len(e) < 2 or np.any(np.diff(e) <= 0):
        raise ConfigError(f"edges must be increasing, at least two, got {edges}")
    res = GraspDataset(path, grasp="result")
    tgt = GraspDataset(path, grasp="target")
    err = res.reader.attempts(["position_error"])["position_error"]
    bps = res.bps[res.scene_row]
    s_res, s_tgt = _scores(evaluator, bps, res.grasps), _scores(evaluator, bps, tgt.grasps)
    y = res.labels.numpy() > 0.5
    rows = []
    for lo, hi in zip(e[:-1], e[1:], strict=True):
        m = (err >= lo) & ((err < hi) | np.isinf(hi))  # an infinite error falls in a last bin to inf
        rows.append(
            SensitivityRow(
                lo=float(lo),
                hi=float(hi),
                attempts=int(m.sum()),
                positive_rate=float(y[m].mean()) if m.any() else float("nan"),
                ap_target=average_precision(s_tgt[m], y[m]),
                ap_result=average_precision(s_res[m], y[m]),
                auc_target=roc_auc(s_tgt[m], y[m]),
                auc_result=roc_auc(s_res[m], y[m]),
            )
        )
    return rows

"""Training grasps for a generator from a teacher generator and the evaluator: no physics labels.

For each observation (BPS [P]) the teacher samples ``samples`` grasps; their hand joints are
clipped into the hand's limits and their rotations made orthonormal (as a proposer would hand
them to a planner), the evaluator scores each as a target, and the ``keep`` best that score at
least ``min_score`` become "successful attempts" of that observation. A student generator (any
kind: a cvae or an mdn) is then trained on them with its own loss (`fpte.models.train`), usually
warm-started from its data-trained weights.

This is evaluator-filtered distillation: the student learns the teacher's distribution
restricted to what the evaluator believes, i.e. the proposals that FPTE's evaluator-guided
sampling would have kept. It needs only observations of objects (`fpte models teach` renders
them), so it runs in minutes where physics-labelled data takes hours. What the student learns
is bounded by the teacher and the evaluator: it cannot find grasps that neither knows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from fpte.errors import ConfigError, DataError, ShapeError
from fpte.grasp import Grasps
from fpte.models.evaluator import GraspEvaluator
from fpte.models.generator import GraspGenerator, clip_hand_joints
from fpte.models.training_data import TrainingData


@dataclass(frozen=True)
class TeachConfig:
    samples: int = 256  # teacher samples per observation
    keep: int = 32  # best-scored samples kept per observation (at most)
    min_score: float = 0.5  # and only those the evaluator scores at least this
    batch: int = 32  # observations sampled together
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("samples", "keep", "batch"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"TeachConfig.{name} must be an int >= 1, got {v!r}")
        if self.keep > self.samples:
            raise ConfigError(f"TeachConfig: keep ({self.keep}) must be <= samples ({self.samples})")
        if not (math.isfinite(self.min_score) and 0.0 <= self.min_score < 1.0):
            raise ConfigError(f"TeachConfig.min_score must be in [0, 1), got {self.min_score}")


@dataclass(frozen=True)
class TeachStats:
    observations: int
    kept: int  # grasps kept in all
    observations_without: int  # observations none of whose samples reached min_score
    mean_score_all: float  # the evaluator's mean over every teacher sample
    mean_score_kept: float

    def to_dict(self) -> dict[str, float | int]:
        return {k: (round(v, 5) if isinstance(v, float) else v) for k, v in self.__dict__.items()}


def canonical_vectors(
    raw_BKD: torch.Tensor, n_hand: int, hand_limits: tuple[np.ndarray, np.ndarray] | None
) -> torch.Tensor:
    """A generator's raw samples [B, K, D] -> the same grasps as proposers hand them on: hand
    joints clipped into ``hand_limits`` (lo, hi) [H], the 6D rotation re-orthonormalized."""
    B, K, D = raw_BKD.shape
    v = clip_hand_joints(raw_BKD.reshape(B * K, D).cpu().numpy().astype(np.float64), n_hand, hand_limits)
    out = Grasps.from_vector(v, n_hand).to_vector()
    return torch.from_numpy(out.astype(np.float32)).reshape(B, K, D)


@torch.no_grad()
def teacher_grasps(
    teacher: GraspGenerator,
    evaluator: GraspEvaluator,
    bps_NP: torch.Tensor,
    cfg: TeachConfig | None = None,
    hand_limits: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[TrainingData, TeachStats]:
    """Observations bps [N, P] -> (`TrainingData` of the kept grasps, every row a success, with
    one BPS variant per observation; the numbers of the filtering)."""
    cfg = cfg or TeachConfig()
    if bps_NP.ndim != 2 or bps_NP.shape[1] != teacher.config.n_bps:
        raise ShapeError(f"bps: expected [N, {teacher.config.n_bps}], got {tuple(bps_NP.shape)}")
    if teacher.config.grasp_dim != evaluator.config.grasp_dim:
        raise ConfigError(
            f"teacher grasps have D = {teacher.config.grasp_dim}, the evaluator scores D = "
            f"{evaluator.config.grasp_dim}"
        )
    if not torch.isfinite(bps_NP).all():
        raise DataError("bps: contains NaN or inf")
    gen = torch.Generator(device=teacher.device).manual_seed(cfg.seed)
    H = teacher.config.n_hand
    rows, grasps, s_all, s_kept = [], [], [], []
    without = 0
    for b0 in range(0, len(bps_NP), cfg.batch):
        bps = bps_NP[b0 : b0 + cfg.batch].float()
        B = len(bps)
        v = canonical_vectors(teacher.sample(bps, cfg.samples, gen), H, hand_limits)  # [B, S, D]
        p = evaluator.predict(
            bps.repeat_interleave(cfg.samples, 0), v.reshape(B * cfg.samples, -1)
        ).reshape(B, cfg.samples).cpu()  # fmt: skip
        s_all.append(p.reshape(-1))
        top = torch.topk(p, cfg.keep, dim=1)
        for i in range(B):
            ok = top.values[i] >= cfg.min_score
            n = int(ok.sum())
            if n == 0:
                without += 1
                continue
            rows.append(torch.full((n,), b0 + i, dtype=torch.int64))
            grasps.append(v[i, top.indices[i][ok]])
            s_kept.append(top.values[i][ok])
    if not rows:
        raise DataError(f"no teacher sample of {len(bps_NP)} observations scored >= {cfg.min_score}")
    g = torch.cat(grasps)
    data = TrainingData(bps_NP.float()[:, None].contiguous(), torch.cat(rows), g, torch.ones(len(g)))
    stats = TeachStats(
        observations=len(bps_NP),
        kept=len(g),
        observations_without=without,
        mean_score_all=float(torch.cat(s_all).mean()),
        mean_score_kept=float(torch.cat(s_kept).mean()),
    )
    return data, stats

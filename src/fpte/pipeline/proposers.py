"""Step 1: K grasp targets for an observation, in its object frame.

A proposer is anything with ``propose(observation, k, seed) -> Grasps``: a learned generator
(`GeneratorProposer`) or the data generator's heuristic (`HeuristicProposer`, no weights
needed).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from fpte.errors import ConfigError
from fpte.grasp import Grasps, HeuristicConfig, propose_grasps
from fpte.models.evaluator import GraspEvaluator
from fpte.models.generator import GraspGenerator
from fpte.pipeline.observation import Observation
from fpte.robot import RobotModel


class Proposer(Protocol):
    name: str

    def propose(self, obs: Observation, k: int, seed: int) -> Grasps: ...


class GeneratorProposer:
    """A learned generator's samples, joints clipped into the hand's limits."""

    def __init__(self, generator: GraspGenerator, robot: RobotModel) -> None:
        self.generator, self.robot = generator, robot
        self.name = generator.name
        lo, hi = robot.joint_limits
        self._limits = (lo[robot.n_arm :], hi[robot.n_arm :])

    def propose(self, obs: Observation, k: int, seed: int) -> Grasps:
        return self.generator.propose(obs.bps, k, seed=seed, hand_limits=self._limits)


class EvaluatorGuidedProposer:
    """Evaluator-guided sampling: ``oversample * k`` proposals from ``inner``, scored by the
    evaluator as targets (the grasp as proposed, before any planning), the ``k`` best kept,
    best first. Planning stays at K; only the K that are planned to are better ones.

    With fewer than ``oversample * k`` proposals (the heuristic may find fewer) the best
    ``min(k, found)`` are kept."""

    def __init__(self, inner: Proposer, evaluator: GraspEvaluator, oversample: int) -> None:
        if isinstance(oversample, bool) or not isinstance(oversample, int) or oversample < 1:
            raise ConfigError(f"oversample must be an int >= 1, got {oversample!r}")
        self.inner, self.evaluator, self.oversample = inner, evaluator, oversample
        self.name = inner.name if oversample == 1 else f"{inner.name}x{oversample}"

    def propose(self, obs: Observation, k: int, seed: int) -> Grasps:
        grasps = self.inner.propose(obs, k * self.oversample, seed)
        if self.oversample == 1:
            return grasps
        scores = self.evaluator.score(obs.bps, grasps)  # [k * oversample]
        order = np.argsort(-scores, kind="stable")[:k]
        return grasps[order]


@dataclass(frozen=True)
class RefineConfig:
    """Evaluator-guided refinement of each proposal as a target (the refinement of 6-DOF
    GraspNet, on fpte's evaluator): ``steps`` of normalized gradient ascent on the evaluator's
    logit, each part of the grasp vector moving at most its step per iteration and staying
    within its trust region of the proposal; each grasp keeps the best-scored iterate (the
    proposal itself when no step improves it)."""

    steps: int = 0  # 0: no refinement
    step_m: float = 0.002  # palm position, per step
    step_rot: float = 0.02  # 6D rotation entries, per step (~1 degree)
    step_joint: float = 0.02  # rad, hand joints, per step
    max_shift_m: float = 0.01  # trust region: palm position
    max_angle_deg: float = 10.0  # trust region: palm rotation
    max_joint: float = 0.15  # rad, trust region: each hand joint

    def __post_init__(self) -> None:
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 0:
            raise ConfigError(f"refine steps must be an int >= 0, got {self.steps!r}")
        for f in ("step_m", "step_rot", "step_joint", "max_shift_m", "max_angle_deg", "max_joint"):
            v = getattr(self, f)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"RefineConfig.{f} must be > 0, got {v}")


def refine_grasps(
    evaluator: GraspEvaluator,
    bps: np.ndarray,
    grasps: Grasps,
    hand_limits: tuple[np.ndarray, np.ndarray],
    cfg: RefineConfig,
) -> tuple[Grasps, np.ndarray, np.ndarray]:
    """(refined grasps, [K] logit before, [K] logit after) of one scene's grasps (object frame);
    see `RefineConfig`. Rotations stay proper (Gram-Schmidt each step); joints stay in limits."""
    import torch

    from fpte.grasp.frames import matrix_from_rotation_6d, rotation_6d_from_matrix

    H = grasps.thetas_pre.shape[1]
    v0 = torch.from_numpy(grasps.to_vector().astype(np.float32))
    b = torch.from_numpy(np.asarray(bps, dtype=np.float32))
    lo = torch.from_numpy(np.tile(hand_limits[0], 2).astype(np.float32))
    hi = torch.from_numpy(np.tile(hand_limits[1], 2).astype(np.float32))
    parts = (slice(0, 3), slice(3, 9), slice(9, 9 + 2 * H))
    steps = (cfg.step_m, cfg.step_rot, cfg.step_joint)
    R0 = matrix_from_rotation_6d(v0[:, 3:9].numpy().astype(np.float64))
    was = evaluator.training
    evaluator.eval()
    try:
        scorer = evaluator.scene_logits(b)
        with torch.no_grad():
            first = scorer(v0)
        best_v, best = v0.clone(), first.clone()
        v = v0.clone()
        for _ in range(cfg.steps):
            v.requires_grad_(True)
            logit = scorer(v)
            (g,) = torch.autograd.grad(logit.sum(), v)
            with torch.no_grad():
                v = v.detach()
                for sl, st in zip(parts, steps, strict=True):
                    gs = g[:, sl]
                    v[:, sl] += st * gs / gs.norm(dim=1, keepdim=True).clamp_min(1e-12)
                # trust region and limits
                d = v[:, :3] - v0[:, :3]
                n = d.norm(dim=1, keepdim=True)
                v[:, :3] = v0[:, :3] + d * torch.clamp(cfg.max_shift_m / n.clamp_min(1e-12), max=1.0)
                R = matrix_from_rotation_6d(v[:, 3:9].numpy().astype(np.float64))
                v[:, 3:9] = torch.from_numpy(rotation_6d_from_matrix(R).astype(np.float32))
                j = v[:, 9:]
                j = torch.minimum(torch.maximum(j, v0[:, 9:] - cfg.max_joint), v0[:, 9:] + cfg.max_joint)
                v[:, 9:] = torch.minimum(torch.maximum(j, lo), hi)
                now = scorer(v)
                cos = (np.einsum("kij,kij->k", R0, R) - 1.0) / 2.0
                inside = torch.from_numpy(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))) <= cfg.max_angle_deg)
                better = inside & (now > best)
                best_v[better], best[better] = v[better], now[better]
    finally:
        evaluator.train(was)
    out = Grasps.from_vector(best_v.numpy().astype(np.float64), H)
    kept = (best > first).numpy()
    # unrefined rows stay bit-identical to the proposals (no float32 round trip)
    Ts = np.where(kept[:, None, None], out.Ts_object_hand, grasps.Ts_object_hand)
    tp = np.where(kept[:, None], out.thetas_pre, grasps.thetas_pre)
    tg = np.where(kept[:, None], out.thetas_grasp, grasps.thetas_grasp)
    return Grasps.create(Ts, tp, tg), first.numpy().astype(np.float64), best.numpy().astype(np.float64)


class EvaluatorRefinedProposer:
    """``inner``'s proposals refined by the evaluator (`refine_grasps`), in the order given."""

    def __init__(
        self, inner: Proposer, evaluator: GraspEvaluator, robot: RobotModel, cfg: RefineConfig
    ) -> None:
        if cfg.steps < 1:
            raise ConfigError("EvaluatorRefinedProposer needs RefineConfig.steps >= 1")
        self.inner, self.evaluator, self.cfg = inner, evaluator, cfg
        lo, hi = robot.joint_limits
        self._limits = (lo[robot.n_arm :], hi[robot.n_arm :])
        self.name = f"{inner.name}+refine{cfg.steps}"

    def propose(self, obs: Observation, k: int, seed: int) -> Grasps:
        grasps = self.inner.propose(obs, k, seed)
        if len(grasps) == 0:
            return grasps
        return refine_grasps(self.evaluator, obs.bps, grasps, self._limits, self.cfg)[0]


def split_count(k: int, weights: Sequence[float]) -> list[int]:
    """``k`` split in proportion to ``weights`` (largest remainder; ties to the first), each
    share >= 0 and the shares summing to ``k``."""
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 1 or len(w) == 0 or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise ConfigError(f"mixture weights must be positive numbers, got {list(weights)!r}")
    exact = k * w / w.sum()
    n = np.floor(exact).astype(int)
    order = np.argsort(-(exact - n), kind="stable")
    n[order[: k - int(n.sum())]] += 1
    return [int(x) for x in n]


class MixtureProposer:
    """K proposals drawn from several proposers in fixed shares (`split_count`), concatenated
    in the order given. Each part draws with its own seed (``seed`` plus its index times a
    prime), so two parts of the same generator do not repeat each other's samples.

    A mixture widens what is proposed: two generators trained differently miss different
    grasps, and the planner and the evaluator then choose among all of them."""

    def __init__(self, parts: Sequence[tuple[Proposer, float]]) -> None:
        if len(parts) < 2:
            raise ConfigError(f"a mixture needs at least two proposers, got {len(parts)}")
        split_count(1, [w for _, w in parts])  # checks the weights
        self.parts = list(parts)
        self.name = "+".join(f"{p.name}:{w:g}" for p, w in self.parts)

    def propose(self, obs: Observation, k: int, seed: int) -> Grasps:
        counts = split_count(k, [w for _, w in self.parts])
        out = [
            p.propose(obs, n, seed + 7919 * i)
            for i, ((p, _), n) in enumerate(zip(self.parts, counts, strict=True))
            if n > 0
        ]
        return Grasps.concat(out)


class HeuristicProposer:
    """`fpte.grasp.propose_grasps` (surface normals, fingertip IK), as in datagen.
    ``table_z`` (default: the observation's) enables its table checks; ``pinch`` adds the table
    pinch family for small objects (`fpte.grasp.pinch`)."""

    name = "heuristic"

    def __init__(self, robot: RobotModel, table_z: float | None = None, pinch: bool = False) -> None:
        self.robot, self.table_z, self.pinch = robot, table_z, pinch

    def propose(self, obs: Observation, k: int, seed: int) -> Grasps:
        cfg = HeuristicConfig(n_grasps=k, seed=seed, pinch_grasps=self.pinch)
        table_z = self.table_z if self.table_z is not None else obs.table_z
        return propose_grasps(obs.points_world, obs.T_world_object, self.robot, cfg, table_z=table_z)

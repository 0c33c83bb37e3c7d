"""Step 1: K grasp targets for an observation, in its object frame.

A proposer is anything with ``propose(observation, k, seed) -> Grasps``: a learned generator
(`GeneratorProposer`) or the data generator's heuristic (`HeuristicProposer`, no weights
needed).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from fpte.errors import ConfigError
from fpte.grasp import Grasps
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


class HeuristicProposer:
    """`fpte.grasp.heuristic.propose_grasps` (surface normals, fingertip IK), as in datagen.
    ``table_z`` (default: the observation's) enables its table checks."""

    name = "heuristic"

    def __init__(self, robot: RobotModel, table_z: float | None = None) -> None:
        self.robot, self.table_z = robot, table_z

    def propose(self, obs: Observation, k: int, seed: int) -> Grasps:
        from fpte.grasp.heuristic import HeuristicConfig, propose_grasps

        cfg = HeuristicConfig(n_grasps=k, seed=seed)
        table_z = self.table_z if self.table_z is not None else obs.table_z
        return propose_grasps(obs.points_world, obs.T_world_object, self.robot, cfg, table_z=table_z)

"""Step 1b: proposals the arm can reach where the environment limits it (a shelf).

A generator trained on open tables proposes grasps at every turn about the vertical. Under a
shelf's board most of those turns leave no collision-free arm configuration at all: the
forearm would have to come down through the board (`benchmarks/shelf_reach.py`: 0-3 of 256
proposals of the shipped generator had a collision-free IK solution on most val objects in
the `tall` shelf). The screen widens the proposals and keeps those the arm can take:

1. every proposal is copied at each of ``yaws_deg`` turns about the vertical axis through
   the middle of the cloud's horizontal bounding box (a grasp turned with the object; on a
   shape that is not round about that axis the turned grasp is a different grasp, and the
   evaluator, which sees the cloud, scores it as such);
2. the evaluator scores the copies; the ``oversample * k`` best are screened by the
   collision-aware goal IK of the planners (`fpte.planning.goal_ik`, against the observed
   world);
3. the ``k`` kept are those with a collision-free solution, best-scored first, then the
   others by score.

It runs where the environment is in the way: with ``mode="auto"``, where a box of the world
is above the object's cloud (a shelf's board); on an open table, with or without clutter,
nothing of it runs and the proposals are the proposer's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpte.errors import ConfigError
from fpte.grasp import Grasps
from fpte.models.evaluator import GraspEvaluator
from fpte.pipeline.observation import Observation
from fpte.planning.collision import CollisionChecker
from fpte.planning.goal_ik import GoalIkConfig, solve_goal_ik
from fpte.planning.via import overhead_room
from fpte.robot import RobotModel
from fpte.robot.core import robot_core

MODES = ("auto", "on", "off")


@dataclass(frozen=True)
class ReachScreenConfig:
    """``mode``: "auto" (where a box is over the object), "on" or "off"; ``yaws_deg``: the
    turns each proposal is copied at (0 keeps the proposal itself); ``oversample``: how many
    copies per kept proposal are screened by IK; ``ik_seeds``: IK seeds per copy;
    ``margin`` (m): the robot's spheres padded against the world, as the planners pad them."""

    mode: str = "auto"
    yaws_deg: tuple[float, ...] = (0.0, 90.0, 180.0, 270.0)
    oversample: int = 4
    ik_seeds: int = 8
    margin: float = 0.005

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"ReachScreenConfig.mode must be one of {MODES}, got {self.mode!r}")
        if not self.yaws_deg or not all(np.isfinite(y) for y in self.yaws_deg):
            raise ConfigError(f"ReachScreenConfig.yaws_deg: finite angles, at least one; got {self.yaws_deg}")
        if self.oversample < 1 or self.ik_seeds < 1 or not (np.isfinite(self.margin) and self.margin >= 0):
            raise ConfigError(f"ReachScreenConfig: oversample, ik_seeds >= 1 and margin >= 0; got {self}")


def screen_applies(config: ReachScreenConfig, obs: Observation, world: object) -> bool:
    """Whether the screen runs for this observation (the module doc's rule)."""
    if config.mode != "auto":
        return config.mode == "on"
    centre = obs.points_world.mean(axis=0, keepdims=True)
    return bool(np.isfinite(overhead_room(centre, world)[0]))


def yaw_copies(grasps: Grasps, obs: Observation, yaws_deg: tuple[float, ...]) -> Grasps:
    """[len(yaws) * K] the proposals turned about the vertical axis through the middle of the
    cloud's horizontal bounding box, yaw by yaw (the first K are turned by ``yaws_deg[0]``)."""
    P = obs.points_world
    mid_world = np.r_[0.5 * (P[:, :2].min(axis=0) + P[:, :2].max(axis=0)), 0.0, 1.0]
    T_ow = np.linalg.inv(obs.T_world_object)
    axis_o = (T_ow @ mid_world)[:3]
    z_o = T_ow[:3, :3] @ np.array([0.0, 0.0, 1.0])  # the world's vertical in the object frame
    Ts = []
    for yaw in yaws_deg:
        a = np.radians(yaw)
        k = np.array([[0.0, -z_o[2], z_o[1]], [z_o[2], 0.0, -z_o[0]], [-z_o[1], z_o[0], 0.0]])
        R = np.eye(3) + np.sin(a) * k + (1.0 - np.cos(a)) * (k @ k)  # Rodrigues about z_o
        M = np.eye(4)
        M[:3, :3] = R
        M[:3, 3] = axis_o - R @ axis_o
        Ts.append(np.einsum("ij,kjl->kil", M, grasps.Ts_object_hand))
    return Grasps.create(
        np.concatenate(Ts), np.tile(grasps.thetas_pre, (len(yaws_deg), 1)),
        np.tile(grasps.thetas_grasp, (len(yaws_deg), 1)),
    )  # fmt: skip


@dataclass(frozen=True)
class ScreenResult:
    """The ``k`` grasps kept (best first) and what the screen found: ``reachable`` [k] (a
    collision-free IK solution), how many copies were screened and how long it took."""

    grasps: Grasps
    reachable: np.ndarray
    screened: int
    seconds: float


def reach_screen(
    grasps: Grasps,
    k: int,
    obs: Observation,
    world: object,
    q_start: np.ndarray,
    T_world_base: np.ndarray,
    robot: RobotModel,
    evaluator: GraspEvaluator,
    config: ReachScreenConfig,
) -> ScreenResult:
    """The module doc's steps 1-3 for ``grasps`` (the proposer's, in ``obs``'s object frame)."""
    import time

    t0 = time.perf_counter()
    copies = yaw_copies(grasps, obs, config.yaws_deg)
    scores = evaluator.score(obs.bps, copies)
    top = np.argsort(-scores, kind="stable")[: k * config.oversample]
    copies, scores = copies[top], scores[top]
    checker = CollisionChecker(robot, world, margin=config.margin, T_world_base=T_world_base)  # type: ignore[arg-type]
    lo, hi = robot.joint_limits
    ik = solve_goal_ik(
        robot_core(robot, T_world_base),
        copies.to_world(obs.T_world_object),
        np.clip(copies.thetas_pre, lo[robot.n_arm :], hi[robot.n_arm :]),
        q_start,
        checker,
        GoalIkConfig(seeds=config.ik_seeds, restarts=0),
    )
    order = np.lexsort((-scores, ~ik.ok))[:k]
    return ScreenResult(copies[order], ik.ok[order].copy(), len(copies), time.perf_counter() - t0)

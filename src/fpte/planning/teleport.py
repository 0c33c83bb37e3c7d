"""``teleport``: place the robot at each target's collision-aware IK solution.

The paper's simplest planner: "the robot is directly teleported to the collision-free IK
solution". The goal is the configuration of :func:`fpte.planning.goal_ik.solve_goal_ik` (the
best partial solution when IK did not converge). The plan is `PlanResult.teleported`:
execution in simulation starts with the robot at rest at the goal, and
`PlanResult.collision_free` is the goal's verdict alone. The trajectory is still the straight
joint-space line from ``q_start`` to the goal, retimed under the velocity limits, for pictures;
nothing moves along it, and a real robot cannot be teleported (`plan_grasp` refuses this
planner).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from fpte.errors import ConfigError
from fpte.planning.collision import CollisionChecker
from fpte.planning.goal_ik import GoalIkConfig, solve_goal_ik
from fpte.planning.planner import Planner, PlanTargets, ReachThreshold, register_planner, retime
from fpte.robot.robot_model import RobotModel


@dataclass(frozen=True)
class TeleportConfig:
    seeds: int = 8  # IK seeds per target (q_start is one)
    iterations: int = 100  # IK iterations per round
    ik_tolerance: float = 0.005  # m, accepted IK position error (the paper's IK ablation)
    n_waypoints: int = 16  # points on the joint-space line before retiming
    dt: float = 0.05  # s between trajectory samples
    seed: int = 0

    def __post_init__(self) -> None:
        if self.n_waypoints < 2:
            raise ConfigError(f"n_waypoints must be >= 2, got {self.n_waypoints}")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ConfigError(f"dt must be finite and > 0, got {self.dt}")
        self.ik_config()  # validates seeds, iterations, ik_tolerance

    def ik_config(self) -> GoalIkConfig:
        return GoalIkConfig(
            seeds=self.seeds,
            iterations=self.iterations,
            ik_tolerance=self.ik_tolerance,
            seed=self.seed,
        )


@register_planner("teleport")
class TeleportPlanner(Planner):
    """The robot placed at each target's IK solution (vectorized over K)."""

    config_type = TeleportConfig

    teleports = True

    def __init__(
        self,
        robot: RobotModel,
        T_world_base: np.ndarray | None = None,
        threshold: ReachThreshold | None = None,
        config: TeleportConfig | None = None,
    ) -> None:
        super().__init__(robot, T_world_base, threshold)
        self.config = config or TeleportConfig()

    def _plan(
        self, q_start: np.ndarray, targets: PlanTargets, world: object, checker: object
    ) -> tuple[np.ndarray, float, dict[str, float]]:
        cfg = self.config
        assert isinstance(checker, CollisionChecker)
        t0 = time.perf_counter()
        ik = solve_goal_ik(
            self.core,
            targets.Ts_world_palm,
            targets.thetas_pre,
            q_start,
            checker,
            cfg.ik_config(),
        )
        t1 = time.perf_counter()
        s = np.linspace(0.0, 1.0, cfg.n_waypoints)[None, :, None]
        paths = q_start[None, None] + s * (ik.qs[:, None] - q_start[None, None])
        traj = retime(paths, self.robot.velocity_limits, cfg.dt)
        timings = {
            "ik_s": t1 - t0,
            "retime_s": time.perf_counter() - t1,
            "ik_converged": float(ik.converged.mean()),
            "ik_ok": float(ik.ok.mean()),
        }
        return traj, cfg.dt, timings

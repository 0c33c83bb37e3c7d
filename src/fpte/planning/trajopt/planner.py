"""`TrajOptPlanner`: IK-seeded trajectory optimization (`fpte.planning.trajopt`) to K targets
on the backend the rule of `fpte.planning.backend` picks, then the best seed per goal retimed."""

from __future__ import annotations

import time

import numpy as np

from fpte.planning.collision.checker import CollisionChecker
from fpte.planning.planner import (
    Planned,
    Planner,
    PlanTargets,
    ReachThreshold,
    hold_before_first_collision,
    register_planner,
    retime,
)
from fpte.planning.trajopt.config import TrajOptConfig
from fpte.planning.trajopt.cpu import optimize_cpu
from fpte.planning.trajopt.torch import TorchTrajOpt
from fpte.robot.robot_model import RobotModel


@register_planner("trajopt")
class TrajOptPlanner(Planner):
    """IK-seeded, batched trajectory optimization (see `fpte.planning.trajopt`)."""

    config_type = TrajOptConfig

    def __init__(
        self,
        robot: RobotModel,
        T_world_base: np.ndarray | None = None,
        threshold: ReachThreshold | None = None,
        config: TrajOptConfig | None = None,
        world_margin: float = 0.005,
    ) -> None:
        c = config or TrajOptConfig()
        super().__init__(robot, T_world_base, threshold, world_margin, c.backend, c.device, c.dtype)
        self.config = c
        self._torch = None
        if self.backend == "torch":
            self._torch = TorchTrajOpt(self.core, c, self.threshold, self.device, self.dtype)

    # ---------------------------------------------------------------- seeds
    def _goal_configurations(
        self, q_start: np.ndarray, targets: PlanTargets, checker: CollisionChecker
    ) -> tuple[np.ndarray, np.ndarray]:
        """(goal configurations [K, J], IK converged [K]); unconverged goals get IK's best
        collision-free partial solution."""
        from fpte.planning.goal_ik import GoalIkConfig, solve_goal_ik

        c = self.config
        res = solve_goal_ik(
            self.core,
            targets.Ts_world_palm,
            targets.thetas_pre,
            q_start,
            checker,
            GoalIkConfig(
                seeds=c.ik_seeds,
                restarts=c.ik_restarts,
                ik_tolerance=c.ik_tolerance,
                rotation_tolerance_deg=c.ik_rotation_tolerance_deg,
                seed=c.seed,
            ),
        )
        return res.qs, res.converged

    def _seed_paths(self, q_start: np.ndarray, q_goal: np.ndarray) -> np.ndarray:
        """[K, S, T, J]: straight lines q_start -> q_goal, the later seeds bent mid-path."""
        c = self.config
        K, J = q_goal.shape
        A = self.robot.n_arm
        s = np.linspace(0.0, 1.0, c.n_waypoints)
        line = q_start + s[None, :, None] * (q_goal - q_start)[:, None, :]  # [K, T, J]
        paths = np.repeat(line[:, None], c.seeds, axis=1)
        if c.seeds > 1:
            rng = np.random.default_rng(c.seed)
            delta = rng.normal(0.0, c.seed_noise, size=(K, c.seeds - 1, A))
            paths[:, 1:, :, :A] += np.sin(np.pi * s)[None, None, :, None] * delta[:, :, None, :]
        lo, hi = self.robot.joint_limits
        return np.clip(paths, lo, hi)

    # ---------------------------------------------------------------- plan
    def _plan(self, q_start: np.ndarray, targets: PlanTargets, world: object, checker: object) -> Planned:
        assert isinstance(checker, CollisionChecker)
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        q_goal, ik_converged = self._goal_configurations(q_start, targets, checker)
        timings["ik_s"] = time.perf_counter() - t0
        paths = self._seed_paths(q_start, q_goal)  # [K, S, T, J]
        t1 = time.perf_counter()
        if self._torch is None:
            out = optimize_cpu(
                self.core, self.config, self.threshold, q_start, targets, paths, ik_converged, checker
            )
        else:
            out = self._torch.optimize(q_start, targets, paths, ik_converged, world, checker)
        best_x, best_key, _, it, evaluated = out
        timings["optimize_s"] = time.perf_counter() - t1
        timings["iterations"] = float(it)
        timings["trajectory_evaluations"] = float(evaluated)
        return self._finish(q_start, best_x, best_key, checker, timings)

    def _finish(
        self,
        q_start: np.ndarray,
        best_x: np.ndarray,
        best_key: np.ndarray,
        checker: CollisionChecker,
        timings: dict[str, float],
    ) -> Planned:
        """Best seed per goal, retimed, and every trajectory the dense path check calls in
        collision held before its first collision (so every returned trajectory whose start
        is free is collision-free, at every K)."""
        c = self.config
        S = c.seeds
        K = len(best_key) // S
        pick = best_key.reshape(K, S).argmin(-1)
        rows = np.arange(K) * S + pick
        x_best = best_x[rows]
        wp = np.concatenate([np.repeat(q_start[None, None], K, axis=0), x_best], 1)  # [K, T, J]
        lo, hi = self.robot.joint_limits
        traj = np.clip(retime(wp, self.robot.velocity_limits, c.dt, speed_scale=c.speed_scale), lo, hi)
        timings["retime_T"] = float(traj.shape[1])
        if not c.hold_before_collision:
            return Planned(traj, c.dt, timings)
        t2 = time.perf_counter()
        # the result's own dense check on every trajectory, not only on those whose optimized
        # waypoints and midpoints came close: a retimed path that keeps those clear can still
        # graze something between them. Its verdict is the result's: the free ones are free,
        # and a held one is free when its start is (`hold_before_first_collision`)
        hit = np.asarray(checker.in_collision_path(traj), dtype=bool)
        traj, cut = hold_before_first_collision(traj, checker, candidates=hit)
        free = ~hit
        if cut.any():
            free[cut] = ~np.asarray(checker.in_collision_path(traj[cut]), dtype=bool)
        timings["hold_check_s"] = time.perf_counter() - t2
        timings["n_cut"] = float(cut.sum())
        return Planned(traj, c.dt, timings, free)

"""`FabricsPlanner`: the fabrics policy (`fpte.planning.fabrics`) rolled out for K targets on
the backend the rule of `fpte.planning.backend` picks, subsampled and held before collisions."""

from __future__ import annotations

import math
import time

import numpy as np

from fpte.planning.collision.checker import PATH_RESOLUTION_RAD, CollisionChecker
from fpte.planning.fabrics.config import FabricsConfig
from fpte.planning.fabrics.cpu import rollout_cpu
from fpte.planning.fabrics.torch import TorchFabrics
from fpte.planning.planner import (
    Planned,
    Planner,
    PlanTargets,
    ReachThreshold,
    hold_before_first_collision,
    register_planner,
)
from fpte.planning.via import via_poses
from fpte.robot.robot_model import RobotModel


@register_planner("fabrics")
class FabricsPlanner(Planner):
    """Reactive, batched second-order rollout to all K targets (see `fpte.planning.fabrics`)."""

    config_type = FabricsConfig

    def __init__(
        self,
        robot: RobotModel,
        T_world_base: np.ndarray | None = None,
        threshold: ReachThreshold | None = None,
        config: FabricsConfig | None = None,
        world_margin: float = 0.005,
    ) -> None:
        c = config or FabricsConfig()
        super().__init__(robot, T_world_base, threshold, world_margin, c.backend, c.device, c.dtype)
        self.config = c
        self._torch = TorchFabrics(self.core, c, self.device, self.dtype) if self.backend == "torch" else None

    def _plan(self, q_start: np.ndarray, targets: PlanTargets, world: object, checker: object) -> Planned:
        c = self.config
        assert isinstance(checker, CollisionChecker)
        clear_w = None  # the states' per-sphere world clearances, where the rollout has them
        vias = None if c.via is None else via_poses(targets.Ts_world_palm, world, self.T_world_base, c.via)
        if vias is not None and not vias[1].any():
            vias = None
        if self._torch is None:
            traj, touched_np, timings, clear_w = rollout_cpu(self.core, c, q_start, targets, checker, vias)
        else:
            traj, touched_np, timings = self._torch.rollout(q_start, targets, world, checker, vias)
        timings["vias"] = 0.0 if vias is None else float(np.count_nonzero(vias[1]))
        K, J = len(targets), self.robot.n_joints
        stride = max(1, int(math.ceil((traj.shape[1] - 1) / (c.max_waypoints - 1))))
        idx = np.arange(0, traj.shape[1], stride)
        if idx[-1] != traj.shape[1] - 1:  # keep the terminal state; a shorter last gap is
            idx = np.append(idx, traj.shape[1] - 1)  # only a slower last segment
        traj = traj[:, idx]
        if clear_w is not None:
            clear_w = clear_w[:, idx]
        if c.hold_before_collision:
            t1 = time.perf_counter()
            # the costly dense check only where the rollout came close to something, or where
            # the terminal state collides (finger-finger pairs are not watched during the rollout)
            suspect = touched_np | np.asarray(checker.in_collision(traj[:, -1]))
            traj, cut = hold_before_first_collision(traj, checker, candidates=suspect)
            timings["hold_check_s"] = time.perf_counter() - t1
            timings["n_cut"] = float(cut.sum())
        assert traj.shape[0] == K and traj.shape[2] == J
        check = None
        if clear_w is not None and checker.fused is not None:
            # the final dense check, reading the waypoints' world clearances from the rollout (a
            # waypoint cut off by the hold repeats the one before it, whose clearances stand);
            # run by `finish_result` on all K, or deferred to the result
            traj = np.clip(traj, *self.robot.joint_limits)  # as `finish_result` returns them
            fused, paths, clear = checker.fused, traj, clear_w

            def check(idx: np.ndarray) -> np.ndarray:
                every = len(idx) == len(paths) and bool(np.all(idx == np.arange(len(paths))))
                return ~fused.in_collision_path(  # all K in order: no copy of their clearances
                    paths if every else paths[idx], 4, PATH_RESOLUTION_RAD,
                    world_clearance=clear if every else clear[idx],
                )  # fmt: skip

        return Planned(traj, c.dt * stride, timings, None, check)

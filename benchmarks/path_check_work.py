"""The final path check's work on the `fpte bench planners` problem (scene seed 0, K = 128):
distinct waypoints and in-segment samples of fabrics' and trajopt's paths and of 300 random
paths, and the compiled check's time.

    python -m benchmarks path_check_work"""

from __future__ import annotations

import time

import numpy as np

from fpte.planning import make_planner
from fpte.planning.collision import PATH_RESOLUTION_RAD, CollisionChecker
from fpte.planning.problems import make_problem

SUBSTEPS = 4


def _time(fn, repeat: int = 3) -> float:  # type: ignore[no-untyped-def]
    fn()
    t = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t) / repeat


def main() -> None:
    base = make_problem(0, 128)
    robot = base.scene.robot
    checker = CollisionChecker(robot, base.world, T_world_base=base.scene.T_world_base)
    fused = checker.fused
    assert fused is not None, "needs numba"
    paths = {
        name: make_planner(name, robot, base.scene.T_world_base)
        .plan(base.q_start, base.targets, base.world)
        .trajectories
        for name in ("fabrics", "trajopt")
    }
    rng = np.random.default_rng(0)
    lo, hi = robot.joint_limits
    a = rng.uniform(lo, hi, (300, robot.n_joints))
    b = a + rng.normal(0.0, 0.3, a.shape)
    paths["random"] = np.clip(a[:, None] + np.linspace(0, 1, 20)[None, :, None] * (b - a)[:, None], lo, hi)
    for name, q in paths.items():
        step = np.abs(np.diff(q, axis=1)).max(-1)
        waypoints = len(q) + int((step > 1e-12).sum())
        samples = int((step > PATH_RESOLUTION_RAD).sum()) * (SUBSTEPS - 1)
        line = f"{name:8s} {str(q.shape):15s} waypoints {waypoints:6d} samples {samples:6d}"
        dense = _time(lambda q=q: fused.in_collision_path(q, SUBSTEPS, PATH_RESOLUTION_RAD))
        print(f"{line} check {dense:.4f} s")


if __name__ == "__main__":
    main()

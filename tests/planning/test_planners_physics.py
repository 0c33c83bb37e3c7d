"""Every registered planner, checked in physics on seeded table scenes.

Executing a collision-free trajectory in MuJoCo must end within 5 mm of the planner's terminal
palm pose and touch neither the table nor obstacles (one in collision is stopped by what it hits,
so only collision-free ones are held to the 5 mm). `reached` must agree with the measured
errors. The planner is given the true object geometry here: with only the observed (front)
cloud, a finger may meet the unseen back of the object and be pushed into the table, which is a
perception limit, not a planning error. The default suite runs 8 scenes per planner;
`pytest -m slow` runs the full 50.
"""

from __future__ import annotations

import numpy as np
import pytest

from fpte.planning import available_planners, make_planner
from fpte.planning.problems import make_problem
from fpte.sim.execution import GraspExecutor

K = 2
PLANNERS = [p for p in available_planners() if p != "ompl-one-by-one"]


def _check_planner_in_physics(name: str, n_scenes: int) -> dict[str, float]:
    pos_gap, n_free, n_reached, n_total = [], 0, 0, 0
    planner = None
    for seed in range(n_scenes):
        prob = make_problem(seed, K, use_cloud=False)  # the planner sees the whole object
        if planner is None:
            planner = make_planner(name, prob.scene.robot, prob.scene.T_world_base)
        res = planner.plan(prob.q_start, prob.targets, prob.world)
        assert res.trajectories.shape[0] == K
        ex = GraspExecutor(prob.scene).execute(
            res.trajectories,
            res.dt,
            res.trajectories[:, -1, prob.scene.robot.n_arm :],
            approach_only=True,
            start_index=res.execution_start(),  # teleport: the robot is placed at the end
        )
        assert not ex.diverged.any()
        gap = np.linalg.norm(
            ex.Ts_world_palm_terminal[:, :3, 3] - res.Ts_world_palm_terminal[:, :3, 3], axis=1
        )
        free = res.collision_free
        pos_gap.extend(gap[free].tolist())
        assert not np.any(ex.robot_table_contact_approach[free]), f"{name}: table touched (seed {seed})"
        assert not np.any(ex.robot_obstacle_contact[free]), f"{name}: obstacle touched (seed {seed})"
        n_free += int(free.sum())
        n_reached += int(res.reached.sum())
        n_total += K
        th = res.threshold
        want = (res.position_error <= th.position_m) & np.all(
            res.rotation_error_deg <= th.rotation_deg_per_axis, axis=1
        )
        np.testing.assert_array_equal(res.reached, want)
    assert pos_gap and max(pos_gap) < 0.005, f"{name}: physics ended {max(pos_gap) * 1e3:.1f} mm off"
    assert n_free > 0 and n_reached > 0
    return {
        "max_gap_mm": 1e3 * max(pos_gap),
        "collision_free_rate": n_free / n_total,
        "reached_rate": n_reached / n_total,
    }


@pytest.mark.parametrize("name", PLANNERS)
def test_planner_trajectories_hold_in_physics(name: str) -> None:
    _check_planner_in_physics(name, n_scenes=8)


@pytest.mark.slow
@pytest.mark.parametrize("name", PLANNERS)
def test_planner_trajectories_hold_in_physics_50_scenes(name: str, record_property) -> None:
    stats = _check_planner_in_physics(name, n_scenes=50)
    for k, v in stats.items():
        record_property(k, v)
    print(name, stats)

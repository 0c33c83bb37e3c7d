"""The deferred final check (`Planner.plan(..., defer_check=True)`): for every planner, the
verdicts it gives on demand, in any order, are the eager plan's, and nothing else changes."""

from __future__ import annotations

import numpy as np
import pytest
from planning_worlds import OBJECT, T_base, bad_targets, scene_world

from fpte.errors import PlanningError
from fpte.planning import PlanTargets, available_planners, make_planner
from fpte.planning.problems import palm_targets_around
from fpte.robot import RobotModel

PLANNERS = [p for p in available_planners() if p != "ompl-one-by-one"]  # its batch twin is "rrt"


@pytest.mark.parametrize("name", PLANNERS)
def test_deferred_verdicts_are_the_eager_ones(robot: RobotModel, name: str) -> None:
    world = scene_world()
    Ts = np.concatenate([bad_targets(), palm_targets_around(OBJECT, 10, np.random.default_rng(3))])
    targets = PlanTargets.create(Ts, np.tile(robot.theta_open, (len(Ts), 1)), robot.n_hand)
    K = len(targets)
    planner = make_planner(name, robot, T_base())
    eager = planner.plan(robot.q_home, targets, world)
    lazy = planner.plan(robot.q_home, targets, world, defer_check=True)
    assert eager.checked is None and eager.all_checked
    np.testing.assert_array_equal(lazy.trajectories, eager.trajectories)
    np.testing.assert_array_equal(lazy.reached, eager.reached)
    if lazy.checked is None:  # the planner's own verdict came with its plan (trajopt)
        np.testing.assert_array_equal(lazy.collision_free, eager.collision_free)
        return
    assert not lazy.checked.any() and not lazy.collision_free.any()
    order = np.random.default_rng(0).permutation(K)
    first = lazy.first_free(order, batch=3)
    eager_free = eager.collision_free[order]
    assert first == (int(order[np.argmax(eager_free)]) if eager_free.any() else None)
    # checked: whole batches of 3 up to the one holding the first free trajectory
    n_batches = (int(np.argmax(eager_free)) // 3 + 1) if eager_free.any() else -(-K // 3)
    assert int(lazy.checked.sum()) == min(3 * n_batches, K)
    np.testing.assert_array_equal(lazy.collision_free[lazy.checked], eager.collision_free[lazy.checked])
    assert not lazy.collision_free[~lazy.checked].any()
    ends = [order[-1], order[0]]
    np.testing.assert_array_equal(lazy.check(ends), eager.collision_free[ends])
    np.testing.assert_array_equal(lazy.check_all(), eager.collision_free)
    assert lazy.all_checked and lazy.timings["deferred_checked"] == K
    with pytest.raises(PlanningError, match="indices"):
        lazy.check([K])


def test_first_free_checks_in_order_and_stops(robot: RobotModel) -> None:
    """With known verdicts (some trajectories in collision), `first_free` returns the first
    free one of the order and checks whole batches up to it, no further."""
    from dataclasses import replace

    world = scene_world()
    Ts = palm_targets_around(OBJECT, 10, np.random.default_rng(3))
    targets = PlanTargets.create(Ts, np.tile(robot.theta_open, (len(Ts), 1)), robot.n_hand)
    res = make_planner("teleport", robot, T_base()).plan(robot.q_home, targets, world)
    truth = np.ones(10, dtype=bool)
    truth[[7, 2, 5, 0]] = False
    calls: list[list[int]] = []

    def verdicts(idx: np.ndarray) -> np.ndarray:
        calls.append(sorted(int(i) for i in idx))
        return truth[idx]

    lazy = replace(res, collision_free=np.zeros(10, bool), checked=np.zeros(10, bool), deferred=verdicts)
    order = [7, 2, 5, 0, 9, 1, 3, 4, 6, 8]
    assert lazy.first_free(order, batch=3) == 9
    assert calls == [[2, 5, 7], [0, 1, 9]]
    np.testing.assert_array_equal(np.flatnonzero(lazy.checked), [0, 1, 2, 5, 7, 9])
    np.testing.assert_array_equal(lazy.collision_free, truth & lazy.checked)
    assert lazy.first_free([7, 2], batch=1) is None and len(calls) == 2  # nothing checked twice
    np.testing.assert_array_equal(lazy.executable, truth)

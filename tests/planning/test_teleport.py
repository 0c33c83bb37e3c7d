"""The teleport planner: reach flags vs measured errors, limits, unreachable targets, batch sizes,
determinism and input validation."""

from __future__ import annotations

import numpy as np
import pytest
from planning_worlds import OBJECT, _T_base, bad_targets, check_result, table_world  # noqa: E402

from fpte.errors import ConfigError, NonFiniteError, PlanningError, ShapeError
from fpte.planning import PlanTargets, TeleportConfig, available_planners, make_planner
from fpte.planning.problems import palm_targets_around
from fpte.planning.teleport import TeleportPlanner
from fpte.planning.world_model import WorldModel
from fpte.robot import RobotModel


@pytest.fixture(scope="module")
def planner(robot: RobotModel) -> TeleportPlanner:
    # a coarse time grid keeps the planner's own dense collision check of the result cheap
    p = make_planner("teleport", robot, _T_base(), config=TeleportConfig(dt=0.15))
    assert isinstance(p, TeleportPlanner)
    return p


def _targets(robot: RobotModel, K: int, seed: int = 0) -> PlanTargets:
    T = palm_targets_around(OBJECT, K, np.random.default_rng(seed))
    return PlanTargets.create(T, np.tile(robot.theta_open, (K, 1)), robot.n_hand)


def test_registered() -> None:
    assert "teleport" in available_planners()


@pytest.mark.parametrize("K", [1, 64])
def test_teleport_reaches_its_ik_solutions(robot: RobotModel, planner: TeleportPlanner, K: int) -> None:
    targets = _targets(robot, K, seed=K)
    world = table_world()
    res = planner.plan(robot.q_home, targets, world)
    check_result(res, robot, targets, world)
    np.testing.assert_allclose(res.trajectories[:, 0], np.tile(robot.q_home, (K, 1)))
    # on a bare table every trajectory is free, and every goal the IK solved is reached (a goal
    # within the reach threshold but outside the IK's own tolerance may be reached as well)
    assert res.collision_free.all()
    assert res.timings["ik_ok"] - 0.5 / K <= res.reached.mean() <= res.timings["ik_ok"] + 0.02
    if K > 1:
        assert res.reached.mean() > 0.5  # the targets around the object: 80 % at K = 64
    assert res.wall_s > 0


def test_teleport_k512(robot: RobotModel) -> None:
    p = TeleportPlanner(robot, _T_base(), config=TeleportConfig(seeds=4, dt=0.5))
    targets = _targets(robot, 512, seed=11)
    res = p.plan(robot.q_home, targets, table_world())
    assert len(res) == 512
    assert res.collision_free.all()
    assert res.timings["ik_ok"] - 0.5 / 512 <= res.reached.mean() <= res.timings["ik_ok"] + 0.02
    assert res.reached.mean() > 0.5  # 67 % of these targets


def test_unreachable_targets_do_not_raise_or_spoil_the_batch(
    robot: RobotModel, planner: TeleportPlanner
) -> None:
    good = _targets(robot, 10, seed=2)
    bad = bad_targets()
    T = np.concatenate([bad[:1], good.Ts_world_palm, bad[1:]])
    targets = PlanTargets.create(T, np.tile(robot.theta_open, (12, 1)), robot.n_hand)
    world = table_world()
    res = planner.plan(robot.q_home, targets, world)
    check_result(res, robot, targets, world)
    assert not res.reached[0] and not res.reached[-1]
    alone = planner.plan(robot.q_home, good, world)
    assert res.reached[1:-1].sum() >= alone.reached.sum() - 2


def test_same_seed_same_result(robot: RobotModel, planner: TeleportPlanner) -> None:
    targets = _targets(robot, 4, seed=4)
    a = planner.plan(robot.q_home, targets, table_world())
    b = planner.plan(robot.q_home, targets, table_world())
    np.testing.assert_array_equal(a.trajectories, b.trajectories)
    np.testing.assert_array_equal(a.reached, b.reached)


def test_ik_tolerance_knob(robot: RobotModel) -> None:
    targets = _targets(robot, 16, seed=6)
    loose = TeleportPlanner(robot, _T_base(), config=TeleportConfig(ik_tolerance=0.04, dt=0.5))
    res = loose.plan(robot.q_home, targets, table_world())
    # accepted IK errors up to 4 cm: fewer targets count as reached at the 5 mm threshold
    assert res.timings["ik_ok"] >= res.reached.mean()


def test_bad_input(robot: RobotModel, planner: TeleportPlanner) -> None:
    world = table_world()
    T = palm_targets_around(OBJECT, 2, np.random.default_rng(0))
    th = np.tile(robot.theta_open, (2, 1))
    with pytest.raises(NonFiniteError):
        PlanTargets.create(np.where(np.eye(4, dtype=bool), np.nan, T), th, robot.n_hand)
    bent = T.copy()
    bent[0, :3, :3] *= 1.1
    with pytest.raises(PlanningError, match="proper rotation"):
        PlanTargets.create(bent, th, robot.n_hand)
    with pytest.raises(ShapeError):
        PlanTargets.create(T[:, :3], th, robot.n_hand)
    with pytest.raises(ShapeError):
        PlanTargets.create(T, th[:, :4], robot.n_hand)
    targets = PlanTargets.create(T, th, robot.n_hand)
    with pytest.raises(ShapeError):
        planner.plan(robot.q_home[:7], targets, world)
    with pytest.raises(PlanningError, match="outside the joint limits"):
        planner.plan(robot.q_home + 10.0, targets, world)
    with pytest.raises(PlanningError, match="PlanTargets"):
        planner.plan(robot.q_home, T, world)  # type: ignore[arg-type]
    # start in collision: the table moved up through the arm
    high = WorldModel.from_boxes([[0.3, 0.0, 0.6]], [[0.6, 0.6, 0.4]])
    with pytest.raises(PlanningError, match="in collision"):
        planner.plan(robot.q_home, targets, high)


@pytest.mark.parametrize("kwargs", [dict(n_waypoints=1), dict(dt=0.0), dict(seeds=0), dict(ik_tolerance=-1)])
def test_config_validation(kwargs: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        TeleportConfig(**kwargs)  # type: ignore[arg-type]


def test_direct_teleport_checks_only_where_the_robot_is_placed(robot: RobotModel) -> None:
    """Teleported, the robot never travels its straight line: an obstacle on the line but clear
    of the goal leaves the plan collision-free, while the checker calls the line itself in
    collision."""
    from fpte.planning.collision import CollisionChecker
    from fpte.robot.kinematics import BatchKinematics

    T_b = _T_base()
    cfg = dict(dt=0.15, seed=3)
    direct = TeleportPlanner(robot, T_b, config=TeleportConfig(**cfg))
    assert direct.teleports
    targets = _targets(robot, 16, seed=21)
    first = direct.plan(robot.q_home, targets, table_world())
    assert first.teleported and first.collision_free.any()
    # a box around the palm halfway along the line of a free target, far from its goal
    kin = BatchKinematics(robot, T_b)
    for k in np.flatnonzero(first.collision_free):
        mid = first.trajectories[k, first.trajectories.shape[1] // 2]
        p_mid = kin.forward(mid[None]).Ts_world_palm[0, :3, 3]
        p_goal = first.Ts_world_palm_terminal[k, :3, 3]
        if np.linalg.norm(p_mid - p_goal) > 0.25 and p_mid[2] > 0.15:
            break
    else:
        pytest.fail("no free target whose line passes far from its goal")
    base = table_world()
    world = WorldModel.from_boxes(
        np.vstack([base.box_centers, p_mid]),
        np.vstack([base.box_half_sizes, [0.05, 0.05, 0.05]]),
        np.concatenate([base.box_rotations, np.eye(3)[None]]),
    )
    one = PlanTargets.create(targets.Ts_world_palm[k : k + 1], targets.thetas_pre[k : k + 1], robot.n_hand)
    a = direct.plan(robot.q_home, one, world)
    assert a.teleported
    check = CollisionChecker(robot, world, margin=direct.world_margin, T_world_base=T_b)
    goal_free = not check.in_collision_path(a.trajectories[:, -1:].repeat(2, axis=1))[0]
    line_free = not check.in_collision_path(a.trajectories)[0]
    assert bool(a.collision_free[0]) == goal_free
    assert goal_free and not line_free

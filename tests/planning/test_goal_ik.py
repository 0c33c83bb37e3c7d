"""Collision-aware goal IK: kinematics against MuJoCo, tolerance semantics, collision filter,
unreachable goals, determinism and input validation."""

from __future__ import annotations

import numpy as np
import pytest
from planning_worlds import OBJECT, _T_base, bad_targets, table_world  # noqa: E402

from fpte.errors import ConfigError, FpteError, NonFiniteError, PlanningError, ShapeError
from fpte.grasp.frames import rotation_error_per_axis_deg
from fpte.planning.collision import CollisionChecker
from fpte.planning.goal_ik import GoalIkConfig, first_free, solve_goal_ik
from fpte.planning.problems import palm_targets_around
from fpte.robot import BatchKinematics, RobotModel


@pytest.fixture(scope="module")
def kin(robot: RobotModel) -> BatchKinematics:
    return BatchKinematics(robot, _T_base())


@pytest.fixture(scope="module")
def checker(robot: RobotModel) -> CollisionChecker:
    return CollisionChecker(robot, table_world(), T_world_base=_T_base())


def _goals(robot: RobotModel, K: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    T = palm_targets_around(OBJECT, K, np.random.default_rng(seed))
    return T, np.tile(robot.theta_open, (K, 1))


def test_solutions_are_consistent_and_collision_free(
    robot: RobotModel, kin: BatchKinematics, checker: CollisionChecker
) -> None:
    K = 48
    Ts, th = _goals(robot, K)
    res = solve_goal_ik(kin, Ts, th, robot.q_home, checker)
    assert res.qs.shape == (K, robot.n_joints) and len(res) == K
    robot.check_configuration(res.qs, "ik qs")
    np.testing.assert_allclose(res.qs[:, robot.n_arm :], th)
    # reported errors are the measured ones
    T = kin.forward(res.qs).Ts_world_palm
    np.testing.assert_allclose(
        res.position_error, np.linalg.norm(T[:, :3, 3] - Ts[:, :3, 3], axis=1), atol=1e-9
    )
    geo = np.linalg.norm(np.deg2rad(rotation_error_per_axis_deg(Ts[:, :3, :3], T[:, :3, :3])), axis=1)
    np.testing.assert_allclose(res.rotation_error, geo, atol=1e-6)
    cfg = GoalIkConfig()
    want = (res.position_error <= cfg.ik_tolerance) & (
        res.rotation_error <= np.deg2rad(cfg.rotation_tolerance_deg)
    )
    np.testing.assert_array_equal(res.converged, want)
    # collision flags are the checker's verdict; q_start is free, so every goal has a free answer
    np.testing.assert_array_equal(res.collision_free, ~checker.in_collision(res.qs))
    assert res.collision_free.all()
    assert res.ok.mean() > 0.15, f"only {res.ok.mean():.0%} of the test goals solved"


def test_unreachable_goals_do_not_raise_or_spoil_the_batch(
    robot: RobotModel, kin: BatchKinematics, checker: CollisionChecker
) -> None:
    Ts, th = _goals(robot, 16)
    alone = solve_goal_ik(kin, Ts, th, robot.q_home, checker)
    bad = bad_targets()
    mixed_T = np.concatenate([bad[:1], Ts, bad[1:]])
    mixed_th = np.tile(robot.theta_open, (18, 1))
    mixed = solve_goal_ik(kin, mixed_T, mixed_th, robot.q_home, checker)
    assert not mixed.ok[0] and not mixed.ok[-1]
    assert not mixed.converged[-1] and mixed.position_error[-1] > 1.5
    assert mixed.collision_free.all()  # partial answers are collision-free
    assert mixed.ok[1:-1].sum() >= alone.ok.sum() - 2


def test_ik_tolerance_is_the_accepted_residual(
    robot: RobotModel, kin: BatchKinematics, checker: CollisionChecker
) -> None:
    Ts, th = _goals(robot, 12, seed=3)
    loose = solve_goal_ik(kin, Ts, th, robot.q_home, checker, GoalIkConfig(ik_tolerance=0.03))
    tight = solve_goal_ik(
        kin, Ts, th, robot.q_home, checker, GoalIkConfig(ik_tolerance=0.03, stop_at_tolerance=False)
    )
    assert loose.converged.any() and tight.converged.any()
    assert np.all(loose.position_error[loose.converged] <= 0.03)
    # stopping at the tolerance leaves residuals up to it (the IK-error ablation) ...
    assert np.median(loose.position_error[loose.converged]) > 1e-3
    # ... refining does not (a seed may still stall inside the tolerance, near a joint limit)
    assert np.median(tight.position_error[tight.converged]) < 1e-4


def test_same_seed_same_result(robot: RobotModel, kin: BatchKinematics, checker: CollisionChecker) -> None:
    Ts, th = _goals(robot, 8, seed=5)
    a = solve_goal_ik(kin, Ts, th, robot.q_home, checker, GoalIkConfig(seed=7))
    b = solve_goal_ik(kin, Ts, th, robot.q_home, checker, GoalIkConfig(seed=7))
    np.testing.assert_array_equal(a.qs, b.qs)


def test_first_free_picks_the_lowest_key_free_candidate() -> None:
    class Odd:
        def in_collision(self, q: np.ndarray) -> np.ndarray:
            return q[:, 0] % 2 == 1  # odd ids collide

    goal = np.array([0, 0, 0, 1, 1, 2])
    q = np.array([[1.0], [2.0], [4.0], [3.0], [5.0], [6.0]])
    key = np.array([0.1, 0.3, 0.2, 0.0, 0.1, 9.0])
    out = first_free(Odd(), goal, q, key, K=4, per_round=1)
    np.testing.assert_array_equal(out, [2, -1, 5, -1])


@pytest.mark.parametrize(
    ("mutate", "error"),
    [
        (lambda T, th, q: (T * np.nan, th, q), NonFiniteError),
        (lambda T, th, q: (T * np.array([1.0, 1.0, 1.0, 1.0])[:, None] * 1.1, th, q), FpteError),
        (lambda T, th, q: (T[:, :3], th, q), ShapeError),
        (lambda T, th, q: (T, th[:, :5], q), ShapeError),
        (lambda T, th, q: (T, th, q[:7]), ShapeError),
        (lambda T, th, q: (T[:0], th[:0], q), PlanningError),
    ],
)
def test_bad_input_raises(
    robot: RobotModel, kin: BatchKinematics, checker: CollisionChecker, mutate: object, error: type
) -> None:
    Ts, th = _goals(robot, 2)
    T2, th2, q2 = mutate(Ts, th, robot.q_home)  # type: ignore[operator]
    with pytest.raises(error):
        solve_goal_ik(kin, T2, th2, q2, checker)


def test_non_orthonormal_rotation_is_a_planning_error(
    robot: RobotModel, kin: BatchKinematics, checker: CollisionChecker
) -> None:
    Ts, th = _goals(robot, 2)
    Ts[1, :3, :3] *= 1.05
    with pytest.raises(PlanningError, match="proper rotation"):
        solve_goal_ik(kin, Ts, th, robot.q_home, checker)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(seeds=0),
        dict(ik_tolerance=-1.0),
        dict(damping=0.0),
        dict(restarts=-1),
        dict(near_start_fraction=2.0),
    ],
)
def test_config_validation(kwargs: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        GoalIkConfig(**kwargs)  # type: ignore[arg-type]

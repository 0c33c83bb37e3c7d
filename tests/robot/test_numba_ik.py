"""The palm IK (`fpte.robot.ik.PoseIk`, compiled) against its numpy oracle (`ik_reference`)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from fpte.planning.goal_ik import GoalIkConfig, _seeds
from fpte.planning.problems import palm_targets_around
from fpte.robot import BatchKinematics, RobotModel
from fpte.robot.ik import PoseIk
from fpte.robot.numba_kinematics import HAVE_NUMBA

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "planning"))
from ik_reference import ReferencePoseIk  # noqa: E402
from planning_worlds import OBJECT, _T_base  # noqa: E402

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")




@pytest.fixture(scope="module")
def kin(robot: RobotModel) -> BatchKinematics:
    return BatchKinematics(robot, _T_base())


def _solvers(kin: BatchKinematics, Tg: np.ndarray, **kw: object) -> tuple[ReferencePoseIk, PoseIk]:
    cfg = GoalIkConfig()
    lo, hi = kin.robot.joint_limits
    args = dict(
        iterations=cfg.iterations, damping=cfg.damping, step_limit=cfg.step_limit,
        rotation_weight=cfg.rotation_weight, position_tolerance=cfg.ik_tolerance,
        rotation_tolerance=np.deg2rad(cfg.rotation_tolerance_deg), checkpoint_every=cfg.checkpoint_every,
    )  # fmt: skip
    args.update(kw)
    return (
        ReferencePoseIk(kin.chain.palm(), Tg, lo, hi, **args),  # type: ignore[arg-type]
        PoseIk(kin.palm_ik, Tg, lo, hi, **args),  # type: ignore[arg-type]
    )


def _goals(robot: RobotModel, K: int) -> np.ndarray:
    """Palm poses around the object (most reachable) and a few far out of reach."""
    T = palm_targets_around(OBJECT, K, np.random.default_rng(4))
    T[: K // 8, :3, 3] += np.array([2.0, 0.0, 0.0])  # unreachable: the descent stalls
    return T


@pytest.mark.parametrize("stop_at_tolerance", [True, False])
def test_compiled_descent_equals_the_numpy_descent(
    robot: RobotModel, kin: BatchKinematics, stop_at_tolerance: bool
) -> None:
    """Same final seeds and the same snapshots (goals, order, configurations) to round-off."""
    K = 24
    Tg = _goals(robot, K)
    slow, fast = _solvers(kin, Tg, stop_at_tolerance=stop_at_tolerance)
    lo, hi = robot.joint_limits
    q, goal = _seeds(
        np.random.default_rng(0), np.arange(K), np.tile(robot.theta_open, (K, 1)), robot.q_home,
        GoalIkConfig(), lo, hi, True, robot.n_arm,
    )  # fmt: skip
    qa, ga, sa = slow.descend(q, goal)
    qb, gb, sb = fast.descend(q, goal)
    np.testing.assert_allclose(qb, qa, atol=1e-8)
    np.testing.assert_array_equal(gb, ga)
    np.testing.assert_allclose(sb, sa, atol=1e-8)
    assert len(ga) > 0  # snapshots were taken
    pa, ra, ea = slow.errors(qa, goal, jacobian=False)
    pb, rb, eb = fast.errors(qa, goal)
    np.testing.assert_allclose(pb, pa, atol=1e-12)
    np.testing.assert_allclose(rb, ra, atol=1e-9)
    np.testing.assert_allclose(eb, ea, atol=1e-9)
    conv = slow.converged_of(pa, ra)
    assert 0 < conv.sum() < len(conv)  # both converged and stalled seeds are compared
    # the hand joints ride along untouched
    np.testing.assert_array_equal(qb[:, robot.n_arm :], q[:, robot.n_arm :])


def test_compiled_errors_at_the_identity_and_at_half_turns(robot: RobotModel, kin: BatchKinematics) -> None:
    """The rotation error's series near zero and its branch near pi agree with scipy's."""
    q = np.tile(robot.q_home, (3, 1))
    T0 = kin.chain.palm().forward(q[:1]).Ts[0, 0]
    Tg = np.repeat(T0[None], 3, axis=0)
    half = np.diag([1.0, -1.0, -1.0])  # a half turn about x
    Tg[1, :3, :3] = Tg[1, :3, :3] @ np.array(
        [[1, 0, 0], [0, np.cos(1e-5), -np.sin(1e-5)], [0, np.sin(1e-5), np.cos(1e-5)]]
    )
    Tg[2, :3, :3] = half @ Tg[2, :3, :3]
    slow, fast = _solvers(kin, Tg)
    goal = np.arange(3)
    a, b = slow.errors(q, goal, jacobian=False), fast.errors(q, goal)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(y, x, atol=1e-9)
    assert b[1][0] < 1e-9 and abs(b[1][1] - 1e-5) < 1e-9 and abs(b[1][2] - np.pi) < 1e-9

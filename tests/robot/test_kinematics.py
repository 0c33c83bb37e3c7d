"""Batched kinematics against mj_forward / mj_jacSite and finite differences."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from fpte.errors import NonFiniteError, ShapeError
from fpte.robot import BatchKinematics, RobotModel


def _random_q(robot: RobotModel, B: int, seed: int = 0) -> np.ndarray:
    lo, hi = robot.joint_limits
    return np.random.default_rng(seed).uniform(lo, hi, size=(B, robot.n_joints))


def _T_base() -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(0.3), np.sin(0.3)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = [0.1, -0.2, 0.7]
    return T


@pytest.mark.parametrize("B", [1, 7, 128])
def test_fk_matches_mj_forward(robot: RobotModel, B: int) -> None:
    kin = BatchKinematics(robot, T_world_base=_T_base(), nthread=2)
    qs = _random_q(robot, B, seed=B)
    res = kin.forward(qs)
    assert res.Ts_world_palm.shape == (B, 4, 4)
    assert res.Ts_world_tip.shape == (B, len(robot.fingertip_sites), 4, 4)
    m = kin.model
    d = mujoco.MjData(m)
    for b in range(B):
        d.qpos[kin._qadr] = qs[b]
        mujoco.mj_forward(m, d)
        palm = d.site(robot.palm_site)
        np.testing.assert_allclose(res.Ts_world_palm[b, :3, 3], palm.xpos, atol=1e-6)
        np.testing.assert_allclose(res.Ts_world_palm[b, :3, :3], palm.xmat.reshape(3, 3), atol=1e-6)
        for f, s in enumerate(robot.fingertip_sites):
            np.testing.assert_allclose(res.Ts_world_tip[b, f, :3, 3], d.site(s).xpos, atol=1e-6)


def test_jacobian_matches_mj_jacsite_and_finite_differences(robot: RobotModel) -> None:
    kin = BatchKinematics(robot, T_world_base=_T_base(), nthread=2)
    qs = _random_q(robot, 4, seed=3)
    res = kin.jacobians(qs)
    m = kin.model
    d = mujoco.MjData(m)
    jp = np.zeros((3, m.nv))
    jr = np.zeros((3, m.nv))
    for b in range(4):
        d.qpos[kin._qadr] = qs[b]
        mujoco.mj_forward(m, d)
        mujoco.mj_jacSite(m, d, jp, jr, m.site(robot.palm_site).id)
        np.testing.assert_allclose(res.jac_palm[b, :3], jp[:, kin._dofadr], atol=1e-6)
        np.testing.assert_allclose(res.jac_palm[b, 3:], jr[:, kin._dofadr], atol=1e-6)
    # finite differences of the palm position and of the rotation (via R dR^T -> omega)
    eps = 1e-6
    q0 = qs[:1]
    T0 = kin.forward(q0).Ts_world_palm[0]
    for j in range(robot.n_joints):
        q1 = q0.copy()
        q1[0, j] += eps
        T1 = kin.forward(q1).Ts_world_palm[0]
        dp = (T1[:3, 3] - T0[:3, 3]) / eps
        dR = (T1[:3, :3] - T0[:3, :3]) / eps
        W = dR @ T0[:3, :3].T
        omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(res.jac_palm[0, :3, j], dp, atol=2e-5)
        np.testing.assert_allclose(res.jac_palm[0, 3:, j], omega, atol=2e-5)
        # fingertips
        dtip = (kin.forward(q1).Ts_world_tip[0, :, :3, 3] - kin.forward(q0).Ts_world_tip[0, :, :3, 3]) / eps
        np.testing.assert_allclose(res.jac_tips[0, :, :3, j], dtip, atol=2e-5)


def test_batch_of_1024(robot: RobotModel) -> None:
    kin = BatchKinematics(robot, nthread=2)
    qs = _random_q(robot, 1024, seed=11)
    res = kin.forward(qs)
    one = kin.forward(qs[517:518])
    np.testing.assert_allclose(res.Ts_world_palm[517], one.Ts_world_palm[0], atol=1e-12)
    assert np.all(np.isfinite(res.spheres_world))


def test_spheres_follow_their_bodies(robot: RobotModel) -> None:
    kin = BatchKinematics(robot, nthread=1)
    qs = _random_q(robot, 3, seed=5)
    res = kin.forward(qs)
    m = kin.model
    d = mujoco.MjData(m)
    d.qpos[kin._qadr] = qs[2]
    mujoco.mj_forward(m, d)
    cs = robot.collision_spheres
    for s in range(0, len(cs), 7):
        body = d.body(cs.bodies[s])
        want = body.xpos + body.xmat.reshape(3, 3) @ cs.centers_body[s]
        np.testing.assert_allclose(res.spheres_world[2, s], want, atol=1e-9)


def test_bad_input(robot: RobotModel) -> None:
    kin = BatchKinematics(robot)
    with pytest.raises(ShapeError):
        kin.forward(np.zeros((3, robot.n_joints - 1)))
    q = np.zeros((2, robot.n_joints))
    q[1, 3] = np.nan
    with pytest.raises(NonFiniteError):
        kin.forward(q)


def test_palm_jacobian_is_the_palm_rows_of_jacobians(robot: RobotModel) -> None:
    """The lift's differential IK asks for the palm only: the same numbers as `jacobians`."""
    qs = _random_q(robot, 40, seed=5)
    kin = BatchKinematics(robot, T_world_base=_T_base(), nthread=1)
    ref = BatchKinematics(robot, T_world_base=_T_base(), nthread=1).jacobians(qs).jac_palm
    for n in (40, 3, 1):  # the first call on a fresh batch too
        np.testing.assert_array_equal(
            BatchKinematics(robot, _T_base(), nthread=1).palm_jacobian(qs[:n]), ref[:n]
        )
        np.testing.assert_array_equal(kin.palm_jacobian(qs[:n]), ref[:n])


def test_the_compiled_palm_jacobian_is_mujocos() -> None:
    """`PackedTree.palm_jacobian` (the lift's, compiled) against `BatchKinematics.palm_jacobian`
    (``mj_jac``) with a rotated, shifted base, and against finite differences of the compiled
    forward kinematics: the same function of the same tree."""
    pytest.importorskip("numba")
    from fpte.robot.numba_kinematics import PackedTree

    robot = RobotModel.lbr4_allegro()
    qs = _random_q(robot, 25, seed=11)
    packed = PackedTree.from_robot(robot, _T_base())
    jac = packed.palm_jacobian(qs)
    ref = BatchKinematics(robot, T_world_base=_T_base(), nthread=1).palm_jacobian(qs)
    np.testing.assert_allclose(jac, ref, atol=1e-12)
    assert np.abs(jac[:, :, robot.n_arm :]).max() == 0.0  # the hand does not move the palm

    def palm(q: np.ndarray) -> np.ndarray:
        R, p, _ = packed.forward(q[None])
        return p[0, packed.palm_body] + R[0, packed.palm_body] @ packed.palm_p

    eps = 1e-7
    for j in range(robot.n_arm):
        dq = np.zeros(robot.n_joints)
        dq[j] = eps
        fd = (palm(qs[0] + dq) - palm(qs[0] - dq)) / (2 * eps)
        np.testing.assert_allclose(jac[0, :3, j], fd, atol=1e-7)

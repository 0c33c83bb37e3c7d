"""Every view of the numpy kinematic tree against mj_forward / mj_jacSite, finite differences,
and the torch backend of the same tree."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from fpte.errors import RobotModelError, ShapeError
from fpte.robot import BatchKinematics, Lbr4AllegroConfig, RobotModel
from fpte.robot.chain import ChainView, KinematicTree
from fpte.robot.hand import HandKinematics
from fpte.robot.torch_kinematics import HingeJacobians, TorchKinematics


def _T_base() -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(0.4), np.sin(0.4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = [0.1, -0.2, 0.7]
    return T


@pytest.fixture(scope="module")
def kin(robot: RobotModel) -> BatchKinematics:
    return BatchKinematics(robot, _T_base(), nthread=1)


def _random_q(robot: RobotModel, B: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(*robot.joint_limits, size=(B, robot.n_joints))


def _mj_sites(kin: BatchKinematics, q: np.ndarray, sites: tuple[str, ...]) -> tuple[np.ndarray, ...]:
    """Site frames [F, 4, 4] and 6 x J site Jacobians [F, 6, J] from mj_forward / mj_jacSite."""
    m = kin.model
    d = mujoco.MjData(m)
    d.qpos[kin._qadr] = q
    mujoco.mj_forward(m, d)
    Ts, jacs = [], []
    for s in sites:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = d.site(s).xmat.reshape(3, 3), d.site(s).xpos
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jp, jr, m.site(s).id)
        Ts.append(T)
        jacs.append(np.concatenate([jp, jr])[:, kin._dofadr])
    return np.array(Ts), np.array(jacs)


def _fd_jacobian(view: ChainView, q: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Central differences of the view's site frames w.r.t. its variables: [F, 6, V]."""
    out = np.zeros((view.n_sites, 6, view.n_vars))
    for k, c in enumerate(view.joints):
        qp, qm = q.copy(), q.copy()
        qp[c] += eps
        qm[c] -= eps
        Tp, Tm = view.forward(qp[None]).Ts[0], view.forward(qm[None]).Ts[0]
        out[:, :3, k] = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * eps)
        W = (Tp[:, :3, :3] - Tm[:, :3, :3]) / (2 * eps) @ np.swapaxes(Tp[:, :3, :3] + Tm[:, :3, :3], 1, 2) / 2
        out[:, 3:, k] = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], 1)
    return out


def test_full_view_matches_mj_forward_and_jac_site(robot: RobotModel, kin: BatchKinematics) -> None:
    sites = (robot.palm_site, *robot.fingertip_sites)
    view = kin.chain.view(sites)
    assert view.n_vars == robot.n_joints
    qs = _random_q(robot, 6, seed=1)
    fr = view.forward(qs, jacobian=True)
    assert fr.jac is not None and fr.jac.shape == (6, len(sites), 6, robot.n_joints)
    for b in range(len(qs)):
        Ts, jac = _mj_sites(kin, qs[b], sites)
        np.testing.assert_allclose(fr.Ts[b], Ts, atol=1e-12)
        np.testing.assert_allclose(fr.jac[b], jac, atol=1e-12)
    # and the MuJoCo-batched full tree
    ref = kin.jacobians(qs)
    np.testing.assert_allclose(fr.jac[:, 0], ref.jac_palm, atol=1e-12)
    np.testing.assert_allclose(fr.jac[:, 1:], ref.jac_tips, atol=1e-12)
    np.testing.assert_allclose(fr.Ts[:, 1:], ref.Ts_world_tip, atol=1e-12)


def test_palm_view_is_the_arm_chain(robot: RobotModel, kin: BatchKinematics) -> None:
    palm = kin.chain.palm()
    assert palm is kin.chain.palm()  # built once
    np.testing.assert_array_equal(palm.joints, np.arange(robot.n_arm))
    # only the bodies from the base to the palm's body are evaluated (no fingers)
    names = {kin.model.body(int(b)).name for b in palm.bodies}
    assert robot.hand_root_body in names and not any("link" in n and "arm" not in n for n in names)
    qs = _random_q(robot, 5, seed=2)
    fr = palm.forward(qs, jacobian=True)
    assert fr.jac is not None
    for b in range(len(qs)):
        Ts, jac = _mj_sites(kin, qs[b], (robot.palm_site,))
        np.testing.assert_allclose(fr.Ts[b, 0], Ts[0], atol=1e-12)
        np.testing.assert_allclose(fr.jac[b, 0], jac[0, :, : robot.n_arm], atol=1e-12)
        np.testing.assert_allclose(fr.jac[b], _fd_jacobian(palm, qs[b]), atol=1e-8)
    # the hand joints do not move the palm; the view's variables alone give the same frames
    moved = qs.copy()
    moved[:, robot.n_arm :] = 0.0
    np.testing.assert_array_equal(palm.forward(moved).Ts, fr.Ts)
    np.testing.assert_array_equal(palm.forward(qs[:, : robot.n_arm]).Ts, fr.Ts)


@pytest.mark.parametrize("hand_roll_deg", [0.0, 30.0])  # a rolled hand: palm axes != root axes
def test_hand_view_matches_mj_forward_in_the_palm_frame(hand_roll_deg: float) -> None:
    robot = RobotModel.lbr4_allegro(Lbr4AllegroConfig(hand_roll_deg=hand_roll_deg))
    kin = BatchKinematics(robot, _T_base(), nthread=1)
    hand = KinematicTree(robot).hand()  # no arm, no base: frames relative to the palm
    A = robot.n_arm
    np.testing.assert_array_equal(hand.joints, np.arange(A, robot.n_joints))
    qs = _random_q(robot, 5, seed=3)
    fr = hand.forward(qs[:, A:], jacobian=True)
    assert fr.jac is not None and fr.spheres is not None
    world = BatchKinematics(robot, _T_base()).forward(qs)
    for b in range(len(qs)):
        Ts, jac = _mj_sites(kin, qs[b], (robot.palm_site, *robot.fingertip_sites))
        T_palm_world = np.linalg.inv(Ts[0])
        np.testing.assert_allclose(fr.Ts[b], T_palm_world @ Ts[1:], atol=1e-12)
        # world Jacobians rotated into the palm frame; the arm's columns are not the hand view's
        Rt = T_palm_world[:3, :3]
        want = np.concatenate([Rt @ jac[1:, :3, A:], Rt @ jac[1:, 3:, A:]], axis=1)
        np.testing.assert_allclose(fr.jac[b], want, atol=1e-12)
        np.testing.assert_allclose(fr.jac[b], _fd_jacobian(hand, qs[b]), atol=1e-8)
        sph = world.spheres_world[b, hand.sphere_index] @ Rt.T + T_palm_world[:3, 3]
        np.testing.assert_allclose(fr.spheres[b], sph, atol=1e-12)
    # each fingertip moves with its own finger's joints only
    assert hand.joint_mask.shape == (len(robot.fingertip_sites), robot.n_hand)
    np.testing.assert_array_equal(hand.joint_mask.sum(axis=0), np.ones(robot.n_hand))
    np.testing.assert_array_equal(hand.joint_mask.sum(axis=1), np.full(len(robot.fingertip_sites), 4))


def test_one_finger_view(robot: RobotModel, kin: BatchKinematics) -> None:
    """A restriction to one fingertip and its finger's joints, world frame, whole arm held."""
    tip = robot.fingertip_sites[1]
    cols = np.flatnonzero(KinematicTree(robot).moved_by(kin.chain.site(tip)[0]))
    finger = cols[cols >= robot.n_arm]
    view = kin.chain.view([tip], joints=finger)
    qs = _random_q(robot, 4, seed=4)
    fr = view.forward(qs, jacobian=True)
    assert fr.jac is not None
    for b in range(len(qs)):
        Ts, jac = _mj_sites(kin, qs[b], (tip,))
        np.testing.assert_allclose(fr.Ts[b, 0], Ts[0], atol=1e-12)
        np.testing.assert_allclose(fr.jac[b, 0], jac[0][:, finger], atol=1e-12)
        np.testing.assert_allclose(fr.jac[b], _fd_jacobian(view, qs[b]), atol=1e-8)


def test_hand_kinematics_is_the_hand_view(robot: RobotModel) -> None:
    hk = HandKinematics(robot)
    th = _random_q(robot, 9, seed=6)[:, robot.n_arm :]
    tips, spheres = hk.forward(th)
    tips2, jac = hk.jacobians(th)
    fr = KinematicTree(robot).hand().forward(th, jacobian=True)
    assert fr.jac is not None
    np.testing.assert_array_equal(tips, fr.Ts[:, :, :3, 3])
    np.testing.assert_array_equal(tips2, tips)
    np.testing.assert_array_equal(spheres, fr.spheres)
    np.testing.assert_array_equal(jac, fr.jac[:, :, :3])
    # the fingertip spheres are the hand spheres centred on a fingertip site
    d = np.linalg.norm(spheres[:, hk.tip_sphere_index, None] - tips[:, None], axis=-1).min(axis=-1)
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
    assert len(hk.tip_sphere_index) >= len(robot.fingertip_sites)


def test_torch_chain_agrees_with_the_numpy_chain(robot: RobotModel, kin: BatchKinematics) -> None:
    qs = _random_q(robot, 7, seed=7)
    tk = TorchKinematics(robot, _T_base(), dtype=torch.float64)
    fk = tk.forward(torch.as_tensor(qs))
    full = kin.chain.view((robot.palm_site, *robot.fingertip_sites), spheres=True).forward(qs, jacobian=True)
    assert full.jac is not None and full.spheres is not None
    np.testing.assert_allclose(fk.palm.numpy(), full.Ts[:, 0], atol=1e-12)
    np.testing.assert_allclose(fk.tips.numpy(), full.Ts[:, 1:], atol=1e-12)
    np.testing.assert_allclose(fk.spheres.numpy(), full.spheres, atol=1e-12)
    hj = HingeJacobians(robot, tk)
    axes, a_x_p = hj.joint_frames(fk.Ts_world_body)
    np.testing.assert_allclose(hj.palm(axes, a_x_p, fk.palm[:, :3, 3]).numpy(), full.jac[:, 0], atol=1e-12)


def test_views_refuse_what_they_cannot_do(robot: RobotModel) -> None:
    tree = KinematicTree(robot)
    with pytest.raises(RobotModelError, match="moves"):  # the frame must be fixed in the view
        tree.view(robot.fingertip_sites[:1], frame=robot.fingertip_sites[0])
    with pytest.raises(RobotModelError, match="no site"):
        tree.view(["no_such_site"])
    with pytest.raises(RobotModelError, match="not below"):  # the palm is not in a finger
        tree.view([robot.palm_site], root="index_base")
    with pytest.raises(ShapeError):
        tree.palm().forward(np.zeros((2, 5)))
    with pytest.raises(ShapeError, match="without spheres"):
        v = tree.palm()
        R, p, _, _ = v.frames(np.zeros((1, robot.n_joints)))
        v.sphere_centres(R, p)

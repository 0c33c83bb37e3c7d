"""Torch FK against MuJoCo (BatchKinematics, mj_forward) and its gradients against mj Jacobians."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
import torch

from fpte.errors import NonFiniteError, RobotModelError, ShapeError
from fpte.robot import BatchKinematics, RobotModel
from fpte.robot.torch_kinematics import TorchKinematics


def _random_q(robot: RobotModel, B: int, seed: int = 0) -> np.ndarray:
    lo, hi = robot.joint_limits
    return np.random.default_rng(seed).uniform(lo, hi, size=(B, robot.n_joints))


def _T_base() -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(0.3), np.sin(0.3)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = [0.1, -0.2, 0.7]
    return T


@pytest.mark.parametrize("B", [1, 7, 64])
def test_fk_matches_batch_kinematics(robot: RobotModel, B: int) -> None:
    bk = BatchKinematics(robot, T_world_base=_T_base(), nthread=1)
    tk = TorchKinematics(robot, T_world_base=_T_base(), dtype=torch.float64)
    qs = _random_q(robot, B, seed=B)
    ref = bk.forward(qs)
    out = tk.forward(torch.as_tensor(qs))
    F, S = len(robot.fingertip_sites), len(robot.collision_spheres)
    assert out.palm.shape == (B, 4, 4) and out.tips.shape == (B, F, 4, 4)
    assert out.spheres.shape == (B, S, 3)
    assert out.Ts_world_body.shape == (B, robot.mj_model.nbody, 4, 4)
    np.testing.assert_allclose(out.palm.numpy(), ref.Ts_world_palm, atol=1e-6)
    np.testing.assert_allclose(out.tips.numpy(), ref.Ts_world_tip, atol=1e-6)
    np.testing.assert_allclose(out.spheres.numpy(), ref.spheres_world, atol=1e-6)


def test_every_body_frame_matches_mj_forward(robot: RobotModel) -> None:
    bk = BatchKinematics(robot, T_world_base=_T_base(), nthread=1)
    tk = TorchKinematics(robot, T_world_base=_T_base(), dtype=torch.float64)
    m, d = bk.model, mujoco.MjData(bk.model)  # same body ids as robot.mj_model
    qs = _random_q(robot, 3, seed=11)
    Ts = tk.forward(torch.as_tensor(qs)).Ts_world_body.numpy()
    for b in range(3):
        d.qpos[bk._qadr] = qs[b]
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(Ts[b, :, :3, 3], d.xpos, atol=1e-9)
        np.testing.assert_allclose(Ts[b, :, :3, :3], d.xmat.reshape(-1, 3, 3), atol=1e-9)
        np.testing.assert_allclose(Ts[b, :, 3], np.tile([0, 0, 0, 1.0], (m.nbody, 1)))


def test_off_centre_anchors_and_joint_refs_match_mujoco(robot: RobotModel) -> None:
    spec = robot.spec()
    spec.joint("arm_j2").pos = [0.01, -0.02, 0.03]  # hinge anchors away from the body origin
    spec.joint("index_j1").pos = [0.002, 0.001, -0.003]
    spec.joint("arm_j4").ref = 0.3  # qpos0 != 0: MuJoCo rotates by q - qpos0
    other = dataclasses.replace(robot, mjcf=spec.to_xml())
    assert other.mj_model.qpos0[other.qpos_indices[3]] == pytest.approx(0.3)
    qs = _random_q(other, 8, seed=2)
    ref = BatchKinematics(other, T_world_base=_T_base(), nthread=1).forward(qs)
    out = TorchKinematics(other, T_world_base=_T_base(), dtype=torch.float64).forward(torch.as_tensor(qs))
    np.testing.assert_allclose(out.spheres.numpy(), ref.spheres_world, atol=1e-9)
    np.testing.assert_allclose(out.palm.numpy(), ref.Ts_world_palm, atol=1e-9)


def test_non_hinge_joint_is_refused(robot: RobotModel) -> None:
    spec = robot.spec()
    spec.body("arm_link3").add_joint(name="extra_slide", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1])
    with pytest.raises(RobotModelError, match="hinge"):
        TorchKinematics(dataclasses.replace(robot, mjcf=spec.to_xml()))


def test_float32_is_close_to_float64(robot: RobotModel) -> None:
    qs = torch.as_tensor(_random_q(robot, 32, seed=5))
    f64 = TorchKinematics(robot, _T_base(), dtype=torch.float64).forward(qs)
    f32 = TorchKinematics(robot, _T_base()).forward(qs.float())
    assert f32.spheres.dtype == torch.float32
    np.testing.assert_allclose(f32.spheres.double().numpy(), f64.spheres.numpy(), atol=2e-5)


def test_autograd_palm_position_matches_mujoco_jacobian(robot: RobotModel) -> None:
    bk = BatchKinematics(robot, T_world_base=_T_base(), nthread=1)
    tk = TorchKinematics(robot, T_world_base=_T_base(), dtype=torch.float64)
    qs = _random_q(robot, 5, seed=3)
    jac = bk.jacobians(qs)
    q = torch.as_tensor(qs).requires_grad_(True)
    out = tk.forward(q)
    for k in range(3):  # configurations are independent: d(sum_b p_bk)/dq_b = row k of J_b
        (g_palm,) = torch.autograd.grad(out.palm[:, k, 3].sum(), q, retain_graph=True)
        np.testing.assert_allclose(g_palm.numpy(), jac.jac_palm[:, k], atol=1e-5)
        (g_tip,) = torch.autograd.grad(out.tips[:, 2, k, 3].sum(), q, retain_graph=True)
        np.testing.assert_allclose(g_tip.numpy(), jac.jac_tips[:, 2, k], atol=1e-5)


def test_bad_inputs_raise(robot: RobotModel) -> None:
    tk = TorchKinematics(robot)
    J = robot.n_joints
    with pytest.raises(ShapeError):
        tk.forward(torch.zeros(4, J - 1))
    with pytest.raises(ShapeError):
        tk.forward(torch.zeros(J))
    with pytest.raises(ShapeError):
        tk.forward(np.zeros((2, J)))  # type: ignore[arg-type]
    q = torch.zeros(2, J)
    q[1, 4] = float("nan")
    with pytest.raises(NonFiniteError):
        tk.forward(q)
    with pytest.raises(ShapeError):
        TorchKinematics(robot, T_world_base=np.eye(3))


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_matches_cpu(robot: RobotModel) -> None:
    qs = torch.as_tensor(_random_q(robot, 64, seed=9))
    cpu = TorchKinematics(robot, _T_base(), dtype=torch.float64).forward(qs)
    gpu_kin = TorchKinematics(robot, _T_base(), dtype=torch.float64, device="cuda")
    q = qs.cuda().requires_grad_(True)
    out = gpu_kin.forward(q)
    assert out.spheres.device.type == "cuda"
    np.testing.assert_allclose(out.spheres.cpu().numpy(), cpu.spheres.numpy(), atol=1e-9)
    out.palm[:, :3, 3].sum().backward()
    assert q.grad is not None and bool(torch.isfinite(q.grad).all())


def test_level_recursion_equals_body_recursion(robot: RobotModel) -> None:
    """The tree-level batched recursion and the per-body fallback give the same frames."""
    kin = TorchKinematics(robot, dtype=torch.float64)
    assert kin._levels is not None  # every LBR4 + Allegro body has at most one hinge
    lo, hi = robot.joint_limits
    q = torch.as_tensor(np.random.default_rng(3).uniform(lo, hi, (16, robot.n_joints)))
    Ra, pa = kin._forward_levels(q)
    Rb, pb = kin._forward_bodies(q)
    assert Ra.shape == Rb.shape == (16, kin.n_bodies, 3, 3)
    torch.testing.assert_close(Ra, Rb, rtol=0, atol=1e-12)
    torch.testing.assert_close(pa, pb, rtol=0, atol=1e-12)

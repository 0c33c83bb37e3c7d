"""The quaternion / rotation module: conventions, round trips, errors and pose_error."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from fpte.errors import ShapeError
from fpte.robot import rotations as rot


def _quats(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_wxyz_order_and_known_values() -> None:
    # 90 degrees about z: w = cos 45, z = sin 45 (scalar first)
    q = np.array([np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)])
    np.testing.assert_allclose(rot.quat_wxyz_to_matrix(q), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_allclose(rot.quat_from_axis_angle([0, 0, 2.0], np.pi / 2), q, atol=1e-15)
    ref = Rotation.from_quat(_quats(50)[:, [1, 2, 3, 0]]).as_matrix()
    np.testing.assert_allclose(rot.quat_wxyz_to_matrix(_quats(50)), ref, atol=1e-14)


def test_quat_matrix_quat_round_trip_and_sign() -> None:
    q = _quats(500, seed=1)
    back = rot.matrix_to_quat_wxyz(rot.quat_wxyz_to_matrix(q))
    assert np.all(back[:, 0] >= 0)  # canonical sign: w >= 0
    np.testing.assert_allclose(back, q * np.sign(q[:, :1]), atol=1e-12)
    # -q is the same rotation and maps to the same canonical quaternion
    np.testing.assert_allclose(rot.matrix_to_quat_wxyz(rot.quat_wxyz_to_matrix(-q)), back, atol=1e-12)
    # 180 degrees (w = 0): the first non-zero of x, y, z is positive
    np.testing.assert_allclose(rot.matrix_to_quat_wxyz(np.diag([-1.0, 1.0, -1.0])), [0, 0, 1, 0], atol=1e-15)


def test_mujoco_conversions_agree() -> None:
    q = _quats(20, seed=2)
    for qi in q:
        np.testing.assert_allclose(rot.mj_quat_matrix(qi), rot.quat_wxyz_to_matrix(qi), atol=1e-15)
        R = rot.quat_wxyz_to_matrix(qi)
        qm = rot.mj_matrix_quat(R)  # MuJoCo does not fix the sign: the same rotation, q or -q
        np.testing.assert_allclose(qm * np.sign(qm[0]), rot.matrix_to_quat_wxyz(R), atol=1e-12)


def test_non_unit_and_malformed_quaternions_are_refused() -> None:
    with pytest.raises(ShapeError, match="unit"):
        rot.quat_wxyz_to_matrix([2.0, 0.0, 0.0, 0.0])
    with pytest.raises(ShapeError, match="unit"):
        rot.quat_wxyz_to_matrix(np.zeros(4))
    with pytest.raises(ShapeError):
        rot.quat_wxyz_to_matrix(np.ones(3))
    with pytest.raises(ShapeError, match="zero rotation axis"):
        rot.quat_from_axis_angle([0.0, 0.0, 0.0], 1.0)
    # within the tolerance it is normalized
    R = rot.quat_wxyz_to_matrix([1.0 + 1e-7, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(R, np.eye(3))


def test_quat_mul_composes_rotations() -> None:
    a, b = _quats(30, seed=3), _quats(30, seed=4)
    Rab = rot.quat_wxyz_to_matrix(rot.quat_mul(a, b))
    np.testing.assert_allclose(Rab, rot.quat_wxyz_to_matrix(a) @ rot.quat_wxyz_to_matrix(b), atol=1e-14)
    out = np.empty(4)
    mujoco.mju_mulQuat(out, a[0], b[0])
    np.testing.assert_allclose(rot.quat_mul(a[0], b[0]), out, atol=1e-15)


def test_rpy_is_fixed_axis_xyz() -> None:
    rpy = np.array([0.3, -0.5, 1.2])
    R = rot.quat_wxyz_to_matrix(rot.quat_from_rpy(rpy))
    c, s = np.cos, np.sin
    Rx = np.array([[1, 0, 0], [0, c(rpy[0]), -s(rpy[0])], [0, s(rpy[0]), c(rpy[0])]])
    Ry = np.array([[c(rpy[1]), 0, s(rpy[1])], [0, 1, 0], [-s(rpy[1]), 0, c(rpy[1])]])
    Rz = np.array([[c(rpy[2]), -s(rpy[2]), 0], [s(rpy[2]), c(rpy[2]), 0], [0, 0, 1]])
    np.testing.assert_allclose(R, Rz @ Ry @ Rx, atol=1e-15)


def test_rotation_vector_and_geodesic_angle() -> None:
    rv = np.random.default_rng(5).normal(size=(200, 3))
    rv *= (np.random.default_rng(6).uniform(0, np.pi - 1e-3, 200) / np.linalg.norm(rv, axis=1))[:, None]
    R = Rotation.from_rotvec(rv).as_matrix()
    np.testing.assert_allclose(rot.rotation_vector(R), rv, atol=1e-12)
    np.testing.assert_allclose(rot.geodesic_angle(np.eye(3), R), np.linalg.norm(rv, axis=1), atol=1e-7)
    np.testing.assert_array_equal(rot.rotation_vector(np.eye(3)), np.zeros(3))
    # 180 degrees about x: the axis comes back (either sign is the same rotation)
    np.testing.assert_allclose(
        np.abs(rot.rotation_vector(np.diag([1.0, -1.0, -1.0]))), [np.pi, 0, 0], atol=1e-12
    )
    np.testing.assert_allclose(rot.skew([1.0, 2.0, 3.0]) @ [4.0, 5.0, 6.0], np.cross([1, 2, 3], [4, 5, 6]))


def test_pose_error_zero_at_identity_and_a_known_small_rotation() -> None:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [0.2, -0.4, 1.0]).as_matrix()
    T[:3, 3] = [0.3, -0.1, 0.5]
    dp, rv = rot.pose_error(T[None], T[None])
    np.testing.assert_array_equal(dp, np.zeros((1, 3)))
    np.testing.assert_allclose(rv, np.zeros((1, 3)), atol=1e-15)
    # the goal: 0.01 rad about world z after the current frame, 2 mm along world x
    G = T.copy()
    G[:3, :3] = Rotation.from_rotvec([0.0, 0.0, 0.01]).as_matrix() @ T[:3, :3]
    G[:3, 3] += [0.002, 0.0, 0.0]
    dp, rv = rot.pose_error(T[None], G[None])
    np.testing.assert_allclose(dp, [[0.002, 0.0, 0.0]], atol=1e-15)
    np.testing.assert_allclose(rv, [[0.0, 0.0, 0.01]], atol=1e-14)
    # batched over leading dims
    dp, rv = rot.pose_error(np.broadcast_to(T, (2, 3, 4, 4)), np.broadcast_to(G, (2, 3, 4, 4)))
    assert dp.shape == rv.shape == (2, 3, 3)
    np.testing.assert_allclose(rv[1, 2], [0.0, 0.0, 0.01], atol=1e-14)


def test_torch_rotation_vector_matches_scipy_near_zero_and_pi() -> None:
    rng = np.random.default_rng(3)
    rv = Rotation.random(200, random_state=4).as_rotvec()
    axis = rng.normal(size=(6, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    rv = np.concatenate([rv, axis * (np.pi - 1e-4), axis * 1e-6, np.zeros((1, 3))])
    R = Rotation.from_rotvec(rv).as_matrix()
    got = rot.rotation_vector_torch(torch.as_tensor(R)).numpy()
    # near pi the sign of the axis is ambiguous: compare the rotations
    np.testing.assert_allclose(Rotation.from_rotvec(got).as_matrix(), R, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), np.linalg.norm(rv, axis=1), atol=1e-6)

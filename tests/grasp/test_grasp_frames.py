"""Properties of fpte.grasp.frames, cross-checked against scipy's Rotation where it helps."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fpte.errors import FpteError, NonFiniteError, ShapeError
from fpte.grasp import frames as F

BATCHES = [(), (5,), (2, 3)]


def random_quats(rng: np.random.Generator, batch: tuple[int, ...]) -> np.ndarray:
    q = rng.standard_normal((*batch, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def random_rotations(rng: np.random.Generator, batch: tuple[int, ...]) -> np.ndarray:
    return F.quat_wxyz_to_matrix(random_quats(rng, batch))


def random_transforms(rng: np.random.Generator, batch: tuple[int, ...]) -> np.ndarray:
    return F.make_transform(rng.uniform(-1, 1, (*batch, 3)), random_rotations(rng, batch))


def same_rotation_quat(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Max over the batch of min(|q1 - q2|, |q1 + q2|)."""
    d = np.minimum(np.abs(q1 - q2).max(-1), np.abs(q1 + q2).max(-1))
    return np.asarray(d)


@pytest.mark.parametrize("batch", BATCHES)
def test_quat_to_matrix_matches_scipy_scalar_first(batch: tuple[int, ...]) -> None:
    rng = np.random.default_rng(1)
    q = random_quats(rng, batch)
    R = F.quat_wxyz_to_matrix(q)
    assert R.shape == (*batch, 3, 3)
    # scipy uses xyzw; reorder to make the wxyz convention the thing under test.
    ref = Rotation.from_quat(q.reshape(-1, 4)[:, [1, 2, 3, 0]]).as_matrix().reshape(R.shape)
    np.testing.assert_allclose(R, ref, atol=1e-12)
    assert np.all(F.is_rotation(R, atol=1e-10))


def test_quat_convention_is_wxyz_known_value() -> None:
    # 90 degrees about z in wxyz: (cos 45, 0, 0, sin 45); maps x to y.
    q = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    R = F.quat_wxyz_to_matrix(q)
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(F.matrix_to_quat_wxyz(R), q, atol=1e-12)


@pytest.mark.parametrize("batch", BATCHES)
def test_quat_matrix_round_trips(batch: tuple[int, ...]) -> None:
    rng = np.random.default_rng(2)
    q = random_quats(rng, batch)
    q_back = F.matrix_to_quat_wxyz(F.quat_wxyz_to_matrix(q))
    assert q_back.shape == (*batch, 4)
    assert np.all(q_back[..., 0] >= 0.0)
    assert float(same_rotation_quat(q, q_back).max(initial=0.0)) < 1e-12
    # Canonical sign: the round trip returns the w >= 0 representative exactly.
    q_canon = np.where(q[..., :1] < 0, -q, q)
    np.testing.assert_allclose(q_back, q_canon, atol=1e-12)
    R = random_rotations(rng, batch)
    np.testing.assert_allclose(F.quat_wxyz_to_matrix(F.matrix_to_quat_wxyz(R)), R, atol=1e-12)


def test_matrix_to_quat_near_180_degrees_all_branches() -> None:
    # Rotations of ~180 deg about each axis exercise every branch of the conversion.
    Rs = []
    for axis in np.eye(3):
        for angle in (np.pi, np.pi - 1e-7, 2.5):
            Rs.append(Rotation.from_rotvec(axis * angle).as_matrix())
    Rs.append(Rotation.from_rotvec(np.array([1.0, 1.0, 1.0]) / np.sqrt(3) * np.pi).as_matrix())
    R = np.stack(Rs)
    q = F.matrix_to_quat_wxyz(R)
    np.testing.assert_allclose(F.quat_wxyz_to_matrix(q), R, atol=1e-12)
    # Exactly 180 degrees: w == 0 and the first non-zero component is positive.
    q_x180 = F.matrix_to_quat_wxyz(np.diag([1.0, -1.0, -1.0]))
    np.testing.assert_allclose(q_x180, [0.0, 1.0, 0.0, 0.0], atol=1e-15)


@pytest.mark.parametrize("batch", BATCHES)
def test_invert_compose_identity(batch: tuple[int, ...]) -> None:
    rng = np.random.default_rng(3)
    T_a_b = random_transforms(rng, batch)
    T_b_c = random_transforms(rng, batch)
    eye = np.broadcast_to(np.eye(4), (*batch, 4, 4))
    np.testing.assert_allclose(F.compose(T_a_b, F.invert_transform(T_a_b)), eye, atol=1e-12)
    np.testing.assert_allclose(F.compose(F.invert_transform(T_a_b), T_a_b), eye, atol=1e-12)
    np.testing.assert_allclose(F.invert_transform(T_a_b), np.linalg.inv(T_a_b), atol=1e-12)
    T_a_c = F.compose(T_a_b, T_b_c)
    # inv(T_a_c) = inv(T_b_c) inv(T_a_b)
    np.testing.assert_allclose(
        F.invert_transform(T_a_c),
        F.compose(F.invert_transform(T_b_c), F.invert_transform(T_a_b)),
        atol=1e-12,
    )


@pytest.mark.parametrize("batch", BATCHES)
def test_transform_points_matches_homogeneous_product(batch: tuple[int, ...]) -> None:
    rng = np.random.default_rng(4)
    T_a_b = random_transforms(rng, batch)
    pts_b = rng.standard_normal((*batch, 7, 3))
    pts_a = F.transform_points(T_a_b, pts_b)
    assert pts_a.shape == (*batch, 7, 3)
    homo = np.concatenate([pts_b, np.ones((*batch, 7, 1))], axis=-1)
    ref = np.einsum("...ij,...nj->...ni", T_a_b, homo)[..., :3]
    np.testing.assert_allclose(pts_a, ref, atol=1e-12)
    # Transforming back with the inverse recovers the points; distances are preserved.
    np.testing.assert_allclose(F.transform_points(F.invert_transform(T_a_b), pts_a), pts_b, atol=1e-12)
    d_b = np.linalg.norm(pts_b[..., 0, :] - pts_b[..., 1, :], axis=-1)
    d_a = np.linalg.norm(pts_a[..., 0, :] - pts_a[..., 1, :], axis=-1)
    np.testing.assert_allclose(d_a, d_b, atol=1e-12)


def test_transform_points_single_transform_broadcasts_over_clouds() -> None:
    rng = np.random.default_rng(5)
    T = random_transforms(rng, ())
    clouds = rng.standard_normal((4, 6, 3))
    out = F.transform_points(T, clouds)
    for b in range(4):
        np.testing.assert_allclose(out[b], F.transform_points(T, clouds[b]), atol=1e-14)


def test_make_transform_layout() -> None:
    R = F.quat_wxyz_to_matrix([np.cos(0.3), np.sin(0.3), 0.0, 0.0])
    T = F.make_transform([1.0, 2.0, 3.0], R)
    np.testing.assert_array_equal(T[:3, :3], R)
    np.testing.assert_array_equal(T[:3, 3], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(T[3], [0.0, 0.0, 0.0, 1.0])


@pytest.mark.parametrize("batch", BATCHES)
def test_rotation_6d_round_trip_and_gram_schmidt(batch: tuple[int, ...]) -> None:
    rng = np.random.default_rng(6)
    R = random_rotations(rng, batch)
    r6 = F.rotation_6d_from_matrix(R)
    assert r6.shape == (*batch, 6)
    np.testing.assert_array_equal(r6[..., :3], R[..., :, 0])
    np.testing.assert_array_equal(r6[..., 3:], R[..., :, 1])
    np.testing.assert_allclose(F.matrix_from_rotation_6d(r6), R, atol=1e-12)
    # An arbitrary (non-orthonormal) 6D vector still gives a proper rotation whose first
    # column is the direction of a1 and whose second column lies in span(a1, a2).
    raw = rng.standard_normal((*batch, 6))
    R2 = F.matrix_from_rotation_6d(raw)
    assert np.all(F.is_rotation(R2, atol=1e-10))
    a1 = raw[..., :3] / np.linalg.norm(raw[..., :3], axis=-1, keepdims=True)
    np.testing.assert_allclose(R2[..., :, 0], a1, atol=1e-12)
    normal = np.cross(raw[..., :3], raw[..., 3:])
    np.testing.assert_allclose(np.sum(R2[..., :, 1] * normal, axis=-1), 0.0, atol=1e-10)
    assert np.all(np.sum(R2[..., :, 1] * raw[..., 3:], axis=-1) > 0.0)


def test_matrix_from_rotation_6d_degenerate() -> None:
    with pytest.raises(ShapeError, match="parallel"):
        F.matrix_from_rotation_6d([1.0, 0.0, 0.0, 2.0, 0.0, 0.0])
    with pytest.raises(ShapeError, match="zero"):
        F.matrix_from_rotation_6d([0.0, 0.0, 0.0, 0.0, 1.0, 0.0])


@pytest.mark.parametrize(
    ("axis", "expected"),
    [(0, [10.0, 0.0, 0.0]), (1, [0.0, 10.0, 0.0]), (2, [0.0, 0.0, 10.0])],
)
def test_rotation_error_per_axis_single_axis(axis: int, expected: list[float]) -> None:
    rv = np.zeros(3)
    rv[axis] = np.radians(10.0)
    R = Rotation.from_rotvec(rv).as_matrix()
    np.testing.assert_allclose(F.rotation_error_per_axis_deg(np.eye(3), R), expected, atol=1e-9)
    # Negative direction gives the same absolute error.
    np.testing.assert_allclose(F.rotation_error_per_axis_deg(np.eye(3), R.T), expected, atol=1e-9)


def test_rotation_error_per_axis_relative_frame_and_reference() -> None:
    rng = np.random.default_rng(7)
    R_a = random_rotations(rng, (2, 3))
    R_b = random_rotations(rng, (2, 3))
    err = F.rotation_error_per_axis_deg(R_a, R_b)
    assert err.shape == (2, 3, 3)
    R_rel = np.swapaxes(R_a, -1, -2) @ R_b
    ref = np.degrees(np.abs(Rotation.from_matrix(R_rel.reshape(-1, 3, 3)).as_rotvec()))
    np.testing.assert_allclose(err.reshape(-1, 3), ref, atol=1e-8)
    # Error is expressed in frame a: rotating both by the same left factor changes nothing.
    R_c = random_rotations(rng, ())
    np.testing.assert_allclose(F.rotation_error_per_axis_deg(R_c @ R_a, R_c @ R_b), err, atol=1e-8)
    # 10 deg about x of frame a, applied on the right, shows as [10, 0, 0].
    R_x = Rotation.from_rotvec([np.radians(10.0), 0.0, 0.0]).as_matrix()
    np.testing.assert_allclose(
        F.rotation_error_per_axis_deg(R_a, R_a @ R_x),
        np.broadcast_to([10.0, 0.0, 0.0], (2, 3, 3)),
        atol=1e-8,
    )
    assert np.all(F.rotation_error_per_axis_deg(R_a, R_a) < 1e-6)


def test_rotation_error_per_axis_180_degrees() -> None:
    err = F.rotation_error_per_axis_deg(np.eye(3), np.diag([-1.0, -1.0, 1.0]))
    np.testing.assert_allclose(err, [0.0, 0.0, 180.0], atol=1e-9)


def test_position_error() -> None:
    rng = np.random.default_rng(8)
    T_a = random_transforms(rng, (5,))
    T_b = T_a.copy()
    T_b[:, :3, 3] += [0.03, 0.0, 0.04]
    np.testing.assert_allclose(F.position_error(T_a, T_b), np.full(5, 0.05), atol=1e-12)


def test_non_orthonormal_rotation_rejected() -> None:
    R = np.eye(3)
    R[0, 1] = 0.1
    with pytest.raises(ShapeError, match="not proper rotations"):
        F.make_transform(np.zeros(3), R)
    with pytest.raises(ShapeError, match="not proper rotations"):
        F.matrix_to_quat_wxyz(np.diag([1.0, 1.0, -1.0]))  # a reflection, det = -1
    T = np.eye(4)
    T[:3, :3] = 2.0 * np.eye(3)
    for fn in (F.invert_transform, lambda t: F.compose(t, np.eye(4))):
        with pytest.raises(ShapeError, match="not proper rotations"):
            fn(T)
    assert not bool(F.is_rotation(R))
    assert bool(F.is_rotation(np.eye(3)))
    np.testing.assert_array_equal(
        F.is_rotation(np.stack([np.eye(3), R, np.full((3, 3), np.nan)])), [True, False, False]
    )


def test_bad_shapes_and_values() -> None:
    with pytest.raises(ShapeError, match=r"\(\.\.\., 4\)"):
        F.quat_wxyz_to_matrix(np.ones(3))
    with pytest.raises(ShapeError, match="unit quaternions"):
        F.quat_wxyz_to_matrix([2.0, 0.0, 0.0, 0.0])
    with pytest.raises(NonFiniteError):
        F.quat_wxyz_to_matrix([np.nan, 0.0, 0.0, 1.0])
    with pytest.raises(ShapeError, match=r"\(\.\.\., 4, 4\)"):
        F.invert_transform(np.eye(3))
    bad_bottom = np.eye(4)
    bad_bottom[3, 0] = 1.0
    with pytest.raises(ShapeError, match="bottom row"):
        F.invert_transform(bad_bottom)
    with pytest.raises(ShapeError, match="N, 3"):
        F.transform_points(np.eye(4), np.zeros(3))
    with pytest.raises(ShapeError, match="broadcast"):
        F.compose(np.broadcast_to(np.eye(4), (2, 4, 4)), np.broadcast_to(np.eye(4), (3, 4, 4)))
    with pytest.raises(FpteError):
        F.is_rotation(np.eye(4))

"""Properties of the Grasps batch type."""

from __future__ import annotations

import numpy as np
import pytest

from fpte.errors import ConfigError, DataError, NonFiniteError, ShapeError
from fpte.grasp import Grasps, compose, invert_transform, make_transform, quat_wxyz_to_matrix

H = 16


def random_poses(rng: np.random.Generator, k: int) -> np.ndarray:
    q = rng.standard_normal((k, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return make_transform(rng.uniform(-0.2, 0.2, (k, 3)), quat_wxyz_to_matrix(q))


def random_grasps(rng: np.random.Generator, k: int = 7, h: int = H) -> Grasps:
    return Grasps.create(random_poses(rng, k), rng.uniform(-0.5, 1.5, (k, h)), rng.uniform(-0.5, 1.5, (k, h)))


def assert_grasps_equal(a: Grasps, b: Grasps, atol: float = 0.0) -> None:
    assert len(a) == len(b)
    for name in ("Ts_object_hand", "thetas_pre", "thetas_grasp"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=atol, rtol=0)


def test_create_shapes_and_immutability() -> None:
    g = random_grasps(np.random.default_rng(0))
    assert len(g) == 7
    assert g.n_hand_joints == H
    assert g.Ts_object_hand.shape == (7, 4, 4)
    assert g.thetas_pre.dtype == np.float64
    with pytest.raises(ValueError):
        g.thetas_pre[0, 0] = 1.0
    with pytest.raises(AttributeError):
        g.thetas_pre = np.zeros((7, H))  # type: ignore[misc]


def test_create_copies_input() -> None:
    rng = np.random.default_rng(1)
    th = rng.standard_normal((3, H))
    g = Grasps.create(random_poses(rng, 3), th, th)
    th[0, 0] = 99.0
    assert g.thetas_pre[0, 0] != 99.0


@pytest.mark.parametrize("k", [0, 1, 7])
def test_to_vector_from_vector_round_trip(k: int) -> None:
    rng = np.random.default_rng(2)
    g = random_grasps(rng, k)
    v = g.to_vector()
    assert v.shape == (k, 3 + 6 + 2 * H)
    g2 = Grasps.from_vector(v, H)
    assert_grasps_equal(g, g2, atol=1e-12)
    np.testing.assert_allclose(g2.to_vector(), v, atol=1e-12, rtol=0)
    # Layout: position, first two rotation columns, theta_p, theta_g.
    if k:
        np.testing.assert_array_equal(v[:, :3], g.Ts_object_hand[:, :3, 3])
        np.testing.assert_array_equal(v[:, 3:6], g.Ts_object_hand[:, :3, 0])
        np.testing.assert_array_equal(v[:, 6:9], g.Ts_object_hand[:, :3, 1])
        np.testing.assert_array_equal(v[:, 9 : 9 + H], g.thetas_pre)
        np.testing.assert_array_equal(v[:, 9 + H :], g.thetas_grasp)


def test_from_vector_orthonormalizes_raw_model_output() -> None:
    rng = np.random.default_rng(3)
    v = rng.standard_normal((5, 9 + 2 * H))
    g = Grasps.from_vector(v, H)
    R = g.Ts_object_hand[:, :3, :3]
    np.testing.assert_allclose(np.swapaxes(R, 1, 2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    with pytest.raises(ShapeError, match="expected shape"):
        Grasps.from_vector(v, H - 1)
    with pytest.raises(ConfigError):
        Grasps.from_vector(v, -1)


def test_world_round_trip_single_object_pose() -> None:
    rng = np.random.default_rng(4)
    g = random_grasps(rng)
    T_world_object = random_poses(rng, 1)[0]
    Ts_world_hand = g.to_world(T_world_object)
    assert Ts_world_hand.shape == (7, 4, 4)
    np.testing.assert_allclose(
        Ts_world_hand, np.einsum("ij,kjl->kil", T_world_object, g.Ts_object_hand), atol=1e-12
    )
    g2 = Grasps.from_world(Ts_world_hand, T_world_object, g.thetas_pre, g.thetas_grasp)
    assert_grasps_equal(g, g2, atol=1e-12)


def test_world_round_trip_per_grasp_object_pose() -> None:
    rng = np.random.default_rng(5)
    g = random_grasps(rng)
    Ts_world_object = random_poses(rng, 7)
    Ts_world_hand = g.to_world(Ts_world_object)
    for i in range(7):
        np.testing.assert_allclose(
            Ts_world_hand[i], compose(Ts_world_object[i], g.Ts_object_hand[i]), atol=1e-12
        )
    g2 = Grasps.from_world(Ts_world_hand, Ts_world_object, g.thetas_pre, g.thetas_grasp)
    assert_grasps_equal(g, g2, atol=1e-12)
    # Moving the object by an extra rigid motion moves the hands with it.
    T_delta = random_poses(rng, 1)[0]
    moved = g.to_world(compose(T_delta, Ts_world_object))
    np.testing.assert_allclose(compose(invert_transform(T_delta), moved), Ts_world_hand, atol=1e-12)
    with pytest.raises(ShapeError, match="T_world_object"):
        g.to_world(Ts_world_object[:3])


def test_getitem_index_slice_mask_array() -> None:
    rng = np.random.default_rng(6)
    g = random_grasps(rng)
    one = g[2]
    assert isinstance(one, Grasps) and len(one) == 1
    np.testing.assert_array_equal(one.Ts_object_hand[0], g.Ts_object_hand[2])
    np.testing.assert_array_equal(g[-1].thetas_grasp[0], g.thetas_grasp[6])
    assert len(g[1:4]) == 3
    np.testing.assert_array_equal(g[1:4].thetas_pre, g.thetas_pre[1:4])
    mask = np.array([True, False, True, False, False, False, True])
    np.testing.assert_array_equal(g[mask].thetas_pre, g.thetas_pre[[0, 2, 6]])
    idx = np.array([5, 0, 5])
    np.testing.assert_array_equal(g[idx].Ts_object_hand, g.Ts_object_hand[idx])
    with pytest.raises(IndexError):
        g[7]


def test_concat() -> None:
    rng = np.random.default_rng(7)
    a, b = random_grasps(rng, 3), random_grasps(rng, 4)
    c = Grasps.concat([a, b])
    assert len(c) == 7
    assert_grasps_equal(c[:3], a)
    assert_grasps_equal(c[3:], b)
    with pytest.raises(ShapeError, match="hand joint"):
        Grasps.concat([a, random_grasps(rng, 2, h=4)])
    with pytest.raises(ConfigError):
        Grasps.concat([])


def test_dict_round_trip() -> None:
    rng = np.random.default_rng(8)
    g = random_grasps(rng)
    d = g.as_dict()
    assert set(d) == {"Ts_object_hand", "thetas_pre", "thetas_grasp"}
    d["Ts_object_hand"][0, 0, 3] += 1.0  # a copy: the Grasps is unaffected
    assert g.Ts_object_hand[0, 0, 3] != d["Ts_object_hand"][0, 0, 3]
    assert_grasps_equal(Grasps.from_dict(g.as_dict()), g)
    with pytest.raises(DataError, match="missing keys"):
        Grasps.from_dict({"Ts_object_hand": g.Ts_object_hand, "thetas_pre": g.thetas_pre})


def test_create_rejects_bad_input() -> None:
    rng = np.random.default_rng(9)
    Ts = random_poses(rng, 3)
    th = rng.standard_normal((3, H))
    with pytest.raises(ShapeError, match="thetas_pre"):
        Grasps.create(Ts, th[:2], th)
    with pytest.raises(ShapeError, match="thetas_grasp"):
        Grasps.create(Ts, th, th[:, :4])
    with pytest.raises(ShapeError, match="Ts_object_hand"):
        Grasps.create(Ts[:, :3], th, th)
    bad = th.copy()
    bad[1, 2] = np.nan
    with pytest.raises(NonFiniteError, match="thetas_grasp"):
        Grasps.create(Ts, th, bad)
    skew = Ts.copy()
    skew[0, :3, :3] *= 1.1
    with pytest.raises(ShapeError, match="not proper rotations"):
        Grasps.create(skew, th, th)

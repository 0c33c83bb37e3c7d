"""The view-canonical object frame (`object_frame_from_cloud` with a camera position): exactly
the world-aligned frame for the reference camera; for a camera at another azimuth, a rotation
about world z that makes that camera see the object from the reference camera's azimuth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fpte.errors import PerceptionError
from fpte.grasp.grasp import Grasps
from fpte.scene.pointcloud import object_frame_from_cloud, reference_camera_xy, view_yaw
from fpte.scene.scene_config import CameraConfig


def _visible_cylinder(centre: np.ndarray, cam: np.ndarray, r: float = 0.04, n: int = 720) -> np.ndarray:
    """[M, 3] the points of a vertical cylinder's side (radius r, 0.1 m tall) facing ``cam``."""
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    z = np.linspace(0.0, 0.1, 11)
    A, Z = np.meshgrid(a, z)
    normal = np.stack([np.cos(A), np.sin(A), np.zeros_like(A)], -1).reshape(-1, 3)
    pts = centre + r * normal + np.stack([np.zeros_like(Z), np.zeros_like(Z), Z], -1).reshape(-1, 3)
    return pts[np.einsum("ij,ij->i", normal, cam - pts) > 0]


def test_reference_camera_gives_exactly_the_world_aligned_frame() -> None:
    rng = np.random.default_rng(0)
    pts = rng.normal([0.6, 0.1, 0.7], 0.03, (500, 3))
    old = object_frame_from_cloud(pts)
    np.testing.assert_array_equal(old[:3, :3], np.eye(3))
    ref = CameraConfig().pos
    assert reference_camera_xy() == ref[:2]
    for cam in (ref, (ref[0], ref[1], ref[2] - 0.3)):  # the table cells' cameras: other heights
        T = object_frame_from_cloud(pts, cam)
        assert np.array_equal(T, old)  # bit-identical
        assert view_yaw(T[:3, 3], cam) == 0.0


@pytest.mark.parametrize("cam_xy", [(0.35, 0.45), (0.6, -0.9), (-0.2, 0.05), (1.0, 0.7)])
def test_other_azimuth_is_a_rotation_about_z_by_the_azimuth_difference(cam_xy: tuple[float, float]) -> None:
    centre = np.array([0.62, 0.03, 0.62])
    cam = np.array([*cam_xy, 0.9])
    pts = _visible_cylinder(centre, cam)
    T = object_frame_from_cloud(pts, cam)
    R, c = T[:3, :3], T[:3, 3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(R[:, 2], [0, 0, 1], atol=0)  # z stays world z
    np.testing.assert_allclose(R[2], [0, 0, 1], atol=0)
    np.testing.assert_allclose(c, pts.mean(axis=0), atol=1e-12)
    rx, ry = reference_camera_xy()
    expected = math.atan2(c[1] - cam[1], c[0] - cam[0]) - math.atan2(c[1] - ry, c[0] - rx)
    yaw = math.atan2(R[1, 0], R[0, 0])
    assert math.cos(yaw - expected) == pytest.approx(1.0, abs=1e-12)
    # in the object frame the camera looks at the centroid along the reference camera's azimuth
    d_obj = R.T @ (c - cam)
    az_ref = math.atan2(c[1] - ry, c[0] - rx)
    assert math.cos(math.atan2(d_obj[1], d_obj[0]) - az_ref) == pytest.approx(1.0, abs=1e-9)


def _hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    return float(max(cKDTree(b).query(a)[0].max(), cKDTree(a).query(b)[0].max()))


def test_the_same_object_seen_from_two_azimuths_looks_the_same_in_its_frame() -> None:
    """A cylinder's visible half, seen from two cameras at the same range and height but
    different azimuths: the same cloud in the view-canonical frame, not in the world-aligned one."""
    centre = np.array([0.62, 0.0, 0.62])
    rx, ry = reference_camera_xy()
    rng_xy = math.hypot(rx - centre[0], ry - centre[1])
    view: list[np.ndarray] = []
    world: list[np.ndarray] = []
    for az in (0.0, 1.1):  # az 0: the reference camera's own side of the object
        cam = centre + np.array([rng_xy * math.cos(az), rng_xy * math.sin(az), 0.5])
        pts = _visible_cylinder(centre, cam)
        for pos, out in ((cam, view), (None, world)):
            T = object_frame_from_cloud(pts, pos)
            out.append((pts - T[:3, 3]) @ T[:3, :3])
    assert _hausdorff(*view) < 2e-3  # the two discretised rims: under a few sample spacings
    assert _hausdorff(*world) > 0.02  # world-aligned: the visible halves face different ways


def test_proposal_round_trip_through_the_view_frame() -> None:
    rng = np.random.default_rng(3)
    pts = rng.normal([0.7, -0.1, 0.65], 0.03, (300, 3))
    T_wo = object_frame_from_cloud(pts, (0.4, 0.5, 1.0))
    assert not np.allclose(T_wo[:3, :3], np.eye(3))
    q = rng.normal(size=(8, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    R = np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        1,
    )
    Ts = np.tile(np.eye(4), (8, 1, 1))
    Ts[:, :3, :3], Ts[:, :3, 3] = R, rng.normal(0, 0.1, (8, 3))
    g = Grasps.create(Ts, np.zeros((8, 16)), np.ones((8, 16)))
    Ts_world = g.to_world(T_wo)
    np.testing.assert_allclose(Ts_world[:, :3, 3], Ts[:, :3, 3] @ T_wo[:3, :3].T + T_wo[:3, 3], atol=1e-12)
    back = Grasps.from_world(Ts_world, T_wo, g.thetas_pre, g.thetas_grasp)
    np.testing.assert_allclose(back.Ts_object_hand, Ts, atol=1e-12)
    # the palm's world z axis does not depend on the yaw: "from above" means the same in both frames
    np.testing.assert_allclose(Ts_world[:, 2, :3], Ts[:, 2, :3], atol=1e-12)


def test_a_camera_right_above_the_centroid_is_refused() -> None:
    pts = np.random.default_rng(0).normal([0.6, 0.0, 0.7], 0.02, (100, 3))
    c = pts.mean(axis=0)
    with pytest.raises(PerceptionError, match="undefined"):
        object_frame_from_cloud(pts, (c[0], c[1], 1.5))

"""The heuristic's compiled kernels against its numpy stages: the fingertip IK, the cloud
contacts, and whole proposals."""

from __future__ import annotations

import numpy as np
import pytest

from fpte.grasp import HandKinematics, HeuristicConfig, propose_grasps
from fpte.grasp.fused import cloud_contacts
from fpte.grasp.geometry import ConvexRegion, estimate_normals
from fpte.grasp.stages import _cloud_contacts, _Shape, fingertip_ik
from fpte.robot import RobotModel
from fpte.robot.numba_kinematics import HAVE_NUMBA
from fpte.scene.camera import DepthCamera
from fpte.scene.pointcloud import object_frame_from_cloud
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")


@pytest.mark.parametrize("rest", [False, True])
def test_compiled_fingertip_ik_equals_the_numpy_iteration(
    robot: RobotModel, hand: HandKinematics, rest: bool
) -> None:
    """Same problems, same iterations: thetas and residuals agree to round-off, inactive
    fingers keep their start joints, the null-space pull included."""
    rng = np.random.default_rng(1)
    A, B = robot.n_arm, 96
    lo, hi = robot.joint_limits[0][A:], robot.joint_limits[1][A:]
    mid = 0.5 * (lo + hi)
    goal = np.clip(mid + rng.uniform(-0.6, 0.6, size=(B, robot.n_hand)), lo, hi)
    targets, _ = hand.forward(goal)
    targets = targets + rng.normal(0.0, 0.01, size=targets.shape)  # some out of reach
    start = np.tile(np.clip(robot.theta_open, lo, hi), (B, 1))
    active = rng.random((B, hand.n_tips)) < 0.8
    kw = dict(iterations=40, theta_rest=mid if rest else None)
    th_n, r_n = fingertip_ik(hand, start, targets, active, **kw)
    th_c, r_c = fingertip_ik(hand, start, targets, active, compiled=True, **kw)
    np.testing.assert_allclose(th_c, th_n, atol=1e-9)
    np.testing.assert_allclose(r_c, r_n, atol=1e-9)
    assert np.all(r_c[~active] == 0.0)
    assert np.median(r_c[active]) < 0.02  # the problems are mostly solvable


def test_compiled_cloud_contacts_equal_the_numpy_tables() -> None:
    """Random lines through a noisy sphere cloud: the same points are found, at the same t."""
    rng = np.random.default_rng(2)
    d = rng.normal(size=(1500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = 0.04 * d + rng.normal(0.0, 0.001, size=d.shape)
    nrm = estimate_normals(pts, 16, np.zeros(3))
    shape = _Shape(points=pts, normals=nrm, region=ConvexRegion.from_points(pts))
    M, F = 300, 4
    z = rng.normal(size=(M, 3))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    a = rng.uniform(-0.05, 0.05, size=(M, F, 3)) - 0.1 * z[:, None, :]
    side = np.array([-1.0, 1.0, 1.0, 1.0])
    c0, n0 = np.zeros((M, F, 3)), np.zeros((M, F, 3))
    ref = _cloud_contacts(shape, a, z, side, 0.006, c0, n0)
    got = cloud_contacts(pts, nrm, a, z, side, 0.006, c0, n0)
    assert 0.1 < ref[2].mean() < 0.9  # lines that hit and lines that miss
    np.testing.assert_array_equal(got[2], ref[2])
    np.testing.assert_allclose(got[0], ref[0], atol=1e-12)
    np.testing.assert_allclose(got[1], ref[1], atol=1e-12)


@pytest.mark.parametrize("name", ["box_01", "mug_02"])
def test_compiled_proposals_equal_the_numpy_proposals(robot: RobotModel, name: str) -> None:
    scene = build_scene(SceneConfig(objects=(ObjectPlacement(name, xy=(0.62, 0.0), yaw=0.3),)))
    pts = DepthCamera(scene).observe(scene.new_data()).points_world
    T_wo = object_frame_from_cloud(pts)
    out = [
        propose_grasps(pts, T_wo, robot, HeuristicConfig(n_grasps=24, seed=3, compiled=c), scene.table_top_z)
        for c in (True, False)
    ]
    assert len(out[0]) == len(out[1]) > 0
    np.testing.assert_allclose(out[0].Ts_object_hand, out[1].Ts_object_hand, atol=1e-9)
    np.testing.assert_allclose(out[0].thetas_pre, out[1].thetas_pre, atol=1e-9)
    np.testing.assert_allclose(out[0].thetas_grasp, out[1].thetas_grasp, atol=1e-9)


def test_compiled_clip_lines_equal_the_numpy_tables() -> None:
    """Random lines against a random convex hull, in any batch shape: the same hits, entry
    and exit parameters and facet normals."""
    rng = np.random.default_rng(3)
    region = ConvexRegion.from_points(rng.normal(0.0, 0.03, size=(300, 3)))
    a = rng.uniform(-0.08, 0.08, size=(40, 5, 3))
    d = rng.normal(size=(40, 5, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    ref = region.clip_lines(a, d)
    got = region.clip_lines(a, d, compiled=True)
    assert 0.1 < ref[0].mean() < 0.9
    np.testing.assert_array_equal(got[0], ref[0])
    for g, r in zip(got[1:], ref[1:], strict=True):
        assert g.shape == r.shape
        np.testing.assert_allclose(g[ref[0]], r[ref[0]], atol=1e-12)

"""The viewer's geometry comes from the compiled MJCF: hands drawn at palm poses sit exactly where
the whole robot's FK puts them; primitive meshes have the geoms' sizes; score colours ramp."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from fpte.robot import BatchKinematics, RobotModel
from fpte.scene.geom_mesh import geom_mesh, merge_meshes
from fpte.viewer import colors
from fpte.viewer.robot_geometry import RobotGeometry


@pytest.fixture(scope="module")
def geo() -> RobotGeometry:
    return RobotGeometry(RobotModel.lbr4_allegro())


def test_hands_at_palm_poses_match_whole_robot_fk(geo: RobotGeometry) -> None:
    robot = geo.robot
    rng = np.random.default_rng(0)
    lo, hi = robot.joint_limits
    qs = rng.uniform(lo, hi, (5, robot.n_joints))
    T_wb = np.eye(4)
    T_wb[:3, 3] = [0.1, -0.2, 0.6]
    Ts_wp = BatchKinematics(robot, T_wb).forward(qs).Ts_world_palm
    hands = geo.hand_geom_poses(Ts_wp, qs[:, robot.n_arm :])
    for q, h in zip(qs, hands, strict=True):
        full = geo.geom_poses(q, T_wb)
        np.testing.assert_allclose(h, full[np.isin(geo.geoms, geo.hand_geoms)], atol=1e-9)
    assert 0 < len(geo.hand_geoms) < len(geo.geoms)


def test_collision_spheres_follow_the_links(geo: RobotGeometry) -> None:
    q = geo.robot.q_home.copy()
    c0, r = geo.sphere_centers(q, np.eye(4))
    q[0] += np.pi / 2  # the first joint turns everything above it about the base z axis
    c1, _ = geo.sphere_centers(q, np.eye(4))
    assert len(c0) == len(r) == len(geo.robot.collision_spheres)
    np.testing.assert_allclose(
        np.linalg.norm(c0[:, :2], axis=1), np.linalg.norm(c1[:, :2], axis=1), atol=1e-6
    )
    np.testing.assert_allclose(c0[:, 2], c1[:, 2], atol=1e-9)
    assert np.abs(c1 - c0).max() > 0.1


def test_primitive_meshes_have_the_geom_sizes(geo: RobotGeometry) -> None:
    m = geo.model
    for g in geo.geoms:
        v = geom_mesh(m, int(g)).vertices
        size, t = m.geom_size[g], int(m.geom_type[g])
        if t == int(mujoco.mjtGeom.mjGEOM_BOX):
            np.testing.assert_allclose(v.max(0), size, atol=1e-9)
        elif t == int(mujoco.mjtGeom.mjGEOM_CAPSULE):
            assert v[:, 2].max() == pytest.approx(size[0] + size[1], abs=1e-6)
            assert np.linalg.norm(v[:, :2], axis=1).max() == pytest.approx(size[0], rel=1e-6)
    merged = merge_meshes([geom_mesh(m, int(g)) for g in geo.geoms[:3]])
    assert merged.faces.max() == len(merged.vertices) - 1


def test_score_colours() -> None:
    c = colors.score_colors(np.array([0.0, 0.5, 1.0, np.nan]))
    assert tuple(c[0]) == colors.NEGATIVE and tuple(c[2]) == colors.POSITIVE and tuple(c[3]) == colors.UNKNOWN
    ramp = colors.score_colors(np.linspace(0, 1, 11)).astype(int)
    assert np.all(np.diff(ramp[:, 0] - ramp[:, 1]) < 0)  # from red toward green all the way
    np.testing.assert_array_equal(
        colors.label_colors(np.array([True, False])), [colors.POSITIVE, colors.NEGATIVE]
    )


def test_without_viser_the_viewer_says_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from fpte.errors import ViewerError
    from fpte.viewer.server import start_server

    monkeypatch.setitem(sys.modules, "viser", None)  # makes `import viser` fail
    with pytest.raises(ViewerError, match=r"fpte\[viewer\]"):
        start_server("127.0.0.1", 8080)

"""The assembled scene and its depth camera."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import trimesh

from fpte.errors import PerceptionError, SceneError
from fpte.scene.camera import DepthCamera
from fpte.scene.objects import load_mesh_object
from fpte.scene.pointcloud import object_frame_from_cloud
from fpte.scene.scene import Scene, build_scene
from fpte.scene.scene_config import (
    ObjectPlacement,
    SceneConfig,
    TableConfig,
    shelf_obstacles,
)


@pytest.fixture(scope="module")
def scene() -> Scene:
    return build_scene(SceneConfig(objects=(ObjectPlacement("mug_01"),), seed=3))


def test_seeded_placement_is_reproducible_and_in_region() -> None:
    a = build_scene(SceneConfig(objects=(ObjectPlacement("can_01"), ObjectPlacement("box_02")), seed=7))
    b = build_scene(SceneConfig(objects=(ObjectPlacement("can_01"), ObjectPlacement("box_02")), seed=7))
    c = build_scene(SceneConfig(objects=(ObjectPlacement("can_01"), ObjectPlacement("box_02")), seed=8))
    np.testing.assert_array_equal(a.qpos_init, b.qpos_init)
    assert not np.allclose(a.qpos_init[a.object_qadr], c.qpos_init[c.object_qadr])
    p = a.config.placement
    for i in range(2):
        x, y, z = a.qpos_init[a.object_qadr[i] : a.object_qadr[i] + 3]
        assert p.x_range[0] - 0.01 <= x <= p.x_range[1] + 0.01
        assert p.y_range[0] - 0.01 <= y <= p.y_range[1] + 0.01
        assert z > a.table_top_z


def test_object_off_table_is_an_error() -> None:
    with pytest.raises(SceneError, match="off the table"):
        build_scene(SceneConfig(objects=(ObjectPlacement("box_01", xy=(1.3, 0.0)),)))
    with pytest.raises(SceneError, match="no built-in object"):
        build_scene(SceneConfig(objects=(ObjectPlacement("no_such_thing"),)))


def test_objects_rest_in_full_scene_with_table_and_shelf(tmp_path) -> None:
    """Objects (built-in and an imported mesh) in the full scene stay put for 2 s."""
    mesh = trimesh.creation.annulus(r_min=0.02, r_max=0.04, height=0.06)
    path = tmp_path / "ring.obj"
    mesh.export(path)
    user = {"ring": load_mesh_object(path)}
    table = TableConfig()
    cfg = SceneConfig(
        objects=(
            ObjectPlacement("bottle_01", xy=(0.55, -0.15)),
            ObjectPlacement("ring", xy=(0.7, 0.15)),
            ObjectPlacement("sphere_01", xy=(0.6, 0.0)),
        ),
        obstacles=shelf_obstacles(table, center_xy=(0.66, 0.0), inner_size=(0.4, 0.6, 0.4)),
        table=table,
    )
    sc = build_scene(cfg, user_objects=user)
    d = sc.new_data()
    start = np.array([d.xpos[b].copy() for b in sc.object_body_ids])
    for _ in range(1000):
        mujoco.mj_step(sc.model, d)
    end = np.array([d.xpos[b] for b in sc.object_body_ids])
    assert np.all(np.isfinite(end))
    assert np.max(np.linalg.norm(end - start, axis=1)) < 0.01
    assert len(sc.obstacle_geoms) == 4


def test_point_cloud_lies_on_the_object(scene: Scene) -> None:
    d = scene.new_data()
    cam = DepthCamera(scene)
    obs = cam.observe(d, n_points=1024, rng=np.random.default_rng(0))
    assert obs.points_world.shape == (1024, 3)
    assert obs.n_visible > 100
    # every point is on an object geom: a ray from just outside along the view ray hits it
    T = obs.T_world_camera
    cam_pos = T[:3, 3]
    geomid = np.zeros(1, np.int32)
    for p in obs.points_world[::64]:
        v = p - cam_pos
        dist = mujoco.mj_ray(scene.model, d, cam_pos, v / np.linalg.norm(v), None, 1, -1, geomid)
        assert abs(dist - np.linalg.norm(v)) < 1e-6
        assert geomid[0] in scene.object_geoms[0]
    # camera frame and world frame agree
    back = obs.points_camera @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(back, obs.points_world, atol=1e-9)
    assert np.all(obs.points_camera[:, 2] > 0)  # OpenCV: in front of the camera
    # the object frame sits near the object, z up
    T_wo = object_frame_from_cloud(obs.points_world)
    assert np.linalg.norm(T_wo[:2, 3] - d.xpos[scene.object_body_ids[0]][:2]) < 0.05
    np.testing.assert_allclose(T_wo[:3, 2], [0, 0, 1])


def test_depth_noise_and_hidden_object(scene: Scene) -> None:
    d = scene.new_data()
    cam = DepthCamera(scene)
    clean = cam.observe(d, n_points=None)
    noisy = cam.observe(d, n_points=None, depth_noise_std=0.003, rng=np.random.default_rng(1))
    diff = np.linalg.norm(noisy.points_camera - clean.points_camera, axis=1)
    assert 0.0005 < np.median(diff) < 0.01
    # move the object under the table: nothing to see
    d.qpos[scene.object_qadr[0] + 2] = 0.1
    mujoco.mj_forward(scene.model, d)
    with pytest.raises(PerceptionError, match="not visible"):
        cam.observe(d)


def test_depth_matches_rendered_depth_buffer(scene: Scene) -> None:
    try:
        renderer = mujoco.Renderer(scene.model, height=60, width=80)
    except Exception as exc:  # pragma: no cover - no GL on this machine
        pytest.skip(f"no offscreen GL: {exc}")
    from dataclasses import replace

    from fpte.scene.scene_config import CameraConfig

    small = replace(scene.config, camera=CameraConfig(width=80, height=60))
    sc = build_scene(small)
    d = sc.new_data()
    depth, _, _ = DepthCamera(sc).depth_and_segmentation(d)
    renderer = mujoco.Renderer(sc.model, height=60, width=80)
    renderer.enable_depth_rendering()
    renderer.update_scene(d, camera="depth_cam")
    gl = renderer.render()
    renderer.close()
    hit = depth > 0
    assert hit.mean() > 0.5
    # the rendered buffer agrees away from silhouette edges
    err = np.abs(gl[hit] - depth[hit])
    assert np.median(err) < 1e-3

"""`observe_scene` with the view-canonical object frame: bit-identical to the world-aligned
frame for the reference camera (the data generator's), turned about z for another camera."""

from __future__ import annotations

import dataclasses

import numpy as np

from fpte.bps import BasisPointSet, BpsConfig
from fpte.pipeline import observe_scene
from fpte.robot import RobotModel
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import CameraConfig, ObjectPlacement, SceneConfig


def test_view_frame_in_simulated_observations(robot: RobotModel) -> None:
    basis = BasisPointSet.from_config(BpsConfig())
    cfg = SceneConfig(objects=(ObjectPlacement("box_01", xy=(0.62, 0.0), yaw=0.3),), settle_time=0.1)
    ref = build_scene(cfg, robot=robot)
    a = observe_scene(ref, ref.new_data(), basis, rng=np.random.default_rng(1), view_canonical=True)
    b = observe_scene(ref, ref.new_data(), basis, rng=np.random.default_rng(1), view_canonical=False)
    assert np.array_equal(a.T_world_object, b.T_world_object)
    assert np.array_equal(a.T_world_object[:3, :3], np.eye(3))
    assert np.array_equal(a.cloud_object, b.cloud_object) and np.array_equal(a.bps, b.bps)
    side = build_scene(dataclasses.replace(cfg, camera=CameraConfig(pos=(0.3, 0.5, 1.0))), robot=robot)
    c = observe_scene(side, side.new_data(), basis, rng=np.random.default_rng(1), view_canonical=True)
    R = c.T_world_object[:3, :3]
    ctr = c.T_world_object[:3, 3]
    yaw = np.arctan2(R[1, 0], R[0, 0])
    want = np.arctan2(ctr[1] - 0.5, ctr[0] - 0.3) - np.arctan2(ctr[1], ctr[0] - 1.25)
    assert np.cos(yaw - want) > 1 - 1e-12 and abs(yaw) > 0.5
    # the cloud in the object frame is the world cloud turned back: T_wo maps it onto the world cloud
    np.testing.assert_allclose(c.cloud_object @ R.T + ctr, c.points_world, atol=1e-12)

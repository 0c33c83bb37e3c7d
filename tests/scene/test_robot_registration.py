"""The believed camera pose refined against the robot's own pixels (`fpte.scene.robot_registration`)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fpte.errors import ConfigError
from fpte.scene.camera import CAMERA_REFINES, DepthCamera, refinement
from fpte.scene.randomization import NO_NOISE, draw_camera
from fpte.scene.robot_registration import RobotRegistration, register_to_robot
from fpte.scene.scene import Scene, build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig


@pytest.fixture(scope="module")
def scene() -> Scene:
    return build_scene(SceneConfig(objects=(ObjectPlacement("mug_01", xy=(0.62, 0.0)),), seed=3))


def _shape(n: int = 3000) -> np.ndarray:
    """An asymmetric cloud: a box face, a cylinder and an offset ball (nothing slides along it)."""
    rng = np.random.default_rng(0)
    box = np.column_stack([rng.uniform(0, 0.2, n // 3), rng.uniform(0, 0.1, n // 3), np.zeros(n // 3)])
    a = rng.uniform(0, 2 * np.pi, n // 3)
    cyl = np.column_stack([0.3 + 0.05 * np.cos(a), 0.05 * np.sin(a), rng.uniform(0, 0.3, n // 3)])
    b = rng.standard_normal((n // 3, 3))
    ball = np.array([0.1, 0.25, 0.15]) + 0.04 * b / np.linalg.norm(b, axis=1, keepdims=True)
    return np.concatenate([box, cyl, ball]) + np.array([0.5, -0.1, 0.6])


def _error(o: object) -> float:
    T, Tt, p = o.T_world_camera, o.T_world_camera_true, o.points_camera  # type: ignore[attr-defined]
    return float(np.linalg.norm(((p @ T[:3, :3].T + T[:3, 3]) - (p @ Tt[:3, :3].T + Tt[:3, 3])).mean(axis=0)))


def test_icp_recovers_a_small_rigid_error() -> None:
    model = _shape()
    T_true = np.eye(4)
    T_true[:3, 3] = (0.0, 0.0, 1.2)
    err = np.eye(4)
    err[:3, :3] = Rotation.from_rotvec(np.radians([0.4, -0.6, 1.0])).as_matrix()
    err[:3, 3] = (0.004, -0.003, 0.002)
    T_bel = T_true @ err
    seen_cam = (model - T_true[:3, 3]) @ T_true[:3, :3]  # what the camera measured
    T_fix, fit = register_to_robot(T_bel, seen_cam, model)
    assert fit.applied and fit.rms_m < 1e-4 and fit.n_points > 2000
    np.testing.assert_allclose(T_fix, T_true, atol=1e-4)


def test_it_declines_what_is_no_calibration_error() -> None:
    model = _shape()
    T = np.eye(4)
    far = model - T[:3, 3] + np.array([0.0, 0.0, 0.4])  # 40 cm off: nothing pairs
    T_fix, fit = register_to_robot(T, far, model)
    assert not fit.applied and "pixels near the robot" in fit.reason
    np.testing.assert_array_equal(T_fix, T)
    T_fix, fit = register_to_robot(T, model, model[:10])
    assert not fit.applied and "model points" in fit.reason
    np.testing.assert_array_equal(T_fix, T)
    with pytest.raises(ConfigError):
        RobotRegistration(near_m=0.0)
    with pytest.raises(ConfigError):
        refinement("icp")
    assert CAMERA_REFINES == ("none", "table", "robot")


def test_the_robot_fixes_what_the_table_cannot(scene: Scene) -> None:
    """A calibration error mostly about the vertical (which leaves a horizontal table as it is):
    the table fit keeps most of the cloud's error, the robot's pixels remove it. With every
    sensor error of a drawn camera, each refinement still improves on the one before."""
    cam, d = DepthCamera(scene), scene.new_data()
    noise = replace(
        NO_NOISE,
        calibration_rotation=tuple(np.radians([0.2, 0.9, 0.3])),  # camera frame: y is mostly vertical here
        calibration_translation=(0.004, -0.003, 0.002),
    )
    obs = {r: cam.observe(d, n_points=None, noise=noise, **refinement(r)) for r in CAMERA_REFINES}  # type: ignore[arg-type]
    e = {r: _error(o) for r, o in obs.items()}
    assert e["none"] > 0.008 and e["table"] > 0.5 * e["none"]
    # what stays is the pixel grid's (a pixel is 3-4 mm on the robot; point-to-point pairs)
    assert e["robot"] < 0.0025 and e["robot"] < 0.25 * e["none"]
    fit = obs["robot"].robot_fit
    assert fit is not None and fit.applied and fit.rms_m < 0.002 and fit.n_points > 1000
    drawn = replace(
        draw_camera(np.random.default_rng(11)), calibration_rotation=tuple(np.radians([0.6, -0.8, 0.4]))
    )
    e = {
        r: _error(cam.observe(d, n_points=None, rng=np.random.default_rng(3), noise=drawn, **refinement(r)))  # type: ignore[arg-type]
        for r in CAMERA_REFINES
    }
    assert e["robot"] < e["table"] < e["none"] and e["robot"] < 0.004

"""Grasp execution in physics: outcomes a wrong implementation would get wrong."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from fpte.errors import FpteError, TrajectoryError
from fpte.grasp.scripted import scripted_top_down
from fpte.robot import BatchKinematics
from fpte.scene.scene import Scene, build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig
from fpte.sim.execution import GraspExecutor, smoothstep_cubic


@pytest.fixture(scope="module")
def scene() -> Scene:
    return build_scene(SceneConfig(objects=(ObjectPlacement("box_01", xy=(0.62, 0.0), yaw=0.0),)))


@pytest.fixture(scope="module")
def kin(scene: Scene) -> BatchKinematics:
    return BatchKinematics(scene.robot, scene.T_world_base)


def _center(scene: Scene) -> np.ndarray:
    return scene.new_data().xpos[scene.object_body_ids[0]].copy()


def test_top_down_grasp_lifts_and_closing_above_fails(scene: Scene, kin: BatchKinematics) -> None:
    c = _center(scene)
    good = scripted_top_down(kin, scene.robot.q_home, c)
    high = scripted_top_down(kin, scene.robot.q_home, c, height_offset=0.05)
    res = GraspExecutor(scene).execute(
        np.stack([good.trajectory, high.trajectory]),
        good.traj_dt,
        np.stack([good.theta_grasp, high.theta_grasp]),
    )
    assert not res.diverged.any()
    assert res.success.tolist() == [True, False]
    assert res.object_rise[0] >= 0.10  # lifted at least 10 cm and held
    assert res.object_in_hand[0]
    assert abs(res.object_rise[1]) < 0.01  # closing in the air leaves the box on the table
    assert not res.object_in_hand[1]
    assert not res.unintended_contact.any()
    assert res.tracking_error.max() < 0.02


def _sweep_through(kin: BatchKinematics, scene: Scene, c: np.ndarray) -> np.ndarray:
    """Pre-grasp 12 cm beside the box, then the hand sweeps sideways through it."""
    a = scripted_top_down(kin, scene.robot.q_home, c - [0.0, 0.12, 0.0])
    b = scripted_top_down(kin, a.trajectory[-1], c + [0.0, 0.10, 0.0])
    return np.concatenate([a.trajectory, b.trajectory[1:]])


def test_arm_driven_through_object_is_unintended_contact(scene: Scene, kin: BatchKinematics) -> None:
    c = _center(scene)
    sweep = _sweep_through(kin, scene, c)
    good = scripted_top_down(kin, scene.robot.q_home, c)
    T = len(sweep)
    pad = np.concatenate([good.trajectory, np.repeat(good.trajectory[-1:], T - len(good.trajectory), 0)])
    res = GraspExecutor(scene).execute(np.stack([sweep, pad]), good.traj_dt, np.stack([good.theta_grasp] * 2))
    assert res.unintended_contact.tolist() == [True, False]
    assert res.max_penetration[0] > 0.0
    assert not res.diverged.any()


def test_diverged_simulation_is_reported_not_success(scene: Scene, kin: BatchKinematics) -> None:
    model = copy.copy(scene.model)
    model.opt.gravity[:] = (1e6, 0.0, 0.0)  # an absurd force field: the object shoots away
    bad = dataclasses.replace(scene, model=model)
    c = _center(scene)
    g = scripted_top_down(kin, scene.robot.q_home, c)
    res = GraspExecutor(bad).execute(g.trajectory[None], g.traj_dt, g.theta_grasp[None])
    assert res.diverged[0]
    assert not res.success[0]
    assert np.isnan(res.object_rise[0])
    assert res.diverged_reason[0]
    q0 = scene.qpos_init.copy()
    q0[scene.object_qadr[0] + 3] = np.nan
    with pytest.raises(TrajectoryError, match="qpos_start"):
        GraspExecutor(scene).execute(g.trajectory[None], g.traj_dt, g.theta_grasp[None], qpos_start=q0)


def test_cubic_close_spline() -> None:
    s = np.linspace(0, 1, 11)
    y = smoothstep_cubic(s)
    assert y[0] == 0.0 and y[-1] == 1.0
    assert np.all(np.diff(y) >= 0)
    np.testing.assert_allclose(smoothstep_cubic(np.array([0.5])), [0.5])
    # zero end slopes
    h = 1e-6
    assert abs(smoothstep_cubic(np.array([h]))[0] / h) < 1e-5


def test_bad_trajectories(scene: Scene) -> None:
    ex = GraspExecutor(scene)
    J, H = scene.robot.n_joints, scene.robot.n_hand
    q = np.tile(scene.robot.q_home, (1, 5, 1))
    th = np.tile(scene.robot.theta_open, (1, 1))
    with pytest.raises(TrajectoryError, match=r"\[K, T, J"):
        ex.execute(q[:, :, :-1], 0.1, th)
    with pytest.raises(TrajectoryError, match="thetas_grasp"):
        ex.execute(q, 0.1, th[:, :-1])
    q_nan = q.copy()
    q_nan[0, 2, 3] = np.nan
    with pytest.raises(TrajectoryError, match="finite"):
        ex.execute(q_nan, 0.1, th)
    q_lim = q.copy()
    q_lim[0, 3, 1] = 3.0  # beyond +-120 degrees
    with pytest.raises(TrajectoryError, match="outside"):
        ex.execute(q_lim, 0.1, th)
    with pytest.raises(FpteError):
        ex.execute(q, -1.0, th)
    assert J == q.shape[2] and H == th.shape[1]


def test_pressing_into_table_or_pushing_over_is_not_success(scene: Scene, kin: BatchKinematics) -> None:
    c = _center(scene)
    r = scene.robot
    # pressing: the pre-grasp is 6 cm too low, the open hand presses onto the box and the table
    # and does not close; then the lift takes nothing with it
    press = scripted_top_down(kin, r.q_home, c, height_offset=-0.06).trajectory
    push = _sweep_through(kin, scene, c)  # pushing the box over / away
    T = max(len(press), len(push))
    pad = lambda q: np.concatenate([q, np.repeat(q[-1:], T - len(q), 0)])  # noqa: E731
    theta_g = np.stack([press[-1, r.n_arm :], scripted_top_down(kin, r.q_home, c).theta_grasp])
    res = GraspExecutor(scene).execute(np.stack([pad(press), pad(push)]), 1.0 / 19, theta_g)
    touched = res.unintended_contact | res.robot_table_contact_approach
    assert touched.all()
    assert not res.success.any()
    assert np.all(np.nan_to_num(res.object_rise, nan=0.0) < 0.05)

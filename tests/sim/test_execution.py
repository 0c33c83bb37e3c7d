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
from fpte.sim.execution import ExecutionConfig, GraspExecutor, smoothstep_cubic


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


def test_a_copy_whose_state_turns_nan_is_diverged_and_the_others_go_on(
    scene: Scene, kin: BatchKinematics
) -> None:
    """NaN in one copy's state (what a blow-up leaves when MuJoCo does not reset it) marks that
    copy diverged, with a NaN terminal palm pose, and leaves its neighbour's outcome alone."""
    c = _center(scene)
    g = scripted_top_down(kin, scene.robot.q_home, c)
    qs, th = np.stack([g.trajectory] * 2), np.stack([g.theta_grasp] * 2)
    ex = GraspExecutor(scene)
    clean = ex.execute(qs, g.traj_dt, th)

    class Poisoned:  # the real batch, with copy 0's state set to NaN after its 10th step
        def __init__(self, batch: object) -> None:
            self._b, self._n = batch, 0

        def __getattr__(self, name: str) -> object:
            return getattr(self._b, name)

        def step(self, ids: np.ndarray, nstep: int) -> None:
            self._b.step(ids=ids, nstep=nstep)  # type: ignore[attr-defined]
            self._n += 1
            if self._n == 10:
                self._b.bind("qpos")[0] = np.nan  # type: ignore[attr-defined]

    real = ex._batch_for(2)
    ex._batch_for = lambda K: Poisoned(real)  # type: ignore[method-assign]
    res = ex.execute(qs, g.traj_dt, th)
    assert res.diverged.tolist() == [True, False] and not res.success[0]
    assert np.isnan(res.Ts_world_palm_terminal[0]).all() and np.isnan(res.object_rise[0])
    assert res.success[1] == clean.success[1] and res.object_rise[1] == clean.object_rise[1]
    np.testing.assert_array_equal(res.Ts_world_palm_terminal[1], clean.Ts_world_palm_terminal[1])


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
    assert np.nan_to_num(res.object_rise[0], nan=0.0) < 0.05  # the pressed box stays on the table


def _pad(q: np.ndarray, T: int) -> np.ndarray:
    """q [t, J] -> [T, J], the last waypoint repeated (as planners pad short trajectories)."""
    return np.concatenate([q, np.repeat(q[-1:], T - len(q), 0)])


def _good_high_sweep(kin: BatchKinematics, scene: Scene) -> tuple[list[np.ndarray], np.ndarray, float]:
    """A good top-down grasp, the same closed 5 cm higher, a sweep through the box."""
    c = _center(scene)
    good = scripted_top_down(kin, scene.robot.q_home, c)
    high = scripted_top_down(kin, scene.robot.q_home, c, height_offset=0.05)
    sweep = _sweep_through(kin, scene, c)
    return [good.trajectory, high.trajectory, sweep], np.stack([good.theta_grasp] * 3), good.traj_dt


def test_each_copy_runs_on_its_own_clock(scene: Scene, kin: BatchKinematics) -> None:
    # in a batch, copy k's outcome is the one it has alone: its approach ends at its own last
    # moving waypoint, however long the others' (or its own padding) are
    trajs, thetas, dt = _good_high_sweep(kin, scene)
    T = len(trajs[2]) + 60  # the good grasp gets ~80 repeated final waypoints
    ex = GraspExecutor(scene)
    res = ex.execute(np.stack([_pad(q, T) for q in trajs]), dt, thetas)
    assert res.success.tolist() == [True, False, False]
    for k, q in enumerate(trajs):
        alone = ex.execute(q[None], dt, thetas[k : k + 1])  # unpadded, one copy (a reused batch)
        assert alone.success[0] == res.success[k]
        np.testing.assert_allclose(alone.object_rise[0], res.object_rise[k], atol=1e-6)
        np.testing.assert_allclose(alone.q_terminal[0], res.q_terminal[k], atol=1e-9)
        assert alone.sim_steps[0] == res.sim_steps[k]
    assert res.sim_steps[0] < res.sim_steps[2]  # the padding cost nothing


def test_early_stop_keeps_labels_and_saves_steps(scene: Scene, kin: BatchKinematics) -> None:
    trajs, thetas, dt = _good_high_sweep(kin, scene)
    qs = np.stack([_pad(q, len(trajs[2])) for q in trajs])
    on = GraspExecutor(scene).execute(qs, dt, thetas)
    off = GraspExecutor(scene, ExecutionConfig(early_stop=False)).execute(qs, dt, thetas)
    assert off.success.tolist() == [True, False, False]
    assert on.success.tolist() == off.success.tolist()
    assert on.diverged.tolist() == off.diverged.tolist() == [False] * 3
    assert on.sim_steps[0] == off.sim_steps[0]  # the success ran to the end
    assert on.object_rise[0] == off.object_rise[0]
    # closing in the air touches nothing: stopped before the lift, the box untouched
    assert on.sim_steps[1] < off.sim_steps[1]
    assert not on.object_in_hand[1] and abs(on.object_rise[1]) < 0.01
    assert np.all(on.sim_steps <= off.sim_steps)


def test_start_index_skips_free_space(scene: Scene, kin: BatchKinematics) -> None:
    g = scripted_top_down(kin, scene.robot.q_home, _center(scene))
    qs, th = np.stack([g.trajectory] * 2), np.stack([g.theta_grasp] * 2)
    ex = GraspExecutor(scene)
    full = ex.execute(qs, g.traj_dt, th, approach_only=True)
    # waypoint 10: halfway from home to the hover pose, far from the table and the box
    part = ex.execute(qs, g.traj_dt, th, approach_only=True, start_index=np.array([0, 10]))
    np.testing.assert_array_equal(part.q_terminal[0], full.q_terminal[0])  # start 0 = default
    p_full, p_part = full.Ts_world_palm_terminal[:, :3, 3], part.Ts_world_palm_terminal[:, :3, 3]
    assert np.linalg.norm(p_part[1] - p_full[1]) < 1e-3
    assert part.sim_steps[1] < part.sim_steps[0] == full.sim_steps[0]
    assert not part.unintended_contact.any() and part.tracking_error.max() < 0.02
    T = qs.shape[1]
    for bad in (np.array([0]), np.array([0, T]), np.array([-1, 0]), np.array([0.0, 10.0])):
        with pytest.raises(TrajectoryError, match="start_index"):
            ex.execute(qs, g.traj_dt, th, start_index=bad)


def test_sim_steps_count(scene: Scene) -> None:
    r = scene.robot
    # arm joint 0 turns 0.1 rad over 10 waypoints 0.04 s apart (100 ticks of 4 ms), then 20
    # repeated final waypoints; a copy that does not move; the hand stays open in free space
    move = np.tile(r.q_home, (31, 1))
    move[:11, 0] += np.linspace(0.0, 0.1, 11)
    move[11:, 0] += 0.1
    qs = np.stack([move, move, np.tile(r.q_home, (31, 1))])
    th = np.tile(r.q_home[r.n_arm :], (3, 1))
    cfg = ExecutionConfig(close_time=0.4, settle_after_close=0.2, early_stop=False)
    ex = GraspExecutor(scene, cfg)
    assert ex.substeps == 2  # timestep 2 ms, control 4 ms
    start = np.array([0, 4, 0])
    # ticks: approach 100 / 60 / 0, settle 50, close 100, settle 50, stiffen 25, lift 200, hold 150,
    # disturb 6 directions x 125 ticks (0.5 s / 4 ms)
    res = ex.execute(qs, 0.04, th, start_index=start)
    assert res.sim_steps.tolist() == [2850, 2770, 2650]
    assert not res.success.any()
    assert res.physics_s > 0.0  # the time inside MuJoCo's step is measured
    res = ex.execute(qs, 0.04, th, start_index=start, approach_only=True)
    assert res.sim_steps.tolist() == [300, 220, 100]
    # early stop: the hand touches nothing after stiffening, so no lift and no hold
    on = GraspExecutor(scene, dataclasses.replace(cfg, early_stop=True))
    assert on.execute(qs, 0.04, th, start_index=start).sim_steps.tolist() == [650, 570, 450]

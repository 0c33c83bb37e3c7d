"""What the success test accepts, in physics: each test states the physical reason.

The old test (object 10 cm up and touching the hand after the hold) accepted an object riding
on the palm; each negative case below asserts that the old test *would* have passed where that
is the point, so the new criteria are what rejects it.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from fpte.grasp.scripted import scripted_top_down
from fpte.robot import BatchKinematics
from fpte.robot.ik import IkConfig, solve_palm_ik
from fpte.scene.objects import ObjectSpec
from fpte.scene.objects import procedural as P
from fpte.scene.scene import Scene, build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig
from fpte.sim.execution import ExecutionConfig, ExecutionResult, GraspExecutor
from fpte.sim.materials import HandMaterials

G = 9.81


def _scene(spec: ObjectSpec) -> Scene:
    cfg = SceneConfig(objects=(ObjectPlacement(spec.name, xy=(0.62, 0.0), yaw=0.0),))
    return build_scene(cfg, user_objects={spec.name: spec})


def _top_down(scene: Scene) -> ExecutionResult:
    kin = BatchKinematics(scene.robot, scene.T_world_base)
    c = scene.new_data().xpos[scene.object_body_ids[0]].copy()
    g = scripted_top_down(kin, scene.robot.q_home, c)
    return GraspExecutor(scene).execute(g.trajectory[None], g.traj_dt, g.theta_grasp[None])


def test_object_on_open_palm_without_fingers_is_not_success() -> None:
    """A palm pushes, it does not hold: an object lying on a palm that faces up is carried up
    by the lift (so the old 'risen and touching' test passes), but nothing opposes the palm,
    and any pull away from it or a tilt loses it. No finger touches it: not a grasp."""
    spec = dataclasses.replace(P.box("palm_box", (0.05, 0.05, 0.03)), explicit_mass=0.1)
    scene = _scene(spec)
    r = scene.robot
    kin = BatchKinematics(r, scene.T_world_base)
    T = np.eye(4)  # palm normal (hand x) up, fingers (hand z) away from the robot
    T[:3, :3] = np.stack([[0, 0, 1.0], [0, -1.0, 0], [1.0, 0, 0]], axis=1)
    T[:3, 3] = [0.45, 0.0, 0.8]
    theta_open = np.zeros((1, r.n_hand))
    theta_open[0, 12] = 0.3  # thumb rotated to its lower limit region, away from the palm face
    theta_open = np.clip(theta_open, *(lim[r.n_arm :] for lim in r.joint_limits))
    q = solve_palm_ik(kin, T[None], theta_open, IkConfig(seeds=32, iterations=150), q_seed=r.q_home).qs[0]
    T_palm = kin.forward(q[None]).Ts_world_palm[0]
    assert T_palm[2, 0] > 0.95  # the palm faces up
    q0 = scene.qpos_init.copy()
    q0[scene.robot_qadr] = q
    oq = scene.object_qadr[0]
    q0[oq : oq + 3] = T_palm[:3, 3] + T_palm[:3, 0] * 0.016  # resting on the palm face
    q0[oq + 3 : oq + 7] = (1.0, 0.0, 0.0, 0.0)
    # no disturbance: the end is the end of the hold, where the old test read its label
    ex = GraspExecutor(scene, ExecutionConfig(disturb_accel=0.0))
    res = ex.execute(np.tile(q, (3, 1))[None], 0.05, q[None, r.n_arm :], qpos_start=q0)
    assert not res.diverged[0]
    assert res.object_rise[0] >= 0.10 and res.object_in_hand[0]  # the old test's success
    assert res.palm_only_contact[0] and not res.finger_contacts[0].any()
    assert not res.success[0]


def test_object_pressed_between_fingers_and_table_is_not_success() -> None:
    """Fingers closing on the top of a flat plate press it against the table: the table, not
    the hand, carries it. The hand touches it, but lifting leaves it on the table (or drags
    one edge up while the other rests on the table): it must end clear of the table."""
    spec = dataclasses.replace(P.box("plate", (0.12, 0.12, 0.012)), explicit_mass=0.15)
    res = _top_down(_scene(spec))
    assert not res.diverged[0]
    assert not res.success[0]
    assert res.object_table_contact_end[0] or res.object_rise[0] < 0.10


def _thumb_distal_lever(scene: Scene, theta_grasp: np.ndarray) -> float:
    """Distance (m) from the thumb's distal flexion joint to its fingertip centre plus the tip
    radius (where the contact is) in the grasp posture."""
    m = scene.model
    d = mujoco.MjData(m)
    d.qpos[:] = scene.qpos_init
    d.qpos[scene.robot_qadr[scene.robot.n_arm :]] = theta_grasp
    mujoco.mj_forward(m, d)
    j = m.joint("thumb_j3").id
    tip = d.site_xpos[m.site("thumb_tip").id]
    r_tip = float(m.geom_size[m.geom("thumb_tip_col").id, 0])
    return float(np.linalg.norm(tip - d.xanchor[j])) + r_tip


def test_pinch_needing_more_than_the_rated_finger_torque_fails() -> None:
    """Top-down pinch: three fingers on the far face, the thumb alone on the near face. Friction
    on both faces carries the weight, so the thumb's normal force N must satisfy
    2 mu N >= m g, and the thumb's distal joint (its shortest lever arm L to the contact) must
    supply tau = N L = m g L / (2 mu), mu the pad's pair coefficient against this box at the
    margin (0.7x, from the hold on). The object's mass is chosen so that tau is 1.5x the
    Allegro rating (0.7 N m): no servo can squeeze that hard, the box is not held. The same
    box at 0.1x the rating is lifted and survives the 1 g pushes (the push down doubles the
    load, the push into the thumb adds m g to its normal force), so it is the torque that
    decides."""
    mu_object = 0.5
    scene0 = _scene(P.box("pinch_box", (0.06, 0.06, 0.10)))
    kin = BatchKinematics(scene0.robot, scene0.T_world_base)
    c = scene0.new_data().xpos[scene0.object_body_ids[0]].copy()
    theta_g = scripted_top_down(kin, scene0.robot.q_home, c).theta_grasp
    L = _thumb_distal_lever(scene0, theta_g)
    a = scene0.model.actuator("thumb_j3_act").id
    rating = float(scene0.model.jnt_actfrcrange[scene0.model.actuator_trnid[a, 0], 1])
    assert rating == pytest.approx(0.7)
    mu = HandMaterials.of(scene0).pair_friction(mu_object)[0] * ExecutionConfig().margin_friction
    outcomes = []
    for factor in (1.5, 0.1):
        mass = factor * rating * 2 * mu / (G * L)
        spec = dataclasses.replace(
            P.box("pinch_box", (0.06, 0.06, 0.10)), explicit_mass=mass, friction=(mu_object, 0.005, 0.0001)
        )
        scene = _scene(spec)
        assert scene.model.body_mass[scene.object_body_ids[0]] == pytest.approx(mass)
        res = _top_down(scene)
        assert not res.diverged[0]
        outcomes.append(bool(res.success[0]))
    assert outcomes == [False, True]


def test_firm_grasp_of_a_light_box_holds_through_the_margin_and_the_pushes() -> None:
    """Three fingers and the thumb close on a 100 g box (5 x 5 x 8 cm) from above. The pads'
    friction (0.75 against this box, 0.53 from the hold on) times the squeeze far exceeds its
    weight plus the 1 g pushes, so it is lifted, held and does not slip, with no deep overlap."""
    spec = dataclasses.replace(
        P.box("light_box", (0.05, 0.05, 0.08)), explicit_mass=0.1, friction=(0.6, 0.005, 0.0001)
    )
    res = _top_down(_scene(spec))
    assert res.success[0] and res.held_before_disturbance[0]
    assert res.finger_contacts[0].sum() >= 2 and res.finger_contacts[0, 3]  # thumb opposes
    assert res.slip[0] < ExecutionConfig().max_slip
    assert res.end_penetration[0] < ExecutionConfig().max_end_penetration

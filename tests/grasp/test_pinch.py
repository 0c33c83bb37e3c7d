"""The table pinch family of the heuristic (`fpte.grasp.pinch`): where its contacts are, physics
on a small object, and the proposals of every other object left as they were."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from grasp_helpers import assert_family_lifts

from fpte.grasp import HandKinematics, HeuristicConfig, propose_grasps_detailed
from fpte.grasp.heuristic import HeuristicProposals
from fpte.robot import RobotModel
from fpte.scene.camera import DepthCamera
from fpte.scene.objects import procedural as P
from fpte.scene.pointcloud import object_frame_from_cloud
from fpte.scene.scene import Scene, build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig

PINCH = HeuristicConfig(n_grasps=24, seed=0, pinch_grasps=True)


def _observed(spec, robot: RobotModel) -> tuple[Scene, np.ndarray, np.ndarray]:
    cfg = SceneConfig(objects=(ObjectPlacement(spec.name, xy=(0.62, 0.0), yaw=0.3),))
    scene = build_scene(cfg, robot=robot, user_objects={spec.name: spec})
    pts = DepthCamera(scene).observe(scene.new_data(), rng=np.random.default_rng(0)).points_world
    return scene, pts, object_frame_from_cloud(pts)


@pytest.fixture(scope="module")
def pebble(robot: RobotModel, hand: HandKinematics) -> tuple[Scene, np.ndarray, HeuristicProposals]:
    """A 3.6 x 3 x 2.8 cm box of 10 g."""
    spec = dataclasses.replace(P.box("pebble", (0.036, 0.03, 0.028)), explicit_mass=0.01)
    scene, pts, T_wo = _observed(spec, robot)
    p = propose_grasps_detailed(pts, T_wo, robot, PINCH, scene.table_top_z, hand=hand)
    return scene, T_wo, p


def test_the_family_is_off_by_default(robot: RobotModel, pebble) -> None:
    """The default heuristic never draws a table pinch, even on the pebble that the family is
    for: its other families find a few grasps of it (top-down pinches across its 3 cm), none
    tagged as a table pinch, and no candidate went through the family's checks."""
    scene, T_wo, with_family = pebble
    assert not HeuristicConfig().pinch_grasps
    pts = DepthCamera(scene).observe(scene.new_data(), rng=np.random.default_rng(0)).points_world
    p = propose_grasps_detailed(pts, T_wo, robot, HeuristicConfig(n_grasps=24, seed=0), scene.table_top_z)
    assert p.n_distinct >= 1
    assert not p.is_pinch.any()
    assert not any(k.startswith("pinch: ") for k in p.rejected)
    # the same cloud with the family on: it runs, and its pinches are among the proposals
    assert any(k.startswith("pinch: ") for k in with_family.rejected)
    assert with_family.is_pinch.any()


def test_pinch_contacts_sit_on_two_sides_just_above_the_table(pebble, hand: HandKinematics) -> None:
    scene, _, p = pebble
    assert p.is_pinch.sum() >= 8
    pinch = np.flatnonzero(p.is_pinch)
    act = p.contact_active[pinch]
    assert np.all(act[:, [0, 3]]) and not act[:, 1:3].any()  # index and thumb only
    z_tip = scene.table_top_z + hand.tip_radius + PINCH.pinch_table_clearance + 0.001
    c = p.contacts_world[pinch]
    np.testing.assert_allclose(c[:, [0, 3], 2], z_tip, atol=1e-9)
    T = p.Ts_world_hand[pinch]
    np.testing.assert_allclose(T[:, :3, 0], np.tile([0.0, 0.0, -1.0], (len(pinch), 1)), atol=1e-9)
    # the index contact ahead of the thumb's along the finger direction, across the pebble
    gap = np.einsum("ki,ki->k", c[:, 0] - c[:, 3], T[:, :3, 2])
    assert np.all(gap > 0.02) and np.all(gap < 0.06)


def test_pinch_theta_g_drops_the_tips_to_the_table(pebble, hand: HandKinematics) -> None:
    """theta_p keeps the tips over the table (the planners' margin); theta_g brings the index
    and thumb tips down to `pinch_grasp_tip_height` over it and inward, within the IK tolerance
    (a tip above a flat piece's top edge would press it down instead of holding it)."""
    scene, _, p = pebble
    pinch = np.flatnonzero(p.is_pinch)
    T = p.Ts_world_hand[pinch]

    def tips_world(thetas: np.ndarray) -> np.ndarray:
        tips, _ = hand.forward(thetas)
        return np.einsum("kij,kfj->kfi", T[:, :3, :3], tips) + T[:, None, :3, 3]

    pre = tips_world(p.grasps.thetas_pre[pinch])[:, [0, 3]]
    grasp = tips_world(p.grasps.thetas_grasp[pinch])[:, [0, 3]]
    bottom = scene.table_top_z + hand.tip_radius
    assert np.all(pre[..., 2] > bottom + PINCH.pinch_table_clearance)
    np.testing.assert_allclose(
        grasp[..., 2], bottom + PINCH.pinch_grasp_tip_height, atol=PINCH.contact_tolerance
    )
    # closing moves the two tips toward each other
    assert np.all(
        np.linalg.norm(grasp[:, 0] - grasp[:, 1], axis=1) < np.linalg.norm(pre[:, 0] - pre[:, 1], axis=1)
    )


def test_pinch_contacts_lie_on_a_long_piece(robot: RobotModel, hand: HandKinematics) -> None:
    """On a domino (6 x 2.4 x 1.2 cm) the contacts are where the pinch line leaves the piece:
    on its outline, not where its far corners project onto the line (off the piece, where the
    tips closed on air)."""
    size = np.array([0.06, 0.024, 0.012])
    spec = dataclasses.replace(P.box("domino", tuple(size)), explicit_mass=0.02)
    scene, pts, T_wo = _observed(spec, robot)
    p = propose_grasps_detailed(pts, T_wo, robot, PINCH, scene.table_top_z, hand=hand)
    pinch = np.flatnonzero(p.is_pinch)
    assert len(pinch) >= 4
    body = scene.object_body_ids[0]
    d = scene.new_data()
    R, c = d.xmat[body].reshape(3, 3), d.xpos[body]
    local = (p.contacts_world[pinch][:, [0, 3]] - c) @ R  # [K, 2, 3] in the box frame
    outside = np.maximum(np.abs(local[..., :2]) - size[:2] / 2, 0.0)
    assert np.linalg.norm(outside, axis=-1).max() < 0.006


def test_pinches_lift_the_small_object_in_physics(pebble) -> None:
    """Straight in from 12 cm above, then close and lift: some pinch holds the pebble through
    the disturbance phase."""
    scene, T_wo, p = pebble
    assert_family_lifts(scene, T_wo, p, p.is_pinch, "pebble pinches")


def test_the_family_applies_by_the_narrowest_width(robot: RobotModel) -> None:
    """Whether the family runs depends on the piece's narrowest width, not on its yaw: a 6.7 x
    3.3 cm domino lying at 0.3 rad spans 7.4 cm along the world's x (over `pinch_max_width`)
    and is 3.3 cm wide; a 9 cm square tile is over it at every yaw."""
    from fpte.grasp.pinch import applies, narrowest_width
    from fpte.grasp.shape import estimate_shape

    rng = np.random.default_rng(0)
    cases = (((0.0667, 0.0325), 0.3, True), ((0.0667, 0.0325), 1.1, True), ((0.09, 0.09), 0.4, False))
    for size, yaw, expect in cases:
        xy = (rng.uniform(-0.5, 0.5, (400, 2)) * size) @ np.array(
            [[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]]
        )
        assert abs(narrowest_width(xy) - min(size)) < 0.001
        pts = np.c_[xy + [0.62, 0.0], rng.uniform(0.0, 0.011, 400)]
        assert applies(estimate_shape(pts, PINCH, 0.0), PINCH, 0.0) is expect


def test_a_domino_at_a_yaw_is_lifted_by_a_pinch(robot: RobotModel, hand: HandKinematics) -> None:
    """The library's long domino (6.7 x 3.3 x 1.1 cm, 27 g) lying at 0.3 rad, whose world-axis
    span (7.4 cm) kept the family off before: pinches are proposed, and one of them, straight in
    from 12 cm above without a planner, lifts it through the disturbance phase."""
    spec = dataclasses.replace(P.box("long_domino", (0.0667, 0.0325, 0.0111)), explicit_mass=0.027)
    scene, pts, T_wo = _observed(spec, robot)
    p = propose_grasps_detailed(pts, T_wo, robot, PINCH, scene.table_top_z, hand=hand)
    assert p.is_pinch.sum() >= 4
    assert_family_lifts(scene, T_wo, p, p.is_pinch, "long domino pinches")


def test_larger_objects_are_left_as_they_were(robot: RobotModel, hand: HandKinematics) -> None:
    """A 6 cm tall box is over the family's height: the proposals are bit-identical to those
    without the family."""
    spec = dataclasses.replace(P.box("brick", (0.05, 0.04, 0.06)), explicit_mass=0.1)
    scene, pts, T_wo = _observed(spec, robot)
    on = propose_grasps_detailed(pts, T_wo, robot, PINCH, scene.table_top_z, hand=hand)
    off = propose_grasps_detailed(
        pts, T_wo, robot, dataclasses.replace(PINCH, pinch_grasps=False), scene.table_top_z, hand=hand
    )
    assert not on.is_pinch.any()
    np.testing.assert_array_equal(on.Ts_world_hand, off.Ts_world_hand)
    np.testing.assert_array_equal(on.grasps.thetas_grasp, off.grasps.thetas_grasp)


def test_the_cli_names_the_heuristic_with_pinches(robot: RobotModel) -> None:
    from fpte.pipeline.components import make_proposer, model_spec_file
    from fpte.pipeline.proposers import HeuristicProposer

    on, off = make_proposer("heuristic-pinch", robot), make_proposer("heuristic", robot)
    assert isinstance(on, HeuristicProposer) and on.pinch
    assert isinstance(off, HeuristicProposer) and not off.pinch
    assert model_spec_file("heuristic-pinch") is None

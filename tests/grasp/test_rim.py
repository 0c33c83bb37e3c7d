"""Rim (wall-pinch) grasps of open, concave tops: detection, geometry against the true bowl,
physics, and convex objects left as they were."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
from grasp_helpers import approach_trajectories, pairwise_same

from fpte.grasp import HandKinematics, HeuristicConfig, propose_grasps, propose_grasps_detailed
from fpte.grasp.heuristic import HeuristicProposals
from fpte.grasp.rim import detect_open_top
from fpte.grasp.shape import estimate_shape
from fpte.planning import PlanTargets, make_planner
from fpte.planning.sdf import geom_signed_distance_world
from fpte.planning.world_model import WorldModel
from fpte.robot import RobotModel
from fpte.scene.camera import DepthCamera
from fpte.scene.pointcloud import object_frame_from_cloud
from fpte.scene.scene import Scene, build_scene
from fpte.scene.scene_config import CameraConfig, ObjectPlacement, SceneConfig
from fpte.sim.execution import GraspExecutor

BOWLS = ("bowl_01", "bowl_02")
VIEW = CameraConfig().pos


def _observed(name: str, robot: RobotModel, yaw: float = 0.0) -> tuple[Scene, np.ndarray, np.ndarray]:
    scene = build_scene(SceneConfig(objects=(ObjectPlacement(name, xy=(0.62, 0.0), yaw=yaw),)), robot=robot)
    pts = DepthCamera(scene).observe(scene.new_data()).points_world
    return scene, pts, object_frame_from_cloud(pts)


@pytest.fixture(scope="module")
def bowls(robot: RobotModel, hand: HandKinematics) -> dict[str, tuple[Scene, np.ndarray, HeuristicProposals]]:
    out = {}
    for name in BOWLS:
        scene, pts, T_wo = _observed(name, robot)
        cfg = HeuristicConfig(n_grasps=16, seed=0)
        p = propose_grasps_detailed(pts, T_wo, robot, cfg, scene.table_top_z, hand=hand)
        out[name] = (scene, T_wo, p)
    return out


def _true_signed_distance(scene: Scene, x: np.ndarray) -> np.ndarray:
    """Exact signed distance of points x [..., 3] to the object's MuJoCo geoms (< 0 inside)."""
    d = scene.new_data()
    mujoco.mj_forward(scene.model, d)
    flat = x.reshape(-1, 3)
    best = np.min(
        [geom_signed_distance_world(scene.model, d, g, flat) for g in scene.object_geoms[0]], axis=0
    )
    return best.reshape(x.shape[:-1])


def _outer_face(scene: Scene, x: np.ndarray) -> np.ndarray:
    """Whether points x [..., 3] near the bowl's wall lie on its outer side: the local x axis of
    each wall box points out of the bowl (see `fpte.scene.objects.procedural._wall_ring`); the
    nearest box decides."""
    d = scene.new_data()
    mujoco.mj_forward(scene.model, d)
    best = np.full(x.shape[:-1], np.inf)
    out = np.zeros(x.shape[:-1], bool)
    for g in scene.object_geoms[0]:
        if scene.model.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX:
            continue
        local = (x - d.geom_xpos[g]) @ d.geom_xmat[g].reshape(3, 3)
        q = np.abs(local) - scene.model.geom_size[g]
        sd = np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)
        closer = sd < best
        best = np.where(closer, sd, best)
        out = np.where(closer, local[..., 0] > 0, out)
    return out


def _world(Tw: np.ndarray, local: np.ndarray) -> np.ndarray:
    return np.einsum("kij,ksj->ksi", Tw[:, :3, :3], local) + Tw[:, None, :3, 3]


# ---------------------------------------------------------------------------- detection
@pytest.mark.parametrize("name", ["box_01", "can_03", "cylinder_05", "sphere_01", "capsule_03"])
def test_no_open_top_on_convex_objects(name: str, robot: RobotModel) -> None:
    scene, pts, _ = _observed(name, robot, yaw=0.3)
    assert detect_open_top(estimate_shape(pts, HeuristicConfig(), scene.table_top_z), len(pts), VIEW) is None


@pytest.mark.parametrize("name", BOWLS)
def test_open_top_of_bowls(name: str, robot: RobotModel) -> None:
    scene, pts, _ = _observed(name, robot)
    top = detect_open_top(estimate_shape(pts, HeuristicConfig(), scene.table_top_z), len(pts), VIEW)
    assert top is not None
    # the inner points are inside the true bowl's hollow, not on its outside
    inner = top.points[top.inner]
    assert np.quantile(np.abs(_true_signed_distance(scene, inner)), 0.9) < 0.003
    # the cavity is air: a point over the bowl's bottom is in it, one in the wall is not
    c = scene.new_data().xpos[scene.object_body_ids[0]]
    occ = top.occupancy
    assert occ.in_cavity(np.array([[c[0], c[1], top.z_top - 0.01]]))[0]
    assert occ.all_clear(np.array([[[c[0], c[1], top.z_top - 0.015]]]), 0.01)[0]
    i = np.argmin(np.abs(inner[:, 2] - (top.z_top - 0.015)))
    wall = inner[i] - 0.5 * top.wall * top.normals[top.inner][i]  # half-way through the wall
    assert not occ.all_clear(wall[None, None], 0.005)[0]
    # the filled hull that the convex families use would call the hollow occupied
    shape = estimate_shape(pts, HeuristicConfig(), scene.table_top_z)
    assert not shape.region.clear_of(np.array([[c[0], c[1], top.z_top - 0.015]]), 0.01)[0]


# ---------------------------------------------------------------------------- proposals
@pytest.mark.parametrize("name", BOWLS)
def test_rim_grasps_on_bowls(name: str, bowls, hand: HandKinematics) -> None:
    scene, T_wo, p = bowls[name]

    K = len(p.grasps)
    assert p.n_distinct == K >= 6
    assert pairwise_same(p.grasps) == 0  # distinct, never copies
    assert p.is_rim.sum() >= 6
    rim = np.flatnonzero(p.is_rim)
    Tw = p.Ts_world_hand[rim]
    act = p.contact_active[rim]
    thumb = hand.n_tips - 1
    assert act[:, thumb].all() and act[:, :thumb].any(axis=1).all()
    # the fingertips touch their contacts, within the contact tolerance
    tips, _ = hand.forward(p.thetas_touch[rim])
    gap = np.linalg.norm(_world(Tw, tips) - p.contacts_world[rim], axis=-1) - hand.tip_radius
    tol = HeuristicConfig().contact_tolerance
    assert np.all(np.abs(gap[act]) < tol)
    # the contacts lie on the true bowl's surface (the inner face observed, the outer estimated)
    sd_c = _true_signed_distance(scene, p.contacts_world[rim])
    assert np.all(np.abs(sd_c[act]) < tol), np.abs(sd_c[act]).max()
    # thumb and fingers on opposite sides of the wall
    inside = ~_outer_face(scene, p.contacts_world[rim])
    fingers = act[:, :thumb]
    assert np.all((inside[:, :thumb] != inside[:, thumb : thumb + 1])[fingers])
    # the hand's collision spheres at theta_p are out of the true bowl (its wall included)
    _, sph = hand.forward(p.grasps.thetas_pre[rim])
    clearance = _true_signed_distance(scene, _world(Tw, sph)) - hand.sphere_radii
    assert clearance.min() > -0.002, clearance.min()
    # ... and every hand sphere of theta_p is above the table
    assert np.min(_world(Tw, sph)[..., 2] - hand.sphere_radii) > scene.table_top_z
    # both ways round: the thumb inside (the palm over the opening) and the fingers inside
    assert 0 < inside[:, thumb].sum() < len(rim)


def test_bowl_rim_grasp_lifts_in_physics(bowls) -> None:
    scene, T_wo, p = bowls["bowl_01"]
    g = p.grasps
    world = WorldModel.from_scene(scene, include_objects=False).with_object_cloud(
        DepthCamera(scene).observe(scene.new_data()).points_world
    )
    targets = PlanTargets.create(g.to_world(T_wo), g.thetas_pre, scene.robot.n_hand)
    plan = make_planner("teleport", scene.robot, scene.T_world_base).plan(scene.robot.q_home, targets, world)
    res = GraspExecutor(scene).execute(
        plan.trajectories, plan.dt, g.thetas_grasp, start_index=plan.execution_start()
    )
    ok = res.success & p.is_rim
    print(f"bowl_01: {ok.sum()}/{p.is_rim.sum()} rim grasps lifted ({plan.reached.sum()} reached)")
    assert not res.diverged.any()
    assert ok.sum() >= 1
    assert np.nanmin(res.object_rise[ok]) >= 0.10


@pytest.mark.parametrize("name", BOWLS)
def test_bowl_rim_grasps_lift_from_a_hover_approach(name: str, bowls) -> None:
    """The grasps themselves, without the planner: straight in along the approach axis from
    12 cm back (as the box's physics test of the heuristic)."""

    scene, T_wo, p = bowls[name]
    g = p.grasps
    traj, dt, reachable = approach_trajectories(scene, g.to_world(T_wo), g.thetas_pre)
    res = GraspExecutor(scene).execute(traj, dt, g.thetas_grasp)
    ok = res.success & reachable & p.is_rim
    rate = ok.sum() / max(reachable.sum(), 1)
    print(f"{name}: {ok.sum()}/{reachable.sum()} reachable rim grasps lifted ({rate:.0%})")
    assert reachable.sum() >= 4
    assert ok.sum() >= 3
    assert rate >= 0.5
    assert not res.diverged.any()


# ---------------------------------------------------------------------------- convex objects
def test_convex_proposals_do_not_change_with_the_rim_family(robot: RobotModel) -> None:
    """box_01, can_03, cylinder_05: the rim family adds nothing on convex objects, and the
    proposals are deterministic. (Proposals stored on one machine used to be compared here to
    1e-9; on an AVX2-only AMD CPU the same code, unchanged, proposed other grasps (the
    candidates' float paths differ between CPUs), so that comparison was machine dependent and
    is gone.)"""
    for name in ("box_01", "can_03", "cylinder_05"):
        scene, pts, T_wo = _observed(name, robot, yaw=0.3)
        cfg = HeuristicConfig(n_grasps=8, seed=1, oversample=4, hand_self_check=False)
        g = propose_grasps(pts, T_wo, robot, cfg, scene.table_top_z)
        assert len(g) == 8, name
        again = propose_grasps(pts, T_wo, robot, cfg, scene.table_top_z)
        np.testing.assert_array_equal(g.to_vector(), again.to_vector())
        off = propose_grasps(pts, T_wo, robot, dataclasses.replace(cfg, rim_grasps=False), scene.table_top_z)
        np.testing.assert_array_equal(g.to_vector(), off.to_vector())

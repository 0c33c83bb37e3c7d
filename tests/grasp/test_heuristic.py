"""Heuristic precision-grasp proposals: geometry, fingertip IK, checks, and physics outcomes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from grasp_helpers import approach_trajectories, pairwise_same

from fpte.errors import ConfigError, PerceptionError, ShapeError
from fpte.grasp import (
    ConvexRegion,
    HandKinematics,
    HeuristicConfig,
    estimate_normals,
    fingertip_ik,
    is_rotation,
    propose_grasps,
    propose_grasps_detailed,
)
from fpte.robot import BatchKinematics, RobotModel
from fpte.scene.camera import DepthCamera
from fpte.scene.pointcloud import object_frame_from_cloud
from fpte.scene.scene import Scene, build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig
from fpte.sim.execution import GraspExecutor


@pytest.fixture(scope="module")
def box_scene() -> Scene:
    return build_scene(SceneConfig(objects=(ObjectPlacement("box_01", xy=(0.62, 0.0), yaw=0.0),)))


@pytest.fixture(scope="module")
def box_cloud(box_scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    obs = DepthCamera(box_scene).observe(box_scene.new_data())
    return obs.points_world, object_frame_from_cloud(obs.points_world)


@pytest.fixture(scope="module")
def box_proposals(box_scene: Scene, box_cloud, hand: HandKinematics):
    pts, T_wo = box_cloud
    cfg = HeuristicConfig(n_grasps=32, seed=0)
    return propose_grasps_detailed(pts, T_wo, box_scene.robot, cfg, box_scene.table_top_z, hand=hand)


def _box_signed_distance(x: np.ndarray, T_world_box: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Exact signed distance of points x [..., 3] to an oriented box."""
    local = (x - T_world_box[:3, 3]) @ T_world_box[:3, :3]
    q = np.abs(local) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    inside = np.minimum(np.max(q, axis=-1), 0.0)
    return outside + inside


# ---------------------------------------------------------------------------- configuration
@pytest.mark.parametrize(
    "bad",
    [
        dict(n_grasps=0),
        dict(n_grasps=2.5),
        dict(standoff_range=(0.05, 0.02)),
        dict(standoff_range=(0.0, 0.02)),
        dict(top_down_fraction=1.5),
        dict(max_approach_tilt_deg=0.0),
        dict(normal_k=2),
        dict(squeeze=-0.01),
        dict(contact_depth_fraction=0.0),
        dict(approach_sweep=(-0.1,)),
        dict(view_point=(0.0, 1.0)),
        dict(view_point=(0.0, 1.0, float("nan"))),
    ],
)
def test_config_rejects_bad_values(bad: dict) -> None:
    with pytest.raises(ConfigError):
        HeuristicConfig(**bad)


def test_config_is_frozen() -> None:
    cfg = HeuristicConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.n_grasps = 3  # type: ignore[misc]


# ---------------------------------------------------------------------------- hand kinematics
def test_hand_kinematics_matches_mujoco(robot: RobotModel, hand: HandKinematics) -> None:
    rng = np.random.default_rng(3)
    lo, hi = robot.joint_limits
    q = rng.uniform(lo, hi, size=(20, robot.n_joints))  # any arm configuration
    kin = BatchKinematics(robot)
    res = kin.jacobians(q)
    fk = kin.forward(q)
    Tp = res.Ts_world_palm
    Rt = np.swapaxes(Tp[:, :3, :3], 1, 2)
    tips_ref = np.einsum("bij,bfj->bfi", Rt, res.Ts_world_tip[:, :, :3, 3] - Tp[:, None, :3, 3])
    jac_ref = np.einsum("bij,bfjh->bfih", Rt, res.jac_tips[:, :, :3, robot.n_arm :])
    sph_ref = np.einsum("bij,bsj->bsi", Rt, fk.spheres_world[:, hand.sphere_index] - Tp[:, None, :3, 3])
    tips, jac = hand.jacobians(q[:, robot.n_arm :])
    tips2, sph = hand.forward(q[:, robot.n_arm :])
    np.testing.assert_allclose(tips, tips_ref, atol=1e-10)
    np.testing.assert_allclose(tips2, tips_ref, atol=1e-10)
    np.testing.assert_allclose(jac, jac_ref, atol=1e-10)
    np.testing.assert_allclose(sph, sph_ref, atol=1e-10)
    # each fingertip moves with its own finger's four joints only
    assert hand.tip_joint_mask.sum(axis=1).tolist() == [4, 4, 4, 4]
    assert not np.any(hand.tip_joint_mask.sum(axis=0) > 1)
    assert hand.tip_radius == pytest.approx(robot.mj_model.geom("index_tip_col").size[0])


def test_hand_jacobian_matches_finite_differences(robot: RobotModel, hand: HandKinematics) -> None:
    th = robot.theta_open + 0.3
    th = np.clip(th, robot.joint_limits[0][robot.n_arm :], robot.joint_limits[1][robot.n_arm :])
    _, jac = hand.jacobians(th[None])
    h = 1e-6
    for j in range(robot.n_hand):
        dp = th.copy()
        dm = th.copy()
        dp[j] += h
        dm[j] -= h
        fd = (hand.forward(dp[None])[0] - hand.forward(dm[None])[0]) / (2 * h)
        np.testing.assert_allclose(jac[0, :, :, j], fd[0], atol=1e-7)


def test_fingertip_ik_reaches_reachable_targets(robot: RobotModel, hand: HandKinematics) -> None:
    rng = np.random.default_rng(0)
    A, B = robot.n_arm, 128
    lo, hi = robot.joint_limits[0][A:], robot.joint_limits[1][A:]
    mid = 0.5 * (lo + hi)
    # targets the fingers can reach: fingertips of random configurations near the middle
    th_goal = np.clip(mid + rng.uniform(-0.5, 0.5, size=(B, robot.n_hand)), lo, hi)
    targets, _ = hand.forward(th_goal)
    start = np.tile(np.clip(robot.theta_open, lo, hi), (B, 1))
    tips0, _ = hand.forward(start)
    d0 = np.linalg.norm(tips0 - targets, axis=-1)
    active = np.ones((B, hand.n_tips), bool)
    active[::4, 2] = False  # ring finger left alone in some problems
    th, resid = fingertip_ik(hand, start, targets, active, iterations=60)
    tips, _ = hand.forward(th)
    d = np.linalg.norm(tips - targets, axis=-1)
    assert d0[active].mean() > 0.02  # the start really is far from the targets
    # damped least squares with joint-limit clipping can stall on a rare thumb target
    assert np.mean(d[active] < 0.01) >= 0.98
    assert np.median(d[active]) < 1e-4
    np.testing.assert_allclose(resid[active], d[active], atol=1e-12)  # the kernel's own FK
    assert np.all(resid[~active] == 0.0)
    ring = slice(8, 12)
    np.testing.assert_array_equal(th[::4, ring], start[::4, ring])  # inactive finger untouched
    assert np.all(th >= lo - 1e-12) and np.all(th <= hi + 1e-12)
    # a null-space posture preference keeps the tips on target
    _, resid_r = fingertip_ik(hand, start, targets, iterations=60, theta_rest=mid)
    assert np.median(resid_r) < 1e-3
    with pytest.raises(ShapeError):
        fingertip_ik(hand, start, targets[:, :3])


# ---------------------------------------------------------------------------- geometry
def test_estimate_normals_on_a_sphere_point_outward() -> None:
    rng = np.random.default_rng(1)
    v = rng.normal(size=(800, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    c = np.array([0.3, -0.2, 0.7])
    pts = c + 0.04 * v
    n = estimate_normals(pts, k=12)
    cos = np.sum(n * v, axis=1)
    assert np.all(cos > 0.95)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    with pytest.raises(PerceptionError):
        estimate_normals(pts[:2], k=12)


def test_convex_region_clips_lines_and_measures_distance() -> None:
    # a 4 x 6 x 10 cm box centred at the origin
    g = np.stack(np.meshgrid(*[np.linspace(-1, 1, 9)] * 3, indexing="ij"), -1).reshape(-1, 3)
    half = np.array([0.02, 0.03, 0.05])
    reg = ConvexRegion.from_points(g * half)
    np.testing.assert_allclose(reg.center, 0.0, atol=1e-12)
    a = np.array([[0.0, 0.0, 0.2], [0.0, 0.01, -0.2], [0.1, 0.1, 0.0]])
    d = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    hit, t_in, t_out, n_in, n_out = reg.clip_lines(a, d)
    assert hit.tolist() == [True, True, False]
    np.testing.assert_allclose(t_in[:2], [0.15, 0.15], atol=1e-9)
    np.testing.assert_allclose(t_out[:2], [0.25, 0.25], atol=1e-9)
    np.testing.assert_allclose(n_in[0], [0, 0, 1], atol=1e-9)
    np.testing.assert_allclose(n_out[0], [0, 0, -1], atol=1e-9)
    x = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.07], [0.03, 0.04, 0.05], [0.0, 0.025, 0.0]])
    sd = reg.signed_distance(x)
    exact = _box_signed_distance(x, np.eye(4), half)
    assert sd[0] == pytest.approx(-0.02)
    assert sd[3] == pytest.approx(-0.005)
    np.testing.assert_allclose(sd[1:3], exact[1:3], atol=reg.spacing)  # outside: sampled
    rng = np.random.default_rng(2)
    y = rng.uniform(-0.1, 0.1, size=(500, 3))
    np.testing.assert_allclose(
        reg.signed_distance(y), _box_signed_distance(y, np.eye(4), half), atol=reg.spacing
    )
    exact_clear = _box_signed_distance(y, np.eye(4), half) > 0.01
    assert np.mean(reg.clear_of(y, 0.01) == exact_clear) > 0.98  # disagree only within a spacing


# ---------------------------------------------------------------------------- proposals
def test_proposals_shapes_rotations_limits(box_proposals, robot: RobotModel) -> None:
    g = box_proposals.grasps
    K, H = 32, robot.n_hand
    assert len(g) == K
    assert g.Ts_object_hand.shape == (K, 4, 4)
    assert g.thetas_pre.shape == (K, H) and g.thetas_grasp.shape == (K, H)
    assert np.all(is_rotation(g.Ts_object_hand[:, :3, :3]))
    np.testing.assert_allclose(g.Ts_object_hand[:, 3], np.tile([0, 0, 0, 1.0], (K, 1)))
    lo, hi = robot.joint_limits[0][robot.n_arm :], robot.joint_limits[1][robot.n_arm :]
    for th in (g.thetas_pre, g.thetas_grasp):
        assert np.all(th >= lo - 1e-9) and np.all(th <= hi + 1e-9)
    assert box_proposals.n_valid >= K  # enough candidates passed: nothing repeated
    assert len({tuple(np.round(T[:3, 3], 6)) for T in g.Ts_object_hand}) == K
    # both families are represented
    assert 0 < box_proposals.is_top_down.sum() < K


def test_proposals_keep_the_hand_outside_the_object_and_above_the_table(
    box_scene: Scene, box_cloud, box_proposals, hand: HandKinematics
) -> None:
    _, T_wo = box_cloud
    g = box_proposals.grasps
    Tw = g.to_world(T_wo)
    np.testing.assert_allclose(Tw, box_proposals.Ts_world_hand, atol=1e-12)
    d = box_scene.new_data()
    T_box = box_scene.object_pose(d, 0)
    half = np.array(box_scene.objects[0].parts[0].size)
    # the palm site (palm face centre) stands off the true box surface
    sd_palm = _box_signed_distance(Tw[:, :3, 3], T_box, half)
    assert np.all(sd_palm > 0.015)
    # every hand collision sphere at theta_p clears the true box and the table
    _, sph = hand.forward(g.thetas_pre)
    sph_w = np.einsum("kij,ksj->ksi", Tw[:, :3, :3], sph) + Tw[:, None, :3, 3]
    sd = _box_signed_distance(sph_w, T_box, half) - hand.sphere_radii
    assert sd.min() > 0.0
    assert np.min(sph_w[..., 2] - hand.sphere_radii) > box_scene.table_top_z
    # no approach from below: the palm normal never points up
    assert np.all(Tw[:, 2, 0] < np.cos(np.deg2rad(80.0)))


def test_fingertips_touch_contacts_and_grasp_squeezes_past_them(
    box_cloud, box_proposals, hand: HandKinematics
) -> None:
    _, T_wo = box_cloud
    p = box_proposals
    Tw = p.Ts_world_hand
    act = p.contact_active
    assert act[:, -1].all() and act[:, :3].any(axis=1).all()  # thumb and at least one finger
    assert np.all(p.touch_residual[act] < 0.01)
    # the fingertip spheres at thetas_touch touch the contact points (within the tip radius)
    tips, _ = hand.forward(p.thetas_touch)
    tips_w = np.einsum("kij,kfj->kfi", Tw[:, :3, :3], tips) + Tw[:, None, :3, 3]
    gap = np.linalg.norm(tips_w - p.contacts_world, axis=-1) - hand.tip_radius
    assert np.all(np.abs(gap[act]) < 0.01)
    # theta_g drives the active tips past the surface, toward the far side; theta_p backs off
    centre = p.contacts_world[act].mean(axis=0)
    tg, _ = hand.forward(p.grasps.thetas_grasp)
    tp, _ = hand.forward(p.grasps.thetas_pre)
    tg_w = np.einsum("kij,kfj->kfi", Tw[:, :3, :3], tg) + Tw[:, None, :3, 3]
    tp_w = np.einsum("kij,kfj->kfi", Tw[:, :3, :3], tp) + Tw[:, None, :3, 3]
    thumb_to_fingers = lambda t: np.linalg.norm(t[:, :3] - t[:, 3:4], axis=-1)[act[:, :3]]  # noqa: E731
    assert np.all(thumb_to_fingers(tg_w) < thumb_to_fingers(tips_w))
    assert np.all(thumb_to_fingers(tp_w) > thumb_to_fingers(tips_w))
    assert np.isfinite(centre).all()


def test_proposals_are_deterministic_per_seed(box_scene: Scene, box_cloud, robot: RobotModel) -> None:
    pts, T_wo = box_cloud
    cfg = HeuristicConfig(n_grasps=8, seed=5, oversample=4)
    a = propose_grasps(pts, T_wo, box_scene.robot, cfg, box_scene.table_top_z)
    b = propose_grasps(pts, T_wo, box_scene.robot, cfg, box_scene.table_top_z)
    c = propose_grasps(pts, T_wo, box_scene.robot, dataclasses.replace(cfg, seed=6), box_scene.table_top_z)
    for k in ("Ts_object_hand", "thetas_pre", "thetas_grasp"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    assert not np.allclose(a.Ts_object_hand, c.Ts_object_hand)
    # the object frame is honoured: shifting it shifts the returned poses the opposite way
    T2 = T_wo.copy()
    T2[:3, 3] += [0.01, -0.02, 0.03]
    d = propose_grasps(pts, T2, box_scene.robot, cfg, box_scene.table_top_z)
    np.testing.assert_allclose(
        d.Ts_object_hand[:, :3, 3], a.Ts_object_hand[:, :3, 3] - [0.01, -0.02, 0.03], atol=1e-12
    )


def test_approach_filter_and_side_family(box_scene: Scene, box_cloud) -> None:
    pts, T_wo = box_cloud
    cfg = HeuristicConfig(n_grasps=16, top_down_fraction=0.0, max_approach_tilt_deg=60.0)
    p = propose_grasps_detailed(pts, T_wo, box_scene.robot, cfg, box_scene.table_top_z)
    down = -p.Ts_world_hand[:, 2, 0]  # cos of the palm normal's angle to world down
    assert np.all(down >= np.cos(np.deg2rad(60.0)) - 1e-9)
    assert not p.is_top_down.any()
    # with the default 100 degrees, surface normals also give side approaches, none from below
    cfg = HeuristicConfig(n_grasps=64, top_down_fraction=0.0)  # enough draws to see both kinds
    p = propose_grasps_detailed(pts, T_wo, box_scene.robot, cfg, box_scene.table_top_z)
    assert np.any(np.abs(p.Ts_world_hand[:, 2, 0]) < 0.5)  # some approach from the side
    assert np.all(p.Ts_world_hand[:, 2, 0] < np.cos(np.deg2rad(80.0)))


def test_bad_inputs(box_scene: Scene, box_cloud) -> None:
    pts, T_wo = box_cloud
    r = box_scene.robot
    with pytest.raises(PerceptionError):
        propose_grasps(pts[:5], T_wo, r)
    with pytest.raises(ShapeError):
        propose_grasps(pts[:, :2], T_wo, r)
    with pytest.raises(ShapeError):
        propose_grasps(pts, np.eye(3), r)
    with pytest.raises(ConfigError):
        propose_grasps(pts, T_wo, r, table_z=float("nan"))
    # NaN rows are ignored, not propagated
    bad = pts.copy()
    bad[::7] = np.nan
    g = propose_grasps(bad, T_wo, r, HeuristicConfig(n_grasps=4, oversample=4), box_scene.table_top_z)
    assert np.all(np.isfinite(g.to_vector()))


# ---------------------------------------------------------------------------- physics
def test_box_grasps_lift_in_physics(box_scene: Scene, box_cloud, box_proposals) -> None:
    _, T_wo = box_cloud
    g = box_proposals.grasps
    traj, dt, reachable = approach_trajectories(box_scene, g.to_world(T_wo), g.thetas_pre)
    res = GraspExecutor(box_scene).execute(traj, dt, g.thetas_grasp)
    ok = res.success & reachable
    rate = ok.sum() / max(reachable.sum(), 1)
    print(f"box_01: {ok.sum()}/{reachable.sum()} reachable heuristic grasps lifted ({rate:.0%})")
    assert reachable.sum() >= 8
    assert ok.sum() >= 4
    assert rate >= 0.5  # the paper's heuristic: 0.6 %
    assert not res.diverged.any()
    assert res.object_rise[ok].min() >= 0.10


def test_too_few_valid_grasps_gives_fewer_than_k_never_copies(box_scene: Scene, box_cloud, hand) -> None:
    pts, T_wo = box_cloud
    # one round of K candidates cannot yield K valid ones: the old code repeated them to fill K
    cfg = HeuristicConfig(n_grasps=48, seed=3, oversample=1, max_rounds=1)
    p = propose_grasps_detailed(pts, T_wo, box_scene.robot, cfg, box_scene.table_top_z, hand=hand)
    assert 0 < p.n_valid < 48
    assert len(p.grasps) == p.n_distinct <= p.n_valid
    assert pairwise_same(p.grasps) == 0


def test_repeated_candidates_are_dropped() -> None:
    from fpte.grasp.heuristic import _distinct

    rng = np.random.default_rng(0)
    Ts = np.tile(np.eye(4), (5, 1, 1))
    Ts[:, :3, 3] = rng.normal(size=(5, 3)) * 0.1
    th = rng.normal(size=(5, 16))
    Ts2, th2 = np.concatenate([Ts, Ts[[1, 3]]]), np.concatenate([th, th[[1, 3]] + 1e-4])  # 2 copies
    pick = _distinct(Ts2, th2, np.arange(7)[::-1], K=7)
    assert len(pick) == 5 and len({i % 5 if i < 5 else [1, 3][i - 5] for i in pick}) == 5


def test_no_proposal_has_fingers_touching_each_other(robot: RobotModel, hand: HandKinematics) -> None:
    """theta_p of every proposal is clear of the hand's own self-collision pairs (those the
    planners' checker uses): a pre-grasp whose fingers touch can end no collision-free
    trajectory. Without the check, some proposals on this box do self-collide."""
    import torch

    from fpte.planning.collision import CollisionChecker
    from fpte.planning.world_model import WorldModel

    scene = build_scene(
        SceneConfig(objects=(ObjectPlacement("box_01", xy=(0.62, 0.0), yaw=0.3),)), robot=robot
    )
    pts = DepthCamera(scene).observe(scene.new_data()).points_world
    T_wo = object_frame_from_cloud(pts)
    checker = CollisionChecker(robot, WorldModel.from_scene(scene, include_objects=False), margin=0.0)
    cfg = HeuristicConfig(n_grasps=32, seed=1)

    def self_gap(c: HeuristicConfig) -> np.ndarray:
        g = propose_grasps(pts, T_wo, robot, c, scene.table_top_z)
        q = np.tile(robot.q_home, (len(g), 1))
        q[:, robot.n_arm :] = g.thetas_pre
        x = checker.kinematics.forward(torch.as_tensor(q, dtype=checker.dtype)).spheres
        return checker.signed_distances(x).self_min.numpy()

    assert np.all(self_gap(cfg) > 0)
    assert np.any(self_gap(dataclasses.replace(cfg, hand_self_check=False)) <= 0)


def test_the_hand_self_check_by_body_bounds_equals_brute_force(
    robot: RobotModel, hand: HandKinematics
) -> None:
    """The compiled self clearance skips body pairs whose anchor bound clears the margin: over
    random hand configurations its verdict equals the brute-force minimum over every allowed
    pair, its value is that minimum wherever it is below the margin and a lower bound elsewhere."""
    from fpte.grasp.shape import HAND_SELF_MARGIN

    lo, hi = robot.joint_limits
    A = robot.n_arm
    th = np.random.default_rng(0).uniform(lo[A:], hi[A:], size=(600, robot.n_hand))
    _, sph = hand.forward(th)
    i, j = hand.self_pairs
    r = hand.sphere_radii
    brute = (np.linalg.norm(sph[:, i] - sph[:, j], axis=-1) - r[i] - r[j]).min(1)
    got = hand.kernels.self_clearance(sph, HAND_SELF_MARGIN)
    below = brute < HAND_SELF_MARGIN
    assert 0.05 < below.mean() < 0.95  # both verdicts occur
    np.testing.assert_array_equal(got > HAND_SELF_MARGIN, brute > HAND_SELF_MARGIN)
    np.testing.assert_allclose(got[below], brute[below], atol=1e-12)
    assert np.all(got <= brute + 1e-12)
    assert hand.kernels.self_clearance(sph[:0], HAND_SELF_MARGIN).shape == (0,)  # no candidates left

"""Sphere collision checking against brute force, MuJoCo contacts and the scene it models."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from fpte.errors import ConfigError, NonFiniteError, PerceptionError, ShapeError
from fpte.planning.collision import CollisionChecker, box_signed_distance
from fpte.planning.world_model import WorldModel, geom_spheres
from fpte.robot import RobotModel

BASE = np.array([0.0, 0.0, 0.6])
TABLE_C, TABLE_H = np.array([0.65, 0.0, 0.58]), np.array([0.4, 0.5, 0.02])




def _T_base() -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = BASE
    return T


@pytest.fixture(scope="module")
def table_checker(robot: RobotModel) -> CollisionChecker:
    return CollisionChecker(robot, WorldModel.from_boxes([TABLE_C], [TABLE_H]), T_world_base=_T_base())


def _pushed_through_table(robot: RobotModel) -> np.ndarray:
    q = robot.q_home.copy()
    q[1], q[3] = np.deg2rad(-100.0), np.deg2rad(20.0)  # shoulder down, palm at z ~ 0.52
    return q


# ----------------------------------------------------------------- box SDF
def test_box_sdf_matches_brute_force_surface_sampling() -> None:
    rng = np.random.default_rng(0)
    c = np.array([0.3, -0.1, 0.5])
    R = Rotation.from_euler("xyz", [0.4, -0.7, 1.1]).as_matrix()
    h = np.array([0.1, 0.05, 0.2])
    step = 0.002
    g = [np.arange(-hi, hi + 1e-9, step) for hi in h]
    faces = []
    for ax in range(3):  # dense grid on the 6 faces, in the box frame
        o = [a for a in range(3) if a != ax]
        u, v = np.meshgrid(g[o[0]], g[o[1]], indexing="ij")
        for sgn in (-1, 1):
            f = np.zeros((u.size, 3))
            f[:, o[0]], f[:, o[1]], f[:, ax] = u.ravel(), v.ravel(), sgn * h[ax]
            faces.append(f)
    surf = np.concatenate(faces) @ R.T + c
    x_local = rng.uniform(-2.0 * h, 2.0 * h, size=(400, 3))
    x = x_local @ R.T + c
    inside = np.all(np.abs(x_local) < h, axis=1)
    brute = np.array([np.min(np.linalg.norm(surf - p, axis=1)) for p in x])
    brute[inside] *= -1
    got = box_signed_distance(
        torch.as_tensor(x), torch.as_tensor(c[None]), torch.as_tensor(R[None]), torch.as_tensor(h[None])
    )[:, 0].numpy()
    assert inside.any() and (~inside).any()
    np.testing.assert_allclose(got, brute, atol=step)  # brute force overestimates by < step/sqrt(2)
    # an SDF has unit gradient almost everywhere
    xt = torch.as_tensor(x).requires_grad_(True)
    d = box_signed_distance(xt, *(torch.as_tensor(a[None]) for a in (c, R, h)))
    (grad,) = torch.autograd.grad(d.sum(), xt)
    np.testing.assert_allclose(grad.norm(dim=-1).numpy(), 1.0, atol=1e-9)


# ----------------------------------------------------------------- table verdicts
def test_home_is_free_and_arm_through_table_collides(robot: RobotModel, table_checker) -> None:
    q = np.stack([robot.q_home, _pushed_through_table(robot)])
    assert table_checker.in_collision(q).tolist() == [False, True]
    sd = table_checker.signed_distances(table_checker.kinematics.forward(torch.as_tensor(q)).spheres)
    assert sd.world_min[0] > 0.02 and sd.world_min[1] < -0.02
    assert sd.self_min[0] > 0  # q_home is never in self-collision, by construction


def test_numpy_in_numpy_out_tensor_in_tensor_out(robot: RobotModel, table_checker) -> None:
    q = robot.q_home[None]
    out_np = table_checker.in_collision(q)
    out_t = table_checker.in_collision(torch.as_tensor(q))
    assert isinstance(out_np, np.ndarray) and out_np.dtype == bool
    assert isinstance(out_t, torch.Tensor) and out_t.dtype == torch.bool


def test_verdict_agrees_with_mujoco_contacts(robot: RobotModel, record_property) -> None:
    centers = np.stack([TABLE_C, [0.45, 0.25, 0.95]])
    halves = np.stack([TABLE_H, [0.08, 0.12, 0.1]])
    Rs = np.stack([np.eye(3), Rotation.from_euler("xyz", [0.3, -0.2, 0.7]).as_matrix()])
    checker = CollisionChecker(
        robot, WorldModel.from_boxes(centers, halves, Rs), self_collision=False, T_world_base=_T_base()
    )
    spec = robot.spec()
    spec.body(robot.base_body).pos = BASE
    for k in range(2):
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, Rs[k].flatten())
        spec.worldbody.add_geom(
            name=f"box{k}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=centers[k], quat=quat, size=halves[k]
        )
    m = spec.compile()
    d = mujoco.MjData(m)
    boxes = {m.geom(f"box{k}").id for k in range(2)}
    qadr = [m.jnt_qposadr[m.joint(j).id] for j in robot.joint_names]
    rng = np.random.default_rng(0)
    lo, hi = robot.joint_limits
    N = 400
    qs = rng.uniform(lo, hi, size=(N, robot.n_joints))  # half uniform, half around q_home
    qs[N // 2 :, :7] = robot.q_home[:7] + rng.normal(0.0, 0.6, size=(N - N // 2, 7))
    qs = np.clip(qs, lo, hi)
    ref = np.zeros(N, dtype=bool)
    for b, q in enumerate(qs):
        d.qpos[qadr] = q
        mujoco.mj_forward(m, d)
        ref[b] = any(((c.geom1 in boxes) != (c.geom2 in boxes)) and c.dist < 0 for c in d.contact[: d.ncon])
    ours = checker.in_collision(qs)
    agree = float(np.mean(ours == ref))
    record_property("mujoco_agreement", agree)
    print(f"agreement with MuJoCo contacts: {agree:.3f} ({ref.sum()} of {N} colliding)")
    assert 0.1 < ref.mean() < 0.9  # the sample exercises both verdicts
    assert agree >= 0.95
    assert np.mean(ours[ref]) >= 0.95  # hardly ever misses a real contact


def test_self_collision_pairs_and_recall(robot: RobotModel, table_checker) -> None:
    m = robot.mj_model
    bodies = np.array(robot.collision_spheres.bodies)
    pairs = table_checker.self_pairs.numpy()
    named = {frozenset(p) for p in zip(bodies[pairs[:, 0]], bodies[pairs[:, 1]], strict=True)}
    assert frozenset(("hand_root", "index_link0")) not in named  # child through a welded base
    assert frozenset(("index_link0", "index_link1")) not in named  # parent / child
    for pair in robot.excluded_pairs:
        assert frozenset(pair) not in named
    assert np.all(bodies[pairs[:, 0]] != bodies[pairs[:, 1]])
    # (nearly) every self-contact MuJoCo reports is caught
    lo, hi = robot.joint_limits
    qs = np.random.default_rng(1).uniform(lo, hi, size=(150, robot.n_joints))
    d = mujoco.MjData(m)
    ref = np.zeros(len(qs), dtype=bool)
    for b, q in enumerate(qs):
        d.qpos[robot.qpos_indices] = q
        mujoco.mj_forward(m, d)
        ref[b] = any(c.dist < 0 for c in d.contact[: d.ncon])
    sd = table_checker.signed_distances(table_checker.kinematics.forward(torch.as_tensor(qs)).spheres)
    ours = (sd.self_min < 0).numpy()
    assert ref.sum() > 10
    # not 1.0: the palm-box spheres leave its edges uncovered and sphere chains dip inside
    # capsules by a few mm (RobotModel.collision_spheres), so grazing contacts can be missed
    assert np.mean(ours[ref]) >= 0.9


def test_path_check_catches_collisions_between_waypoints(robot: RobotModel) -> None:
    qa, qb = robot.q_home.copy(), robot.q_home.copy()
    qa[0], qb[0] = -0.8, 0.8  # swing the arm about its vertical axis
    wall = WorldModel.from_boxes([[0.5, 0.0, 1.0]], [[0.1, 0.01, 0.1]])  # thin, in the way at j1 = 0
    checker = CollisionChecker(robot, wall, T_world_base=_T_base())
    path = np.stack([qa, qb])[None]
    assert not checker.in_collision(path[0]).any()
    assert checker.in_collision_path(path, substeps=1).tolist() == [False]
    assert checker.in_collision_path(path, substeps=16).tolist() == [True]
    assert checker.in_collision_path(np.stack([qa, qa])[None], substeps=16).tolist() == [False]


def test_hand_object_contact_can_be_ignored(robot: RobotModel) -> None:
    tk_checker = CollisionChecker(robot, WorldModel.from_boxes(np.zeros((0, 3)), np.zeros((0, 3))))
    palm = tk_checker.kinematics.forward(torch.as_tensor(robot.q_home[None])).palm[0, :3, 3].numpy()
    world = WorldModel.from_boxes(
        np.zeros((0, 3)), np.zeros((0, 3)), object_spheres_centers=palm[None], object_spheres_radii=[0.03]
    )
    strict = CollisionChecker(robot, world)
    lenient = CollisionChecker(robot, world, ignore_object_for_hand=True)
    assert strict.hand_sphere_mask.sum() > 0 and not strict.hand_sphere_mask.all()
    assert strict.in_collision(robot.q_home[None]).tolist() == [True]
    assert lenient.in_collision(robot.q_home[None]).tolist() == [False]


def test_fast_verdict_equals_exact_distances_with_an_object_cloud(robot: RobotModel) -> None:
    rng = np.random.default_rng(5)
    cloud = rng.normal([0.55, 0.0, 0.98], [0.03, 0.03, 0.05], size=(500, 3))  # around the palm
    world = WorldModel.from_boxes([TABLE_C], [TABLE_H]).with_object_cloud(cloud)
    checker = CollisionChecker(robot, world, margin=0.01, T_world_base=_T_base())
    lo, hi = robot.joint_limits
    qs = np.clip(robot.q_home + rng.normal(0.0, 0.3, size=(200, robot.n_joints)), lo, hi)
    sd = checker.signed_distances(checker.kinematics.forward(torch.as_tensor(qs)).spheres)
    exact = ((sd.world_min < 0) | (sd.self_min < 0)).numpy()
    assert 0.1 < float((sd.world_min < 0).float().mean()) < 0.9  # the object is often hit
    np.testing.assert_array_equal(checker.in_collision(qs), exact)


def test_cost_and_distances_equal_the_dense_expressions(robot: RobotModel) -> None:
    rng = np.random.default_rng(6)
    cloud = rng.normal([0.55, 0.0, 0.98], 0.04, size=(300, 3))
    world = WorldModel.from_boxes([TABLE_C], [TABLE_H]).with_object_cloud(cloud)
    checker = CollisionChecker(robot, world, T_world_base=_T_base(), dtype=torch.float64)
    lo, hi = robot.joint_limits
    qs = np.clip(robot.q_home + rng.normal(0.0, 0.4, size=(16, robot.n_joints)), lo, hi)
    x0 = checker.kinematics.forward(torch.as_tensor(qs)).spheres
    x0 = x0 + 1e-4 * torch.as_tensor(rng.normal(size=x0.shape))  # no exact ties (mirrored spheres)
    r = checker.sphere_radii
    oc, orad = torch.tensor(world.object_spheres_centers), torch.tensor(world.object_spheres_radii)
    i, j = checker.self_pairs[:, 0], checker.self_pairs[:, 1]
    eta, eta_self = 0.03, 0.01

    def dense(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        d_box = box_signed_distance(x, checker.box_centers, checker.box_rotations, checker.box_half_sizes)
        d_box = d_box - r[:, None]
        d_obj = ((x[:, :, None] - oc).norm(dim=-1) - orad - r[:, None]).amin(-1)
        d_self = (x[:, i] - x[:, j]).norm(dim=-1) - r[i] - r[j]
        cost = (
            ((eta - d_box).clamp(min=0) ** 2).sum((1, 2))
            + ((eta - d_obj).clamp(min=0) ** 2).sum(-1)
            + ((eta_self - d_self).clamp(min=0) ** 2).sum(-1)
        )
        return cost, torch.minimum(d_box.amin((1, 2)), d_obj.amin(-1)), d_self.amin(-1)

    xa = x0.clone().requires_grad_(True)
    xb = x0.clone().requires_grad_(True)
    cost_ref, world_ref, self_ref = dense(xa)
    cost = checker.collision_cost(xb, eta, eta_self)
    assert (cost_ref > 0).all()
    np.testing.assert_allclose(cost.detach().numpy(), cost_ref.detach().numpy(), rtol=1e-9, atol=1e-12)
    (ga,) = torch.autograd.grad(cost_ref.sum(), xa, retain_graph=True)
    (gb,) = torch.autograd.grad(cost.sum(), xb)
    np.testing.assert_allclose(gb.numpy(), ga.numpy(), atol=1e-9)
    sd = checker.signed_distances(xb)
    np.testing.assert_allclose(sd.world_min.detach().numpy(), world_ref.detach().numpy(), atol=1e-9)
    np.testing.assert_allclose(sd.self_min.detach().numpy(), self_ref.detach().numpy(), atol=1e-9)
    (ga,) = torch.autograd.grad((world_ref + self_ref).sum(), xa)
    (gb,) = torch.autograd.grad((sd.world_min + sd.self_min).sum(), xb)
    np.testing.assert_allclose(gb.numpy(), ga.numpy(), atol=1e-9)


def test_collision_cost_gradient_pushes_out(robot: RobotModel, table_checker) -> None:
    q = torch.as_tensor(np.stack([robot.q_home, _pushed_through_table(robot)])).float()
    q.requires_grad_(True)
    cost = table_checker.collision_cost(table_checker.kinematics.forward(q).spheres, 0.02)
    assert cost[0].item() == 0.0 and cost[1].item() > 0.0
    (grad,) = torch.autograd.grad(cost.sum(), q)
    assert bool(torch.isfinite(grad).all())
    assert grad[0].abs().max() == 0 and grad[1].abs().max() > 0
    with torch.no_grad():  # a small step down the gradient lowers the cost
        q2 = q - 1e-2 * grad / grad.norm()
        cost2 = table_checker.collision_cost(table_checker.kinematics.forward(q2).spheres, 0.02)
    assert cost2[1] < cost[1]


def test_bad_inputs_raise(robot: RobotModel, table_checker) -> None:
    S, J = len(robot.collision_spheres), robot.n_joints
    with pytest.raises(ShapeError):
        table_checker.signed_distances(torch.zeros(2, S - 1, 3))
    bad = torch.zeros(2, S, 3)
    bad[0, 3, 1] = float("nan")
    with pytest.raises(NonFiniteError):
        table_checker.collision_cost(bad)
    with pytest.raises(ShapeError):
        table_checker.in_collision(np.zeros((3, J + 1)))
    q = np.zeros((2, J))
    q[1, 0] = np.inf
    with pytest.raises(NonFiniteError):
        table_checker.in_collision(q)
    with pytest.raises(ShapeError):
        table_checker.in_collision_path(np.zeros((2, J)))
    with pytest.raises(ShapeError):
        WorldModel.from_boxes([[0, 0, 0]], [[1, 1]])
    with pytest.raises(NonFiniteError):
        WorldModel.from_boxes([[0, 0, np.nan]], [[1, 1, 1]])
    with pytest.raises(ConfigError):
        WorldModel.from_boxes([[0, 0, 0]], [[1, 1, 1]], rotations=[2 * np.eye(3)])
    with pytest.raises(PerceptionError):
        WorldModel.from_boxes([[0, 0, 0]], [[1, 1, 1]]).with_object_cloud(np.zeros((0, 3)))


# ----------------------------------------------------------------- world model
def test_object_cloud_voxelization_covers_the_cloud() -> None:
    rng = np.random.default_rng(2)
    pts = rng.normal([0.6, 0.0, 0.65], 0.03, size=(2000, 3))
    w = WorldModel.from_boxes([TABLE_C], [TABLE_H]).with_object_cloud(pts, radius=0.01, voxel=0.01)
    n_vox = len(np.unique(np.floor(pts / 0.01), axis=0))
    assert w.n_object_spheres == n_vox < len(pts)
    nearest = np.min(np.linalg.norm(pts[:, None] - w.object_spheres_centers[None], axis=-1), axis=1)
    assert nearest.max() <= 0.01 * np.sqrt(3)
    assert w.without_object().n_object_spheres == 0 and w.without_object().n_boxes == 1
    with pytest.raises(ValueError):
        w.object_spheres_centers[0, 0] = 1.0  # read-only


def _inside(kind: str, size: np.ndarray, x: np.ndarray) -> np.ndarray:
    if kind == "box":
        return np.all(np.abs(x) <= size, axis=1)
    if kind == "cylinder":
        return (np.hypot(x[:, 0], x[:, 1]) <= size[0]) & (np.abs(x[:, 2]) <= size[1])
    if kind == "capsule":
        z = np.clip(x[:, 2], -size[1], size[1])
        return np.hypot(np.hypot(x[:, 0], x[:, 1]), x[:, 2] - z) <= size[0]
    if kind == "ellipsoid":
        return np.sum((x / size) ** 2, axis=1) <= 1
    return np.all(np.abs(x) <= 0.03, axis=1)  # mesh: the cube below


@pytest.mark.parametrize("kind", ["box", "cylinder", "capsule", "ellipsoid", "mesh"])
def test_object_geom_spheres_cover_the_geom(kind: str) -> None:
    spec = mujoco.MjSpec()
    size = {
        "box": [0.03, 0.05, 0.08],
        "cylinder": [0.04, 0.06, 0],
        "capsule": [0.03, 0.05, 0],
        "ellipsoid": [0.03, 0.05, 0.07],
        "mesh": [0, 0, 0],
    }[kind]
    quat = np.roll(Rotation.from_euler("xyz", [0.3, 0.5, -0.2]).as_quat(), 1)
    body = spec.worldbody.add_body(name="obj", pos=[0.5, 0.1, 0.7], quat=quat)
    geom = body.add_geom(type=getattr(mujoco.mjtGeom, f"mjGEOM_{kind.upper()}"), size=size)
    if kind == "mesh":
        cube = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * 0.03
        spec.add_mesh(name="cube", uservert=cube.ravel().astype(np.float32))
        geom.meshname = "cube"
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    voxel = 0.01
    c, r = geom_spheres(m, d, 0, voxel)
    R, p = d.geom_xmat[0].reshape(3, 3), d.geom_xpos[0]
    s = m.geom_size[0]
    rng = np.random.default_rng(3)
    x = rng.uniform(-0.1, 0.1, size=(8000, 3))
    inside = _inside(kind, s, x)
    xw = x @ R.T + p
    covered = np.any(np.linalg.norm(xw[:, None] - c[None], axis=-1) <= r, axis=1)
    assert inside.sum() > 100
    assert covered[inside].mean() >= 0.995  # the spheres fill the geom ...
    far = ~_inside(kind, s + 1.5 * voxel, x) if kind != "mesh" else np.any(np.abs(x) > 0.045, axis=1)
    assert not covered[far].any()  # ... and reach at most ~0.87 voxel past its surface


def test_from_scene_reads_table_obstacles_floor_and_object(robot: RobotModel) -> None:
    scene_mod = pytest.importorskip("fpte.scene.scene")
    cfg_mod = pytest.importorskip("fpte.scene.scene_config")
    table = cfg_mod.TableConfig()
    cfg = cfg_mod.SceneConfig(obstacles=cfg_mod.shelf_obstacles(table), settle_time=0.05)
    scene = scene_mod.build_scene(cfg, robot)
    w = WorldModel.from_scene(scene)
    names = dict(zip(w.box_names, range(w.n_boxes), strict=True))
    for n in ("floor", "pedestal", "table_top", "table_leg0", "obstacle_shelf_top"):
        assert n in names
    f = names["floor"]
    assert w.box_centers[f, 2] + w.box_half_sizes[f, 2] == pytest.approx(0.0)
    t = names["table_top"]
    np.testing.assert_allclose(w.box_centers[t], TABLE_C, atol=1e-9)
    np.testing.assert_allclose(w.box_half_sizes[t], TABLE_H, atol=1e-9)
    assert w.n_object_spheres > 0
    obj_xy = scene.model.body_pos[scene.object_body_ids[0]][:2]
    assert np.linalg.norm(w.object_spheres_centers.mean(0)[:2] - obj_xy) < 0.05
    static = WorldModel.from_scene(scene, include_objects=False)
    assert static.n_object_spheres == 0 and static.n_boxes == w.n_boxes
    # verdicts against the static scene agree with MuJoCo's contacts in the scene itself
    # (the shelf preset's top board cuts through the fingers at q_home, so both verdicts occur)
    checker = CollisionChecker(robot, static, self_collision=False, T_world_base=scene.T_world_base)
    m = scene.model
    d = scene.new_data()
    robot_geoms = set(scene.robot_geoms.tolist())
    objects = {int(g) for gs in scene.object_geoms for g in gs}
    lo, hi = robot.joint_limits
    rng = np.random.default_rng(4)
    qs = np.clip(robot.q_home + rng.normal(0.0, 0.5, size=(60, robot.n_joints)), lo, hi)
    qs[:2] = robot.q_home, _pushed_through_table(robot)
    ref = np.zeros(len(qs), dtype=bool)
    for b, q in enumerate(qs):
        scene.set_robot_q(d, q)
        mujoco.mj_forward(m, d)
        for c in d.contact[: d.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            if (g1 in robot_geoms) != (g2 in robot_geoms) and not {g1, g2} & objects and c.dist < 0:
                ref[b] = True
    ours = checker.in_collision(qs)
    print(f"scene agreement with MuJoCo: {np.mean(ours == ref):.3f} ({ref.sum()} of {len(qs)})")
    assert ours[1] and ref[1]
    assert 0.1 < ref.mean() < 0.9
    assert np.mean(ours == ref) >= 0.95


def _every_dense_sample_checked(checker: CollisionChecker, q: np.ndarray, substeps: int) -> np.ndarray:
    """The path verdict [B] the slow way: every waypoint and every in-between sample."""
    B, _, J = q.shape
    s = np.arange(substeps) / substeps
    seg = q[:, :-1, None] + s[:, None] * (q[:, 1:, None] - q[:, :-1, None])
    dense = np.concatenate([seg.reshape(B, -1, J), q[:, -1:]], 1)
    return checker.in_collision(dense.reshape(-1, J)).reshape(B, -1).any(1)


def test_path_check_skipping_repeats_matches_full_dense_check(robot: RobotModel) -> None:
    """Held terminal states and tiny segments are skipped; the verdict must not change."""
    world = WorldModel.from_boxes([[0.65, 0.0, 0.58]], [[0.4, 0.5, 0.02]])
    checker = CollisionChecker(robot, world)
    rng = np.random.default_rng(0)
    lo, hi = robot.joint_limits
    q = rng.uniform(lo, hi, (64, 6, robot.n_joints))
    q[:, 3:] = q[:, 2:3]  # hold the state like a padded trajectory
    q[:10, 1] = q[:10, 0] + 1e-4  # a tiny first segment
    fast = checker.in_collision_path(q, substeps=4)
    full = _every_dense_sample_checked(checker, q, substeps=4)
    np.testing.assert_array_equal(fast, full)
    assert 0 < full.sum() < 64


def test_sweep_bounds_hold_along_random_segments(robot: RobotModel) -> None:
    """The certified-free shortcut of the path check rests on two bounds: no sphere moves
    farther than `sweep_bound`, and no allowed self pair's distance changes by more than its
    pair lever sum. Measured on densely sampled random joint-space segments."""
    checker = CollisionChecker(robot, WorldModel.from_boxes([TABLE_C], [TABLE_H]), T_world_base=_T_base())
    rng = np.random.default_rng(3)
    lo, hi = robot.joint_limits
    q0 = rng.uniform(lo, hi, (32, robot.n_joints))
    q1 = np.clip(q0 + rng.normal(0, 0.3, q0.shape), lo, hi)
    u = np.linspace(0, 1, 41)
    path = q0[:, None] + u[:, None] * (q1 - q0)[:, None]  # [32, 41, J]
    kin = checker.kinematics
    x = kin.forward(torch.as_tensor(path.reshape(-1, robot.n_joints), dtype=torch.float64)).spheres
    x = x.view(32, 41, -1, 3).numpy()
    moved = np.linalg.norm(x - x[:, :1], axis=-1).max(1)  # [32, S]
    bound = checker.sweep_bound(torch.as_tensor(q1 - q0)).numpy()
    assert np.all(moved <= bound + 1e-5)
    assert np.mean(moved / np.maximum(bound, 1e-9)) > 0.1  # not vacuous
    pa, pb = checker.self_pairs[:, 0].numpy(), checker.self_pairs[:, 1].numpy()
    dist = np.linalg.norm(x[:, :, pa] - x[:, :, pb], axis=-1)  # [32, 41, P]
    change = np.abs(dist - dist[:, :1]).max(1)
    pair_bound = np.abs(q1 - q0) @ checker._lever_pairs.numpy().astype(np.float64)
    assert np.all(change <= pair_bound + 1e-5)


def test_certified_path_check_matches_dense_samples_near_obstacles(robot: RobotModel) -> None:
    """Smooth paths that graze the table and the object: the shortcut must not change a verdict."""
    cloud = np.random.default_rng(5).normal([0.6, 0.0, 0.68], 0.03, (300, 3))
    world = WorldModel.from_boxes([TABLE_C], [TABLE_H]).with_object_cloud(cloud)
    checker = CollisionChecker(robot, world, margin=0.005, T_world_base=_T_base())
    rng = np.random.default_rng(4)
    lo, hi = robot.joint_limits
    a = np.clip(robot.q_home + rng.normal(0, 0.4, (48, robot.n_joints)), lo, hi)
    b = np.clip(robot.q_home + rng.normal(0, 0.8, (48, robot.n_joints)), lo, hi)
    u = np.linspace(0, 1, 30)[:, None]
    q = a[:, None] + (3 * u**2 - 2 * u**3) * (b - a)[:, None]
    fast = checker.in_collision_path(q, substeps=4)
    full = _every_dense_sample_checked(checker, q, substeps=4)
    np.testing.assert_array_equal(fast, full)
    assert 0 < full.sum() < 48


def test_clear_prefix_stops_before_the_path_comes_close(robot: RobotModel, table_checker) -> None:
    """A path from home down through the table: the prefix ends at a waypoint that is still at
    least the clearance away, and the next one is not; a clearance of 0 reaches further."""
    q_in = _pushed_through_table(robot)
    u = np.linspace(0, 1, 40)[:, None]
    path = robot.q_home + u * (q_in - robot.q_home)
    qs = np.stack([path, np.repeat(robot.q_home[None], 40, 0)])
    far = table_checker.clear_prefix(qs, 0.05)
    near = table_checker.clear_prefix(qs, 0.0)
    assert far[1] == 39  # never moves: all clear
    x = table_checker.kinematics.forward(torch.as_tensor(path, dtype=torch.float32)).spheres
    d = table_checker.signed_distances(x).world_min.numpy()
    assert np.all(d[: far[0] + 1] >= 0.05)
    assert 0 < far[0] < near[0] < 39
    assert d[near[0] + 1] < 0.05 or d[far[0] + 1] < 0.05
    with pytest.raises(ConfigError):
        table_checker.clear_prefix(qs, -1.0)

"""The compiled core (numba): its forward kinematics against MuJoCo, its collision verdicts
against the tensor checker, and its fabrics rollout against the tensor rollout."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch
from planning_worlds import OBJECT, T_base, scene_world, targets_for

from fpte.errors import ConfigError
from fpte.planning.collision import CollisionChecker
from fpte.planning.fabrics import FabricsConfig, FabricsPlanner
from fpte.planning.problems import palm_targets_around
from fpte.planning.world_model import WorldModel
from fpte.robot import RobotModel
from fpte.robot.numba_kinematics import HAVE_NUMBA, PackedTree
from fpte.robot.torch_kinematics import TorchKinematics

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")


class TensorVerdicts:
    """A checker's tensor verdicts (the oracle of the compiled ones) for numpy inputs."""

    def __init__(self, checker: CollisionChecker) -> None:
        self.checker = checker

    def in_collision(self, q: np.ndarray) -> np.ndarray:
        return self.checker.in_collision(torch.as_tensor(q)).cpu().numpy()

    def in_collision_path(self, qs: np.ndarray, substeps: int = 4) -> np.ndarray:
        return self.checker.in_collision_path(torch.as_tensor(qs), substeps).cpu().numpy()


@pytest.fixture(scope="module")
def world() -> WorldModel:
    return scene_world([([0.45, 0.25, 0.75], [0.05, 0.05, 0.15])])


def _random_q(robot: RobotModel, n: int, seed: int) -> np.ndarray:
    lo, hi = robot.joint_limits
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, robot.n_joints))


def test_packed_tree_matches_mujoco_and_the_tensor_tree(robot: RobotModel) -> None:
    """Body frames equal MuJoCo's ``mj_kinematics`` (base at the origin) and the sphere centres
    equal `TorchKinematics` in float64, to round-off."""
    tree = PackedTree.from_robot(robot)
    q = _random_q(robot, 16, 0)
    R, p, x = tree.forward(q)
    m = robot.mj_model
    d = mujoco.MjData(m)
    cols = [int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]) for j in robot.joint_names]
    base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.base_body)
    for i in range(len(q)):
        d.qpos[:] = m.qpos0
        d.qpos[cols] = q[i]
        mujoco.mj_kinematics(m, d)
        # the tree places the base at T_world_base (identity here), MuJoCo at its body_pos
        T0 = np.eye(4)
        T0[:3, :3], T0[:3, 3] = d.xmat[base].reshape(3, 3), d.xpos[base]
        Tinv = np.linalg.inv(T0)
        for b in range(1, m.nbody):
            if b < base:
                continue
            Tb = Tinv @ np.block([[d.xmat[b].reshape(3, 3), d.xpos[b][:, None]], [np.zeros((1, 3)), 1.0]])
            np.testing.assert_allclose(R[i, b], Tb[:3, :3], atol=1e-9)
            np.testing.assert_allclose(p[i, b], Tb[:3, 3], atol=1e-9)
    tk = TorchKinematics(robot, dtype=torch.float64)
    with torch.no_grad():
        ref = tk.forward(torch.as_tensor(q)).spheres.numpy()
    np.testing.assert_allclose(x, ref, atol=1e-12)


@pytest.mark.parametrize(
    "rules",
    [
        {},
        {"ignore_object_for_hand": True},
        {"self_collision": False, "margin": 0.01},
    ],
)
def test_compiled_verdicts_equal_the_tensor_checker(
    robot: RobotModel, world: WorldModel, rules: dict
) -> None:
    """On random configurations (most hit the table or fold into themselves) and on paths
    around the object, the compiled verdicts are the float64 tensor checker's, one for one."""
    kw = {"margin": 0.005, **rules}
    fast = CollisionChecker(robot, world, T_world_base=T_base(), dtype=torch.float64, **kw)
    slow = TensorVerdicts(CollisionChecker(robot, world, T_world_base=T_base(), dtype=torch.float64, **kw))
    assert fast.fused is not None
    q = _random_q(robot, 3000, 1)
    # and configurations near the object: the home pose moved toward it a little at a time
    near = robot.q_home + np.random.default_rng(2).normal(0.0, 0.35, size=(1500, robot.n_joints))
    q = np.clip(np.concatenate([q, near]), *robot.joint_limits)
    a, b = fast.in_collision(q), slow.in_collision(q)
    assert 0.05 < a.mean() < 0.95  # both outcomes are exercised
    np.testing.assert_array_equal(a, b)
    # paths: straight lines between random pairs, 12 waypoints each
    rng = np.random.default_rng(3)
    ends = np.clip(robot.q_home + rng.normal(0.0, 0.5, size=(2, 200, robot.n_joints)), *robot.joint_limits)
    s = np.linspace(0.0, 1.0, 12)[None, :, None]
    paths = ends[0][:, None] + s * (ends[1] - ends[0])[:, None]
    paths[:20, 6:] = paths[:20, 6:7]  # held terminal states are checked once
    pa, pb = fast.in_collision_path(paths, substeps=4), slow.in_collision_path(paths, substeps=4)
    assert 0.05 < pa.mean() < 0.95
    np.testing.assert_array_equal(pa, pb)


@pytest.mark.parametrize("clearance", [0.0, 0.02])
def test_compiled_clear_prefix_equals_the_tensor_one(
    robot: RobotModel, world: WorldModel, clearance: float
) -> None:
    """The data engine's free-space prefix (which waypoints need no physics) from the compiled
    kernel and from the float64 tensors: the same index for every path, paths that run from
    home toward the object and the table (so the prefix ends at every depth), the hand also
    ignoring the object."""
    rng = np.random.default_rng(7)
    lo, hi = robot.joint_limits
    ends = np.clip(robot.q_home + rng.normal(0.0, 0.7, size=(60, robot.n_joints)), lo, hi)
    s = np.linspace(0.0, 1.0, 60)[None, :, None]
    paths = robot.q_home + s * (ends - robot.q_home)[:, None]
    for rules in ({}, {"ignore_object_for_hand": True}):
        kw = {"margin": 0.005, "self_collision": False, **rules}
        fast = CollisionChecker(robot, world, T_world_base=T_base(), dtype=torch.float64, **kw)
        a = fast.clear_prefix(paths, clearance)
        b = fast.clear_prefix(paths, clearance, compiled=False)
        assert a.dtype.kind == "i" and a.shape == (60,)
        np.testing.assert_array_equal(a, b)
        assert len(np.unique(a)) > 5 and (a == 59).any() and (a < 59).any()


@pytest.mark.parametrize("clearance", [0.0, 0.02])
def test_a_prefix_certified_in_pieces_is_clear_at_dense_samples_and_longer(
    robot: RobotModel, world: WorldModel, clearance: float
) -> None:
    """``max_split``: segments the whole-segment bound cannot certify are cut into pieces. The
    prefix it certifies is never shorter than the whole-segment one, is longer on fast paths
    (few waypoints), and every configuration densely sampled along it (20 per segment) keeps
    each sphere at least min(its start distance, clearance) beyond the margin from the world."""
    rng = np.random.default_rng(8)
    lo, hi = robot.joint_limits
    ends = np.clip(robot.q_home + rng.normal(0.0, 0.7, size=(80, robot.n_joints)), lo, hi)
    s = np.linspace(0.0, 1.0, 30)[None, :, None]
    paths = robot.q_home + s * (ends - robot.q_home)[:, None]
    chk = CollisionChecker(
        robot, world, T_world_base=T_base(), dtype=torch.float64, margin=0.005, self_collision=False
    )
    whole = chk.clear_prefix(paths, clearance)
    split = chk.clear_prefix(paths, clearance, max_split=16)
    assert np.all(split >= whole) and (split > whole).sum() >= 20
    u = np.linspace(0.0, 1.0, 21)[None, :, None]
    starts, dense, owner = [], [], []
    for k in np.flatnonzero(split > whole)[:25]:  # the prefixes the pieces added to
        n = int(split[k])
        seg = paths[k, :n, None] + u * (paths[k, 1 : n + 1, None] - paths[k, :n, None])
        starts.append(paths[k, 0])
        dense.append(seg.reshape(-1, robot.n_joints))
        owner.append(np.full(len(dense[-1]), len(starts) - 1))
    with torch.no_grad():
        sph = chk.kinematics.forward
        d0 = chk._sphere_world(sph(torch.as_tensor(np.stack(starts))).spheres, prefilter=True).numpy()
        d = chk._sphere_world(sph(torch.as_tensor(np.concatenate(dense))).spheres, prefilter=True).numpy()
    held = np.minimum(d0, clearance)[np.concatenate(owner)]
    assert len(starts) >= 20 and np.all(d - held >= -1e-12)
    with pytest.raises(ConfigError):
        chk.clear_prefix(torch.as_tensor(paths), clearance, max_split=4)


def test_compiled_path_check_finds_a_hit_between_waypoints(robot: RobotModel, world: WorldModel) -> None:
    """Segments whose two ends are free but whose midpoint collides are paths in collision
    with two substeps and free with one (waypoints only)."""
    chk = CollisionChecker(robot, world, T_world_base=T_base())
    rng = np.random.default_rng(7)
    a = np.clip(robot.q_home + rng.normal(0.0, 0.6, size=(4000, robot.n_joints)), *robot.joint_limits)
    b = np.clip(robot.q_home + rng.normal(0.0, 0.6, size=(4000, robot.n_joints)), *robot.joint_limits)
    mid = 0.5 * (a + b)
    pick = ~chk.in_collision(a) & ~chk.in_collision(b) & chk.in_collision(mid)
    assert pick.sum() >= 5
    paths = np.stack([a[pick], b[pick]], 1)
    assert chk.in_collision_path(paths, substeps=2).all()
    assert not chk.in_collision_path(paths, substeps=1).any()


@pytest.fixture(scope="module")
def plans(robot: RobotModel, world: WorldModel) -> dict[str, object]:
    Ts = palm_targets_around(OBJECT, 10, np.random.default_rng(5))
    targets = targets_for(robot, Ts)
    out = {}
    for backend in ("cpu", "torch"):  # free steps off: the tensor backend evaluates every step
        cfg = FabricsConfig(backend=backend, dtype="float64", free_step_factor=1)
        out[backend] = FabricsPlanner(robot, T_base(), config=cfg).plan(robot.q_home, targets, world)
    free = FabricsPlanner(robot, T_base(), config=FabricsConfig())
    out["cpu_free"] = free.plan(robot.q_home, targets, world)
    return out


def test_fused_rollout_equals_the_tensor_rollout(plans: dict) -> None:
    """Step for step the same policy: the same number of steps and copy steps, trajectories
    equal to float64 round-off, the same verdicts."""
    a, b = plans["cpu"], plans["torch"]
    assert a.timings["steps"] == b.timings["steps"]
    assert a.timings["copy_steps"] == b.timings["copy_steps"]
    assert a.trajectories.shape == b.trajectories.shape
    np.testing.assert_allclose(a.trajectories, b.trajectories, atol=1e-8)
    np.testing.assert_array_equal(a.reached, b.reached)
    np.testing.assert_array_equal(a.collision_free, b.collision_free)
    assert a.reached.sum() >= 3  # the comparison covers targets that are reached


def test_free_steps_skip_evaluations_and_keep_the_outcome(plans: dict) -> None:
    """The default CPU rollout's free steps: far fewer policy evaluations than steps, about
    the reached targets of the rollout that evaluates every step, the same verdicts."""
    every, free = plans["cpu"], plans["cpu_free"]
    assert every.timings["copy_evaluations"] == every.timings["copy_steps"]
    assert free.timings["copy_evaluations"] < 0.85 * free.timings["copy_steps"]
    assert free.reached.sum() >= 3 and abs(int(free.reached.sum()) - int(every.reached.sum())) <= 1
    np.testing.assert_array_equal(free.collision_free, every.collision_free)
    with pytest.raises(ConfigError, match="free_step_factor"):
        FabricsConfig(free_step_factor=3)


def test_arrived_copies_end_inside_the_reach_threshold(plans: dict) -> None:
    """With the arrival stop the reached copies end inside the reach threshold."""
    on = plans["cpu"]
    assert on.reached.sum() >= 3
    assert np.all(on.position_error[on.reached] <= on.threshold.position_m)
    assert on.timings["copy_steps"] < on.timings["steps"] * len(on)


def test_backend_is_validated_and_resolved(robot: RobotModel) -> None:
    with pytest.raises(ConfigError, match="backend"):
        FabricsConfig(backend="jax")
    assert FabricsPlanner(robot, T_base()).backend == "cpu"
    assert FabricsPlanner(robot, T_base(), config=FabricsConfig(backend="torch")).backend == "torch"
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError):
            FabricsPlanner(robot, T_base(), config=FabricsConfig(backend="cpu", device="cuda"))


def test_rrt_state_checker_answers_through_the_compiled_verdicts(
    robot: RobotModel, world: WorldModel
) -> None:
    """The sampling planners' one-state-at-a-time checker gives the tensor checker's verdicts."""
    from fpte.planning.rrt import StateChecker

    chk = CollisionChecker(robot, world, margin=0.005, T_world_base=T_base(), dtype=torch.float64)
    fast = StateChecker(chk, T_base())
    assert fast.fused is not None
    q = _random_q(robot, 400, 11)
    ref = TensorVerdicts(chk).in_collision(q)
    single = np.array([fast.in_collision(qi[None])[0] for qi in q])
    np.testing.assert_array_equal(single, ref)
    np.testing.assert_array_equal(fast.in_collision(q), ref)
    assert 0.05 < single.mean() < 0.95


def test_fused_trajopt_equals_the_autograd_loop(robot: RobotModel, world: WorldModel) -> None:
    """One seed per goal (several seeds share a terminal state, so their float ties may break
    either way): the same iterations and path evaluations, the same reached and collision-free
    verdicts, and trajectories equal to round-off on most goals (Adam's normalised steps can
    grow a round-off difference over many iterations)."""
    from fpte.planning.trajopt import TrajOptConfig, TrajOptPlanner

    Ts = palm_targets_around(OBJECT, 8, np.random.default_rng(5))
    targets = targets_for(robot, Ts)
    res = {}
    for backend in ("cpu", "torch"):
        cfg = TrajOptConfig(backend=backend, dtype="float64", device="cpu", seeds=1)
        res[backend] = TrajOptPlanner(robot, T_base(), config=cfg).plan(robot.q_home, targets, world)
    a, b = res["cpu"], res["torch"]
    assert a.timings["iterations"] == b.timings["iterations"]
    assert a.timings["trajectory_evaluations"] == b.timings["trajectory_evaluations"]
    np.testing.assert_array_equal(a.reached, b.reached)
    np.testing.assert_array_equal(a.collision_free, b.collision_free)
    assert a.trajectories.shape == b.trajectories.shape
    close = np.abs(a.trajectories - b.trajectories).max(axis=(1, 2)) < 1e-9
    assert close.sum() >= 6
    assert a.reached.sum() >= 3


def test_fused_trajopt_gradient_equals_autograd(robot: RobotModel, world: WorldModel) -> None:
    """The closed-form gradient of one path's cost (collision hinges active) equals autograd's
    through the tensor cost."""
    import math

    from fpte.planning.collision import PackedWorld, SelfPairs
    from fpte.planning.trajopt import TrajOptConfig, TrajOptPlanner
    from fpte.planning.trajopt.config import activation_profile
    from fpte.planning.trajopt.cpu import _path_cost, trajopt_config_vector

    c = TrajOptConfig(backend="torch", dtype="float64", device="cpu")
    p = TrajOptPlanner(robot, T_base(), config=c)
    chk = CollisionChecker(robot, world, margin=0.005, T_world_base=T_base(), dtype=torch.float64)
    T1, J, A = c.n_waypoints - 1, robot.n_joints, robot.n_arm
    rng = np.random.default_rng(0)
    Ts = palm_targets_around(OBJECT, 1, rng)
    goal_q = robot.q_home + rng.normal(0, 0.3, J)
    line = np.linspace(0, 1, T1 + 1)[1:, None] * (goal_q - robot.q_home)
    x = robot.q_home + line + rng.normal(0, 0.02, (T1, J))
    x = np.clip(x, *robot.joint_limits)
    pairs = SelfPairs.from_checker(chk, torch.float64, torch.device("cpu"))
    xt = torch.tensor(x[None], requires_grad=True)
    q0 = torch.tensor(robot.q_home)
    with torch.no_grad():
        sph0 = p._torch.tkin.forward(q0[None]).spheres[0]
    th = torch.tensor(robot.theta_open[None])
    gp, gR = torch.tensor(Ts[:, :3, 3]), torch.tensor(Ts[:, :3, :3])
    total, clear, pe, re = p._torch._costs(xt, q0, sph0, gp, gR, th, chk, pairs, c.activation_distance + 0.02)
    (g,) = torch.autograd.grad(total.sum(), xt)
    assert float(clear.detach()[0]) < c.activation_distance  # some hinge is active
    tree = p.core.packed
    pw = PackedWorld.from_checker(chk, tree, pairs)
    cfg = trajopt_config_vector(c, 0.005, math.radians(14.0), c.activation_distance + 0.02, chk.margin)
    scale = activation_profile(c, T1)
    S, nb = len(tree.sphere_body), len(tree.parent)
    grad = np.zeros((T1, J))
    lo, hi = robot.joint_limits
    out = _path_cost(
        x, robot.q_home.astype(float), Ts[0, :3, 3].copy(), Ts[0, :3, :3].copy(),
        robot.theta_open.astype(float), scale,
        *tree.kernel_args,
        *pw.kernel_args,
        lo.astype(float), hi.astype(float), A, cfg,
        np.empty((nb, 3, 3)), np.empty((nb, 3)), np.empty((T1 + 1, S, 3)), np.zeros((T1 + 1, nb, 3)),
        np.zeros((T1 + 1, J, 3)), np.zeros((T1 + 1, J, 3)), np.empty((S, 3)), np.zeros((nb, 3)),
        np.zeros(len(pw.box_c), dtype=bool), grad,
    )  # fmt: skip
    np.testing.assert_allclose(out[0], float(total.detach()[0]), rtol=1e-12)
    np.testing.assert_allclose(out[2:], [float(pe[0]), float(re[0])], rtol=1e-12)
    np.testing.assert_allclose(grad, g[0].numpy(), atol=1e-9 * float(g.abs().max()))


def test_compiled_verdicts_with_object_spheres_of_several_radii(robot: RobotModel) -> None:
    """The nearest object sphere by squared distance holds only for one radius; with several
    the kernels take the exact surface distance: verdicts still equal the tensor checker's."""
    w = scene_world()
    r = np.random.default_rng(4).uniform(0.008, 0.025, size=len(w.object_spheres_radii))
    c = w.object_spheres_centers
    w = WorldModel.from_boxes(
        w.box_centers, w.box_half_sizes, object_spheres_centers=c, object_spheres_radii=r
    )
    kw = dict(margin=0.005, T_world_base=T_base(), dtype=torch.float64)
    fast = CollisionChecker(robot, w, **kw)
    slow = TensorVerdicts(CollisionChecker(robot, w, **kw))
    assert fast.fused is not None and not fast.fused.world.obj_equal
    near = robot.q_home + np.random.default_rng(5).normal(0.0, 0.35, size=(3000, robot.n_joints))
    q = np.clip(near, *robot.joint_limits)
    a = fast.in_collision(q)
    np.testing.assert_array_equal(a, slow.in_collision(q))
    assert 0.05 < a.mean() < 0.95


def test_compiled_self_verdicts_on_folded_hands_equal_the_tensor_checker(
    robot: RobotModel, world: WorldModel
) -> None:
    """Fingers folded into each other and into the palm (the arm near home): the
    self pairs' runs, skipped whole when a sphere clears the other body's bound, give the
    tensor checker's verdicts one for one."""
    fast = CollisionChecker(robot, world, T_world_base=T_base(), dtype=torch.float64)
    slow = TensorVerdicts(CollisionChecker(robot, world, T_world_base=T_base(), dtype=torch.float64))
    rng = np.random.default_rng(7)
    lo, hi = robot.joint_limits
    q = np.tile(robot.q_home, (4000, 1))
    A = robot.n_arm
    q[:, A:] = rng.uniform(lo[A:], hi[A:], size=(4000, robot.n_hand))
    q[2000:, :A] += rng.normal(0.0, 0.8, size=(2000, A))  # and the hand folded toward the arm
    q = np.clip(q, lo, hi)
    a, b = fast.in_collision(q), slow.in_collision(q)
    assert 0.05 < a.mean() < 0.95
    np.testing.assert_array_equal(a, b)

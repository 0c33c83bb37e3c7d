"""The fabrics planner: closed-form distances and Jacobians against references, reach on feasible
targets, unreachable targets, collision freedom under a dense re-check, limits, an obstacle on
the path, batch sizes and determinism."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import torch
from planning_worlds import OBJECT, T_base, bad_targets, scene_world, targets_for

from fpte.errors import ConfigError
from fpte.planning.collision import CollisionChecker, SelfPairs, world_distances
from fpte.planning.fabrics import FabricsConfig, FabricsPlanner
from fpte.planning.goal_ik import solve_goal_ik
from fpte.planning.planner import PlanResult, hold_before_first_collision, make_planner
from fpte.planning.problems import palm_targets_around
from fpte.planning.world_model import WorldModel
from fpte.robot import RobotModel
from fpte.robot.kinematics import BatchKinematics
from fpte.robot.torch_kinematics import HingeJacobians, TorchKinematics

K_SCENE = 24


@pytest.fixture(scope="module", autouse=True)
def one_thread() -> Iterator[None]:
    """Small batched ops: one intra-op thread is fastest on a shared 2-core machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def world() -> WorldModel:
    return scene_world()


@pytest.fixture(scope="module")
def checker(robot: RobotModel, world: WorldModel) -> CollisionChecker:
    return CollisionChecker(robot, world, T_world_base=T_base())


@pytest.fixture(scope="module")
def planner(robot: RobotModel) -> FabricsPlanner:
    p = make_planner("fabrics", robot, T_base())
    assert isinstance(p, FabricsPlanner)
    return p


@pytest.fixture(scope="module")
def good_Ts() -> np.ndarray:
    return palm_targets_around(OBJECT, K_SCENE, np.random.default_rng(0))


@pytest.fixture(scope="module")
def feasible(robot: RobotModel, checker: CollisionChecker, good_Ts: np.ndarray) -> np.ndarray:
    """Targets with a converged, collision-free IK solution (what a planner can reach)."""
    kin = BatchKinematics(robot, T_base())
    th = np.tile(robot.theta_open, (len(good_Ts), 1))
    return solve_goal_ik(kin, good_Ts, th, robot.q_home, checker).ok


@pytest.fixture(scope="module")
def scene_result(
    planner: FabricsPlanner, robot: RobotModel, world: WorldModel, good_Ts: np.ndarray
) -> PlanResult:
    """K_SCENE targets around the object followed by the two bad ones."""
    return planner.plan(robot.q_home, targets_for(robot, np.concatenate([good_Ts, bad_targets()])), world)


# ------------------------------------------------------------------------ building blocks
def test_world_distances_match_checker_values_and_gradients(robot: RobotModel, world: WorldModel) -> None:
    rng = np.random.default_rng(1)
    lo, hi = robot.joint_limits
    for ignore in (False, True):
        chk = CollisionChecker(
            robot, world, margin=0.01, ignore_object_for_hand=ignore, T_world_base=T_base()
        )
        q = torch.tensor(rng.uniform(lo, hi, (200, robot.n_joints)), dtype=torch.float32)
        x = chk.kinematics.forward(q).spheres.clone().requires_grad_(True)
        d_ref = chk.signed_distances(x).sphere_world
        (g_ref,) = torch.autograd.grad(d_ref.sum(), x)
        d, n = world_distances(chk, x.detach())
        torch.testing.assert_close(d, d_ref.detach(), atol=1e-5, rtol=0)
        torch.testing.assert_close(n, g_ref, atol=1e-4, rtol=0)
        # with `reach`: exact where the world is within reach (the margin not counted), a
        # lower bound elsewhere
        d_r, _ = world_distances(chk, x.detach(), reach=0.05)
        near = d_ref.detach() + chk.margin < 0.05
        torch.testing.assert_close(d_r[near], d_ref.detach()[near], atol=1e-5, rtol=0)
        assert bool((d_r <= d_ref.detach() + 1e-5).all())


def test_hinge_jacobians_match_mujoco_and_finite_differences(robot: RobotModel) -> None:
    tk = TorchKinematics(robot, T_base(), dtype=torch.float64)
    jac = HingeJacobians(robot, tk)
    rng = np.random.default_rng(2)
    lo, hi = robot.joint_limits
    q = rng.uniform(lo, hi, (5, robot.n_joints))
    fk = tk.forward(torch.as_tensor(q))
    axes, a_x_p = jac.joint_frames(fk.Ts_world_body)
    Jp = jac.palm(axes, a_x_p, fk.palm[:, :3, 3]).numpy()
    ref = BatchKinematics(robot, T_base()).jacobians(q).jac_palm
    np.testing.assert_allclose(Jp, ref, atol=1e-9)
    # a sphere centre's velocity along a fixed direction, by central differences
    n = torch.as_tensor(rng.normal(size=(5, len(robot.collision_spheres), 3)))
    n = n / n.norm(dim=-1, keepdim=True)
    J_along = jac.along(axes, a_x_p, fk.spheres, n, jac.sphere_mask).numpy()
    eps = 1e-6
    for j in (0, 3, 6, 10, 20):
        dq = np.zeros_like(q)
        dq[:, j] = eps
        xp = tk.forward(torch.as_tensor(q + dq)).spheres
        xm = tk.forward(torch.as_tensor(q - dq)).spheres
        fd = ((xp - xm) * n).sum(-1).numpy() / (2 * eps)
        np.testing.assert_allclose(J_along[:, :, j], fd, atol=1e-6)


def test_self_pairs_nearest_matches_checker(robot: RobotModel, checker: CollisionChecker) -> None:
    pairs = SelfPairs.from_checker(checker, torch.float32, torch.device("cpu"))
    assert pairs is not None and len(pairs) > 0
    rng = np.random.default_rng(5)
    lo, hi = robot.joint_limits
    q = torch.tensor(rng.uniform(lo, hi, (100, robot.n_joints)), dtype=torch.float32)
    x = checker.kinematics.forward(q).spheres
    d, partner, n_ab = pairs.nearest(x)
    P = checker.self_pairs
    r = checker.sphere_radii
    d_pair = (x[:, P[:, 0]] - x[:, P[:, 1]]).norm(dim=-1) - r[P[:, 0]] - r[P[:, 1]]  # [B, P]
    ref = torch.full((x.shape[0], x.shape[1]), 1e3)
    for col in (0, 1):
        ref = ref.scatter_reduce(1, P[:, col].expand(x.shape[0], -1), d_pair, reduce="amin")
    ref = ref[:, pairs.arm]
    torch.testing.assert_close(d, ref, atol=1e-4, rtol=0)
    torch.testing.assert_close(n_ab.norm(dim=-1), torch.ones_like(d))


def test_hold_before_first_collision_cuts_at_the_last_free_waypoint(
    robot: RobotModel, checker: CollisionChecker
) -> None:
    q_low = robot.q_home.copy()
    q_low[1], q_low[3] = -1.0, 1.6  # leaning forward into the table
    assert checker.in_collision(q_low[None])[0] and not checker.in_collision(robot.q_home[None])[0]
    s = np.linspace(0, 1, 30)[:, None]
    traj = np.stack([robot.q_home + s * (q_low - robot.q_home), np.tile(robot.q_home, (30, 1))])
    out, cut = hold_before_first_collision(traj, checker)
    assert cut.tolist() == [True, False]
    assert not checker.in_collision_path(out).any()
    np.testing.assert_array_equal(out[1], traj[1])
    kept = int(np.argmax(np.all(out[0] == out[0, -1], axis=1)))  # the waypoint it holds
    assert kept > 3
    np.testing.assert_array_equal(out[0, : kept + 1], traj[0, : kept + 1])
    assert checker.in_collision_path(traj[:1, : kept + 2]).all()  # one waypoint more collides


# ------------------------------------------------------------------------ planning
def test_reaches_feasible_targets_and_reports_honestly(
    scene_result: PlanResult, feasible: np.ndarray, robot: RobotModel
) -> None:
    res = scene_result
    K = K_SCENE
    assert res.trajectories.shape[0] == K + 2 and res.trajectories.shape[2] == robot.n_joints
    np.testing.assert_allclose(res.trajectories[:, 0], np.tile(robot.q_home, (K + 2, 1)), atol=1e-5)
    th = res.threshold
    want = (res.position_error <= th.position_m) & np.all(
        res.rotation_error_deg <= th.rotation_deg_per_axis, axis=1
    )
    np.testing.assert_array_equal(res.reached, want)
    good = res.reached[:K]
    rate = good[feasible].mean()
    print(f"fabrics: reached {good.mean():.2f} of all, {rate:.2f} of {feasible.sum()} feasible targets")
    assert feasible.sum() >= K // 3
    assert rate >= 0.8
    # the bad targets come back, not reached, and executable
    assert not res.reached[K:].any()
    assert res.position_error[K] > 0.05 and res.position_error[K + 1] > 1.0
    assert res.collision_free.all()


def test_trajectories_pass_dense_recheck_and_respect_limits(
    scene_result: PlanResult, checker: CollisionChecker, robot: RobotModel
) -> None:
    res = scene_result
    free = res.collision_free
    assert not checker.in_collision_path(res.trajectories[free], substeps=12).any()
    lo, hi = robot.joint_limits
    assert np.all(res.trajectories >= lo - 1e-9) and np.all(res.trajectories <= hi + 1e-9)
    speed = np.abs(np.diff(res.trajectories, axis=1)) / res.dt
    assert np.all(speed <= robot.velocity_limits * (1 + 1e-4))


def test_bad_targets_do_not_spoil_the_others(
    planner: FabricsPlanner,
    robot: RobotModel,
    world: WorldModel,
    good_Ts: np.ndarray,
    scene_result: PlanResult,
) -> None:
    alone = planner.plan(robot.q_home, targets_for(robot, good_Ts), world)
    np.testing.assert_array_equal(alone.reached, scene_result.reached[:K_SCENE])
    gap = np.linalg.norm(
        alone.Ts_world_palm_terminal[:, :3, 3] - scene_result.Ts_world_palm_terminal[:K_SCENE, :3, 3], axis=1
    )
    assert gap.max() < 1e-3


def test_single_target_and_determinism(
    planner: FabricsPlanner, robot: RobotModel, world: WorldModel, good_Ts: np.ndarray
) -> None:
    tg = targets_for(robot, good_Ts[:1])
    a = planner.plan(robot.q_home, tg, world)
    b = planner.plan(robot.q_home, tg, world)
    assert a.trajectories.shape[0] == 1
    np.testing.assert_array_equal(a.trajectories, b.trajectories)
    assert a.dt == b.dt


def blocking_box(
    robot: RobotModel, traj: np.ndarray, margin: float, half: float = 0.025
) -> tuple[np.ndarray, WorldModel] | None:
    """A box centred where some robot sphere passes halfway along ``traj`` [T, J], such that the
    start and the end of ``traj`` stay collision-free. (centre, world) or None."""
    kin = BatchKinematics(robot, T_base())
    spheres = kin.forward(traj).spheres_world  # [T, S, 3]
    moving = np.flatnonzero(np.abs(np.diff(traj, axis=0)).max(axis=1) > 0)
    end = int(moving.max()) + 1 if len(moving) else len(traj) - 1  # a copy holds its end state
    mid = end // 2  # halfway along the copy's own motion
    for s in np.argsort(-robot.collision_spheres.radii)[:30]:
        c = spheres[mid, s]
        world = scene_world([(c.tolist(), [half] * 3)])
        chk = CollisionChecker(robot, world, margin=margin, T_world_base=T_base())
        if not chk.in_collision(traj[[0, -1]]).any():
            return c, world
    return None


def test_obstacle_on_the_path_is_avoided(
    planner: FabricsPlanner, robot: RobotModel, good_Ts: np.ndarray, scene_result: PlanResult
) -> None:
    """A box put where the obstacle-free rollout passes: the new rollout goes around it."""
    base = scene_result
    for k in np.flatnonzero(base.reached[:K_SCENE]):
        found = blocking_box(robot, base.trajectories[k], planner.world_margin)
        if found is not None:
            break
    else:
        pytest.fail("no reached target whose path can be blocked")
    centre, blocked = found
    chk = CollisionChecker(robot, blocked, margin=planner.world_margin, T_world_base=T_base())
    assert chk.in_collision_path(base.trajectories[k : k + 1]).all()  # the old path hits the box
    res = planner.plan(robot.q_home, targets_for(robot, good_Ts[k : k + 1]), blocked)
    assert res.collision_free[0]
    assert not chk.in_collision_path(res.trajectories, substeps=12).any()
    assert (
        np.abs(
            res.trajectories[0, : len(base.trajectories[k])]
            - base.trajectories[k, : res.trajectories.shape[1]]
        ).max()
        > 0.05
    )
    print(f"fabrics obstacle: reached {bool(res.reached[0])}, palm error {res.position_error[0]:.3f} m")


def test_batch_of_128(
    planner: FabricsPlanner, robot: RobotModel, world: WorldModel, checker: CollisionChecker
) -> None:
    Ts = palm_targets_around(OBJECT, 128, np.random.default_rng(7))
    tg = targets_for(robot, Ts)
    # _plan directly: the result's own dense check of 128 paths is the collision checker's cost
    planned = planner._plan(robot.q_home, tg, world, checker)
    traj, dt = planned.trajectories, planned.dt
    assert traj.shape[0] == 128 and traj.shape[2] == robot.n_joints and dt > 0
    kin = BatchKinematics(robot, T_base())
    err = np.linalg.norm(kin.forward(traj[:, -1]).Ts_world_palm[:, :3, 3] - Ts[:, :3, 3], axis=1)
    assert np.mean(err < 0.005) > 0.3
    assert not checker.in_collision(traj[:, -1]).any()


@pytest.mark.slow
def test_batch_of_512(planner: FabricsPlanner, robot: RobotModel, world: WorldModel) -> None:
    Ts = palm_targets_around(OBJECT, 512, np.random.default_rng(8))
    res = planner.plan(robot.q_home, targets_for(robot, Ts), world)
    assert res.trajectories.shape[0] == 512
    assert res.collision_free.all()
    assert res.reached.mean() > 0.3


@pytest.mark.gpu
def test_cuda_matches_cpu(robot: RobotModel, world: WorldModel, good_Ts: np.ndarray) -> None:
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    tg = targets_for(robot, good_Ts[:8])
    cpu = FabricsPlanner(robot, T_base()).plan(robot.q_home, tg, world)
    gpu = FabricsPlanner(robot, T_base(), config=FabricsConfig(device="cuda")).plan(robot.q_home, tg, world)
    assert gpu.collision_free.all()
    assert abs(int(gpu.reached.sum()) - int(cpu.reached.sum())) <= 1


@pytest.mark.parametrize(
    "kwargs",
    [{"dt": 0.0}, {"position_gain": -1.0}, {"max_waypoints": 1}, {"dtype": "float16"}, {"device": "tpu"}],
)
def test_config_is_validated(kwargs: dict[str, object]) -> None:
    with pytest.raises(ConfigError):
        FabricsConfig(**kwargs)  # type: ignore[arg-type]

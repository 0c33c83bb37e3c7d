"""The trajopt planner: the collision term's gradients, seeds, reach on feasible targets,
unreachable targets, collision freedom under a dense re-check, limits, an obstacle on the
path, batch sizes, determinism and (where there is one) the GPU."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import torch
from planning_worlds import bad_targets

from fpte.errors import ConfigError
from fpte.planning.collision import CollisionChecker, SelfPairs
from fpte.planning.goal_ik import solve_goal_ik
from fpte.planning.planner import PlanResult, PlanTargets, make_planner
from fpte.planning.problems import palm_targets_around
from fpte.planning.trajopt import TrajOptConfig, TrajOptPlanner
from fpte.planning.trajopt.torch import _Clearance
from fpte.planning.world_model import WorldModel
from fpte.robot import RobotModel
from fpte.robot.kinematics import BatchKinematics

OBJECT = np.array([0.62, 0.0, 0.65])
K_SCENE = 16


@pytest.fixture(scope="module", autouse=True)
def one_thread() -> Iterator[None]:
    """Small batched ops: one intra-op thread is fastest on a shared 2-core machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def T_base() -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = 0.6
    return T


def scene_world(extra: list[tuple[list[float], list[float]]] | None = None) -> WorldModel:
    """Table top at z = 0.6 over x in [0.25, 1.05], y in [-0.5, 0.5], the robot's pedestal, a
    6 x 6 x 10 cm object (36 spheres) at OBJECT, and optional extra boxes (centre, half size)."""
    c = [[0.65, 0.0, 0.58], [0.0, 0.0, 0.3]]
    h = [[0.4, 0.5, 0.02], [0.12, 0.12, 0.299]]
    for cc, hh in extra or []:
        c.append(cc)
        h.append(hh)
    g = np.stack(
        np.meshgrid(*(np.linspace(-a, a, n) for a, n in ((0.02, 3), (0.02, 3), (0.035, 4))), indexing="ij"),
        -1,
    ).reshape(-1, 3)
    return WorldModel.from_boxes(
        np.array(c),
        np.array(h),
        object_spheres_centers=OBJECT + g,
        object_spheres_radii=np.full(len(g), 0.015),
    )


def targets_for(robot: RobotModel, Ts: np.ndarray) -> PlanTargets:
    return PlanTargets.create(Ts, np.tile(robot.theta_open, (len(Ts), 1)), robot.n_hand)




@pytest.fixture(scope="module")
def world() -> WorldModel:
    return scene_world()


@pytest.fixture(scope="module")
def planner(robot: RobotModel) -> TrajOptPlanner:
    p = make_planner("trajopt", robot, T_base(), config=TrajOptConfig(device="cpu"))
    assert isinstance(p, TrajOptPlanner)
    return p


@pytest.fixture(scope="module")
def checker(robot: RobotModel, world: WorldModel, planner: TrajOptPlanner) -> CollisionChecker:
    """The checker the planner's results are judged by (its world margin included)."""
    return CollisionChecker(robot, world, margin=planner.world_margin, T_world_base=T_base())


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
    planner: TrajOptPlanner, robot: RobotModel, world: WorldModel, good_Ts: np.ndarray
) -> PlanResult:
    return planner.plan(robot.q_home, targets_for(robot, np.concatenate([good_Ts, bad_targets()])), world)


# ------------------------------------------------------------------------ building blocks
def test_clearance_gradients(robot: RobotModel, checker: CollisionChecker) -> None:
    """World part against autograd through the checker; self part against finite differences."""
    rng = np.random.default_rng(1)
    lo, hi = robot.joint_limits
    q = torch.tensor(rng.uniform(lo, hi, (40, robot.n_joints)), dtype=torch.float64)
    chk = CollisionChecker(robot, checker.world, margin=0.005, T_world_base=T_base(), dtype=torch.float64)
    pairs = SelfPairs.from_checker(chk, torch.float64, torch.device("cpu"))
    assert pairs is not None
    x = chk.kinematics.forward(q).spheres.clone().requires_grad_(True)
    w_d = torch.rand(x.shape[:2], dtype=torch.float64)
    w_s = torch.rand(x.shape[0], len(pairs), dtype=torch.float64)
    d, d_s = _Clearance.apply(x, chk, None, pairs)
    (g,) = torch.autograd.grad((w_d * d).sum() + (w_s * d_s).sum(), x)
    x_ref = x.detach().clone().requires_grad_(True)
    (g_ref,) = torch.autograd.grad((w_d * chk.signed_distances(x_ref).sphere_world).sum(), x_ref)

    def self_loss(xx: torch.Tensor) -> float:
        return float((w_s * pairs.nearest(xx)[0]).sum())

    eps = 1e-6
    for b, s, i in [(0, int(pairs.arm[0]), 0), (3, int(pairs.arm[5]), 2), (7, 60, 1), (9, 100, 2)]:
        dx = torch.zeros_like(x_ref)
        dx[b, s, i] = eps
        fd = (self_loss(x_ref.detach() + dx) - self_loss(x_ref.detach() - dx)) / (2 * eps)
        assert abs(float(g[b, s, i] - g_ref[b, s, i]) - fd) < 1e-5


def test_seed_paths_start_end_and_limits(planner: TrajOptPlanner, robot: RobotModel) -> None:
    rng = np.random.default_rng(2)
    lo, hi = robot.joint_limits
    q_goal = rng.uniform(lo, hi, (5, robot.n_joints))
    paths = planner._seed_paths(robot.q_home, q_goal)
    c = planner.config
    assert paths.shape == (5, c.seeds, c.n_waypoints, robot.n_joints)
    np.testing.assert_allclose(paths[:, :, 0], np.broadcast_to(robot.q_home, (5, c.seeds, robot.n_joints)))
    np.testing.assert_allclose(
        paths[:, :, -1], np.broadcast_to(q_goal[:, None], (5, c.seeds, robot.n_joints))
    )
    assert np.all(paths >= lo) and np.all(paths <= hi)
    assert np.abs(paths[:, 1:] - paths[:, :1]).max() > 0.05  # the later seeds are bent
    np.testing.assert_array_equal(paths, planner._seed_paths(robot.q_home, q_goal))


# ------------------------------------------------------------------------ planning
def test_reaches_feasible_targets_and_reports_honestly(
    scene_result: PlanResult, feasible: np.ndarray, robot: RobotModel
) -> None:
    res = scene_result
    K = K_SCENE
    assert res.trajectories.shape[0] == K + 2 and res.trajectories.shape[2] == robot.n_joints
    np.testing.assert_allclose(res.trajectories[:, 0], np.tile(robot.q_home, (K + 2, 1)), atol=1e-9)
    th = res.threshold
    want = (res.position_error <= th.position_m) & np.all(
        res.rotation_error_deg <= th.rotation_deg_per_axis, axis=1
    )
    np.testing.assert_array_equal(res.reached, want)
    good = res.reached[:K]
    rate = good[feasible].mean()
    print(f"trajopt: reached {good.mean():.2f} of all, {rate:.2f} of {feasible.sum()} feasible targets")
    assert feasible.sum() >= K // 3
    assert rate >= 0.75
    assert not res.reached[K:].any()
    assert res.position_error[K] > 0.05 and res.position_error[K + 1] > 1.0
    assert res.collision_free.mean() >= 0.9


def test_trajectories_pass_dense_recheck_and_respect_limits(
    scene_result: PlanResult, checker: CollisionChecker, robot: RobotModel
) -> None:
    res = scene_result
    free = res.collision_free
    assert not checker.in_collision_path(res.trajectories[free], substeps=12).any()
    lo, hi = robot.joint_limits
    assert np.all(res.trajectories >= lo - 1e-9) and np.all(res.trajectories <= hi + 1e-9)
    speed = np.abs(np.diff(res.trajectories, axis=1)) / res.dt
    assert np.all(speed <= robot.velocity_limits * (1 + 1e-6))


def test_bad_targets_do_not_spoil_the_others(
    planner: TrajOptPlanner,
    robot: RobotModel,
    world: WorldModel,
    good_Ts: np.ndarray,
    scene_result: PlanResult,
) -> None:
    """The good targets fare as well with the bad ones in the batch as without them (up to the
    IK seeds, which goal_ik draws for the whole batch at once)."""
    alone = planner.plan(robot.q_home, targets_for(robot, good_Ts), world)
    with_bad = scene_result.reached[:K_SCENE]
    assert with_bad.sum() >= alone.reached.sum() - 2
    assert scene_result.collision_free[:K_SCENE].sum() >= alone.collision_free.sum() - 1
    assert np.isfinite(scene_result.position_error).all()


def test_single_target_and_determinism(
    planner: TrajOptPlanner, robot: RobotModel, world: WorldModel, good_Ts: np.ndarray
) -> None:
    tg = targets_for(robot, good_Ts[:1])
    a = planner.plan(robot.q_home, tg, world)
    b = planner.plan(robot.q_home, tg, world)
    assert a.trajectories.shape[0] == 1
    np.testing.assert_array_equal(a.trajectories, b.trajectories)


def test_obstacle_on_the_path_is_avoided(
    planner: TrajOptPlanner, robot: RobotModel, good_Ts: np.ndarray, scene_result: PlanResult
) -> None:
    """A box put where a straight-line solution passes: the optimized path goes around it."""
    kin = BatchKinematics(robot, T_base())
    for k in np.flatnonzero(scene_result.reached[:K_SCENE] & scene_result.collision_free[:K_SCENE]):
        traj = scene_result.trajectories[k]
        spheres = kin.forward(traj).spheres_world
        mid = len(traj) // 2
        for s in np.argsort(-robot.collision_spheres.radii)[:30]:
            centre = spheres[mid, s]
            blocked = scene_world([(centre.tolist(), [0.025] * 3)])
            chk = CollisionChecker(robot, blocked, margin=planner.world_margin, T_world_base=T_base())
            if not chk.in_collision(traj[[0, -1]]).any():
                break
        else:
            continue
        break
    else:
        pytest.fail("no reached target whose path can be blocked")
    assert chk.in_collision_path(traj[None]).all()
    res = planner.plan(robot.q_home, targets_for(robot, good_Ts[k : k + 1]), blocked)
    assert res.collision_free[0]
    assert not chk.in_collision_path(res.trajectories, substeps=12).any()
    n = min(len(traj), res.trajectories.shape[1])
    assert np.abs(res.trajectories[0, :n] - traj[:n]).max() > 0.05
    print(f"trajopt obstacle: reached {bool(res.reached[0])}, palm error {res.position_error[0]:.3f} m")


def test_batch_of_128(robot: RobotModel, world: WorldModel) -> None:
    """The batch path at K = 128 (a light configuration; `_plan` skips the result's own dense
    check of 128 paths, which is the collision checker's cost)."""
    cfg = TrajOptConfig(device="cpu", n_waypoints=12, seeds=2, iterations=10, ik_seeds=6, ik_restarts=0)
    planner = TrajOptPlanner(robot, T_base(), config=cfg)
    chk = CollisionChecker(robot, world, margin=planner.world_margin, T_world_base=T_base())
    Ts = palm_targets_around(OBJECT, 128, np.random.default_rng(7))
    traj, dt, timings = planner._plan(robot.q_home, targets_for(robot, Ts), world, chk)[:3]
    assert traj.shape[0] == 128 and traj.shape[2] == robot.n_joints and dt == cfg.dt
    err = np.linalg.norm(
        BatchKinematics(robot, T_base()).forward(traj[:, -1]).Ts_world_palm[:, :3, 3] - Ts[:, :3, 3], axis=1
    )
    assert np.mean(err < 0.005) > 0.3
    assert not chk.in_collision(traj[:, -1]).any()


def test_every_trajectory_is_collision_free_at_k_512(robot: RobotModel, world: WorldModel) -> None:
    """At the paper's batch size, with a light optimization that leaves paths in collision,
    every returned trajectory is collision-free by the checker's dense path check (a fresh
    checker's compiled verdicts; the float64 tensor checker's on a few): those
    in collision were held before their first collision."""
    cfg = TrajOptConfig(n_waypoints=12, seeds=2, iterations=10, ik_seeds=6, ik_restarts=0)
    planner = TrajOptPlanner(robot, T_base(), config=cfg)
    Ts = palm_targets_around(OBJECT, 512, np.random.default_rng(8))
    res = planner.plan(robot.q_home, targets_for(robot, Ts), world)
    assert res.backend == "cpu" and len(res) == 512
    assert res.timings["n_cut"] > 0  # the light optimization left some paths in collision
    assert res.collision_free.all()
    chk = CollisionChecker(robot, world, margin=planner.world_margin, T_world_base=T_base())
    assert not chk.in_collision_path(res.trajectories).any()
    tensor = CollisionChecker(
        robot, world, margin=planner.world_margin, T_world_base=T_base(), dtype=torch.float64, backend="torch"
    )
    assert not tensor.in_collision_path(torch.as_tensor(res.trajectories[:4])).any()
    assert res.reached.mean() > 0.2


@pytest.mark.slow
def test_batch_of_512(planner: TrajOptPlanner, robot: RobotModel, world: WorldModel) -> None:
    Ts = palm_targets_around(OBJECT, 512, np.random.default_rng(8))
    res = planner.plan(robot.q_home, targets_for(robot, Ts), world)
    assert res.trajectories.shape[0] == 512
    assert res.collision_free.mean() > 0.9
    assert res.reached.mean() > 0.3


@pytest.mark.gpu
def test_cuda(robot: RobotModel, world: WorldModel, good_Ts: np.ndarray, feasible: np.ndarray) -> None:
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    planner = TrajOptPlanner(robot, T_base(), config=TrajOptConfig(device="auto"))
    assert planner.device.type == "cuda"
    res = planner.plan(robot.q_home, targets_for(robot, good_Ts), world)
    assert res.collision_free.mean() >= 0.9
    assert res.reached[feasible].mean() >= 0.75


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_waypoints": 2},
        {"seeds": 0},
        {"lr": 0.0},
        {"collision_weight": -1.0},
        {"speed_scale": 1.5},
        {"dtype": "float16"},
        {"device": "tpu"},
    ],
)
def test_config_is_validated(kwargs: dict[str, object]) -> None:
    with pytest.raises(ConfigError):
        TrajOptConfig(**kwargs)  # type: ignore[arg-type]

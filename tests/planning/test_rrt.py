"""OMPL RRT-Connect planners: the fast state checker agrees with the CollisionChecker, plans are
collision-free and within limits, obstacles are avoided, unreachable targets are harmless, the
process pool works and is reused."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from planning_worlds import _T_base, bad_targets, check_result  # noqa: E402

from fpte.errors import ConfigError, PlanningError
from fpte.planning import PlanTargets, RrtConfig, available_planners, make_planner
from fpte.planning.collision import CollisionChecker
from fpte.planning.problems import palm_targets_around
from fpte.planning.rrt import OmplOneByOnePlanner, RrtPlanner, StateChecker, densify, get_pool, hand_blend
from fpte.planning.world_model import WorldModel
from fpte.robot import BatchKinematics, RobotModel

OBJECT = np.array([0.62, 0.0, 0.65])
TABLE = ([0.65, 0.0, 0.3], [0.4, 0.5, 0.3])  # top at z = 0.6, x in [0.25, 1.05], y in [-0.5, 0.5]


def world_with(*boxes: tuple[list[float], list[float]]) -> WorldModel:
    c, h = zip(TABLE, *boxes, strict=True)
    return WorldModel.from_boxes(list(c), list(h))




def _targets(robot: RobotModel, K: int, seed: int = 0, with_bad: bool = False) -> PlanTargets:
    T = palm_targets_around(OBJECT, K - 2 if with_bad else K, np.random.default_rng(seed))
    if with_bad:
        bad = bad_targets()
        T = np.concatenate([bad[:1], T, bad[1:]])
    return PlanTargets.create(T, np.tile(robot.theta_open, (K, 1)), robot.n_hand)


def test_registered() -> None:
    assert {"rrt", "ompl-one-by-one"} <= set(available_planners())


def test_state_checker_agrees_with_collision_checker(robot: RobotModel) -> None:
    rng = np.random.default_rng(0)
    world = WorldModel.from_boxes(
        [TABLE[0], [0.5, 0.3, 0.8]],
        [TABLE[1], [0.05, 0.1, 0.2]],
        object_spheres_centers=OBJECT + 0.04 * rng.normal(size=(200, 3)),
        object_spheres_radii=rng.uniform(0.005, 0.02, 200),
    )
    lo, hi = robot.joint_limits
    qs = np.concatenate(
        [
            rng.uniform(lo, hi, size=(300, robot.n_joints)),
            np.clip(robot.q_home + 0.6 * rng.normal(size=(300, robot.n_joints)), lo, hi),
        ]
    )
    for kw in ({}, {"margin": 0.02}, {"ignore_object_for_hand": True}, {"self_collision": False}):
        checker = CollisionChecker(robot, world, T_world_base=_T_base(), **kw)  # type: ignore[arg-type]
        fast = StateChecker(checker, _T_base())
        want = checker.in_collision(qs)
        got = np.concatenate([fast.in_collision(q[None]) for q in qs])
        assert 0.1 < want.mean() < 0.9
        assert (want != got).sum() <= 1, f"{kw}: {(want != got).sum()} disagreements"  # fp32 ties


def test_hand_blend_and_densify() -> None:
    arm = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 3.0]])
    full = hand_blend(arm, np.array([0.0]), np.array([4.0]))
    np.testing.assert_allclose(full[:, 2], [0.0, 1.0, 4.0])  # by arc length 1 : 3
    d = densify(full, 0.5)
    np.testing.assert_allclose(d[0], full[0])
    np.testing.assert_allclose(d[-1], full[-1])
    assert np.all(np.linalg.norm(np.diff(d, axis=0), axis=1) <= 0.5 + 1e-12)


def test_rrt_single_target_serial(robot: RobotModel) -> None:
    world = world_with()
    targets = _targets(robot, 1, seed=3)
    res = make_planner("rrt", robot, _T_base(), config=RrtConfig(workers=1)).plan(
        robot.q_home, targets, world
    )
    check_result(res, robot, targets, world, robot.q_home)
    assert res.collision_free.all()


def test_rrt_k64_pool_with_unreachable_targets(robot: RobotModel) -> None:
    world = world_with()
    targets = _targets(robot, 64, seed=1, with_bad=True)
    planner = RrtPlanner(robot, _T_base(), config=RrtConfig(workers=2, dt=0.2))
    res = planner.plan(robot.q_home, targets, world)
    check_result(res, robot, targets, world, robot.q_home)
    assert not res.reached[0] and not res.reached[-1]
    assert res.collision_free.all()  # every path is re-checked and cut before a collision
    assert res.reached[1:-1].mean() > 0.15
    assert res.timings["failed_frac"] == 0.0
    # the pool persists and serves another world
    pool = get_pool(robot, _T_base(), 2, "forkserver")
    assert get_pool(robot, _T_base(), 2, "forkserver") is pool
    other = world_with(([0.3, 0.4, 0.9], [0.05, 0.05, 0.2]))
    res2 = planner.plan(robot.q_home, _targets(robot, 4, seed=2), other)
    assert res2.collision_free.all()


def test_rrt_goes_around_an_obstacle(robot: RobotModel) -> None:
    """The palm sweeps across the front of the robot; a pillar stands in the middle."""
    qa, qb = robot.q_home.copy(), robot.q_home.copy()
    qa[0], qb[0] = -1.0, 1.0
    world = world_with(([0.555, 0.0, 0.9], [0.05, 0.05, 0.15]))
    checker = CollisionChecker(robot, world, T_world_base=_T_base())
    assert not checker.in_collision(np.stack([qa, qb])).any()
    straight = qa + np.linspace(0.0, 1.0, 100)[:, None] * (qb - qa)
    assert checker.in_collision(straight).any()
    T_goal = BatchKinematics(robot, _T_base()).forward(qb[None]).Ts_world_palm
    targets = PlanTargets.create(T_goal, robot.theta_open[None], robot.n_hand)
    res = make_planner("rrt", robot, _T_base(), config=RrtConfig(workers=1)).plan(qa, targets, world)
    check_result(res, robot, targets, world, qa)
    assert res.reached[0] and res.collision_free[0]
    q_end = res.trajectories[0, -1]
    assert checker.in_collision(qa + np.linspace(0.0, 1.0, 100)[:, None] * (q_end - qa)).any()


def test_rrt_same_seed_same_result(robot: RobotModel) -> None:
    world = world_with()
    targets = _targets(robot, 3, seed=5)
    cfg = RrtConfig(workers=1, seed=3, time_limit_s=5.0)
    a = make_planner("rrt", robot, _T_base(), config=cfg).plan(robot.q_home, targets, world)
    b = make_planner("rrt", robot, _T_base(), config=cfg).plan(robot.q_home, targets, world)
    np.testing.assert_array_equal(a.trajectories, b.trajectories)


def test_ompl_one_by_one(robot: RobotModel) -> None:
    world = world_with()
    targets = _targets(robot, 4, seed=1, with_bad=True)
    planner = make_planner("ompl-one-by-one", robot, _T_base(), config=RrtConfig(workers=4))
    assert isinstance(planner, OmplOneByOnePlanner) and planner.config.workers == 1
    res = planner.plan(robot.q_home, targets, world)
    check_result(res, robot, targets, world, robot.q_home)
    assert not res.reached[0] and not res.reached[-1] and res.collision_free.all()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"time_limit_s": 0.0},
        {"workers": 0},
        {"range": -1.0},
        {"resolution_rad": float("nan")},
        {"start_method": "thread"},
        {"seed": -1},
    ],
)
def test_config_validation(kwargs: dict[str, object]) -> None:
    with pytest.raises(ConfigError):
        RrtConfig(**kwargs)  # type: ignore[arg-type]


def test_rrt_pooled_equals_serial(robot: RobotModel) -> None:
    """Worker processes test states with the caller's margin and flags: the pool's verdicts on
    states near the world equal the serial checker's (and differ from a margin-0 checker's), and
    a pooled plan equals the serial one."""
    from fpte.planning.rrt import CheckerSpec, _Query, _Worker, verdicts_in_worker, world_key

    world = world_with(([0.555, 0.0, 0.9], [0.05, 0.05, 0.15]))
    lo, hi = robot.joint_limits
    rng = np.random.default_rng(0)
    qs = np.clip(robot.q_home + 0.5 * rng.normal(size=(400, robot.n_joints)), lo, hi)
    pool = get_pool(robot, _T_base(), 2, "forkserver")
    for kw in ({"margin": 0.04}, {"margin": 0.04, "self_collision": False}):
        checker = CollisionChecker(robot, world, T_world_base=_T_base(), **kw)  # type: ignore[arg-type]
        spec = CheckerSpec.of(checker)
        q = _Query(world_key(world, spec), world, spec, robot.q_home, robot.q_home, 1, RrtConfig())
        serial = _Worker(robot, _T_base()).checkers(q.world_key, world, spec, checker)[1].in_collision(qs)
        pooled = pool.submit(verdicts_in_worker, q, qs).result()
        np.testing.assert_array_equal(pooled, serial)
        loose = CheckerSpec(0.0, spec.self_collision, spec.ignore_object_for_hand)
        q0 = _Query(world_key(world, loose), world, loose, robot.q_home, robot.q_home, 1, RrtConfig())
        assert (pool.submit(verdicts_in_worker, q0, qs).result() != serial).sum() >= 10
    # whole plans: two targets behind the pillar, serial and pooled
    qa, qb, qc = robot.q_home.copy(), robot.q_home.copy(), robot.q_home.copy()
    qa[0], qb[0], qc[0] = -1.0, 1.0, 0.8
    T = BatchKinematics(robot, _T_base()).forward(np.stack([qb, qc])).Ts_world_palm
    targets = PlanTargets.create(T, np.tile(robot.theta_open, (2, 1)), robot.n_hand)
    cfg = RrtConfig(seed=2, time_limit_s=5.0, dt=0.2)
    serial_plan = RrtPlanner(robot, _T_base(), config=replace(cfg, workers=1), world_margin=0.04)
    pooled_plan = RrtPlanner(robot, _T_base(), config=replace(cfg, workers=2), world_margin=0.04)
    a = serial_plan.plan(qa, targets, world)
    b = pooled_plan.plan(qa, targets, world)
    assert a.timings["exact_frac"] == b.timings["exact_frac"] == 1.0
    assert a.timings["state_checks_mean"] == b.timings["state_checks_mean"]
    np.testing.assert_allclose(a.trajectories, b.trajectories, atol=1e-9)


def test_worker_rejects_a_mismatched_checker(robot: RobotModel) -> None:
    from fpte.planning.rrt import CheckerSpec, _Query, _Worker, world_key

    world = world_with()
    checker = CollisionChecker(robot, world, margin=0.01, T_world_base=_T_base())
    spec = CheckerSpec.of(checker)
    assert spec == CheckerSpec(0.01, True, False)
    assert spec.build(robot, world, _T_base()).margin == 0.01
    other = CheckerSpec(0.0, True, False)
    q = _Query(world_key(world), world, other, robot.q_home, robot.q_home, 1, RrtConfig())
    with pytest.raises(PlanningError):
        _Worker(robot, _T_base()).answer(q, checker)


def test_retime_holds_a_single_vertex_path() -> None:
    """A path of one vertex (an RRT that never left its start) is held there, with or without
    stops at the vertices (it used to index an empty segment list)."""
    from fpte.planning.planner import retime

    q = np.linspace(-0.5, 0.5, 23)[None, None, :]
    for stop in (False, True):
        out = retime(q, np.ones(23), dt=0.02, min_steps=3, stop_at_vertices=stop)
        assert out.shape == (1, 3, 23)
        np.testing.assert_array_equal(out, np.repeat(q, 3, axis=1))


def _plan_in_a_worker(k: int) -> int:
    """What a worker of `fpte eval` does with the rrt planner: plan with its own pool."""
    robot = RobotModel.lbr4_allegro()
    planner = RrtPlanner(robot, _T_base(), config=RrtConfig(workers=2, dt=0.2))
    res = planner.plan(robot.q_home, _targets(robot, k), world_with())
    return int(res.collision_free.sum())


def test_a_worker_process_that_used_a_pool_exits() -> None:
    """A multiprocessing worker skips atexit handlers and joins its children before it exits;
    the rrt pool it started must stop first, or the worker (and whoever waits for it, e.g.
    `fpte eval`) hangs for ever. The join below times out only on such a hang."""
    import multiprocessing

    ctx = multiprocessing.get_context("forkserver")
    proc = ctx.Process(target=_plan_in_a_worker, args=(2,))
    proc.start()
    proc.join(timeout=600)
    hung = proc.is_alive()
    if hung:
        proc.kill()
    assert not hung, "the worker did not exit: its rrt pool was left running"
    assert proc.exitcode == 0

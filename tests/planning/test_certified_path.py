"""The compiled path check with certified segments (`fpte.planning.collision.certified`) and
the rollout's world clearances it reads in the fabrics planner: the same verdicts as the plain
dense check, bounds that hold at dense samples."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from planning_worlds import OBJECT, T_base, scene_world, targets_for

from fpte.errors import ShapeError
from fpte.planning.collision import PATH_RESOLUTION_RAD, CollisionChecker
from fpte.planning.collision.certified import CUT_M, _certify, sweep_tables
from fpte.planning.fabrics import FabricsConfig, FabricsPlanner
from fpte.planning.fabrics.cpu import rollout_cpu
from fpte.planning.problems import palm_targets_around
from fpte.planning.world_model import WorldModel
from fpte.robot import RobotModel
from fpte.robot.numba_kinematics import HAVE_NUMBA

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")


@pytest.fixture(scope="module")
def world() -> WorldModel:
    return scene_world([([0.45, 0.25, 0.75], [0.05, 0.05, 0.15])])


def _paths(robot: RobotModel, seed: int, n: int, scale: float, T: int) -> np.ndarray:
    """n paths of T waypoints from home toward random configurations (steps of every size
    from ``scale``), the hand folding on some of them, a held end on a quarter."""
    rng = np.random.default_rng(seed)
    lo, hi = robot.joint_limits
    a = np.clip(robot.q_home + rng.normal(0.0, 0.3, size=(n, robot.n_joints)), lo, hi)
    b = np.clip(a + rng.normal(0.0, scale, size=(n, robot.n_joints)), lo, hi)
    A, H = robot.n_arm, robot.n_hand
    b[: n // 3, A:] = rng.uniform(lo[A:], hi[A:], size=(n // 3, H))
    s = np.sort(rng.uniform(0.0, 1.0, size=(n, T)), axis=1)
    s[:, 0] = 0.0
    paths = a[:, None] + s[..., None] * (b - a)[:, None]
    paths[: n // 4, T // 2 :] = paths[: n // 4, T // 2 : T // 2 + 1]
    return np.clip(paths, lo, hi)


@pytest.mark.parametrize("scale", [0.15, 0.6])
def test_certified_path_check_equals_the_dense_one(
    robot: RobotModel, world: WorldModel, scale: float
) -> None:
    """Fine and coarse paths near the object and the table, hands folding: the certified check
    gives the verdicts of the check that tests every sample in full, one for one."""
    chk = CollisionChecker(robot, world, margin=0.005, T_world_base=T_base(), dtype=torch.float64)
    assert chk.fused is not None
    paths = _paths(robot, 11, 600, scale, 24)
    a = chk.fused.in_collision_path(paths, 4, PATH_RESOLUTION_RAD)
    b = chk.fused.in_collision_path_dense(paths, 4, PATH_RESOLUTION_RAD)
    assert 0.05 < b.mean() < 0.95  # both outcomes are exercised
    np.testing.assert_array_equal(a, b)
    # and with the waypoints' world clearances given (the exact distances: the same verdicts)
    x = chk.kinematics.forward(torch.as_tensor(paths.reshape(-1, robot.n_joints))).spheres
    dw = chk._sphere_world(x, prefilter=False).view(*paths.shape[:2], -1).numpy()
    c = chk.fused.in_collision_path(paths, 4, PATH_RESOLUTION_RAD, world_clearance=dw)
    np.testing.assert_array_equal(c, b)
    with pytest.raises(ShapeError):
        chk.fused.in_collision_path(paths, 4, PATH_RESOLUTION_RAD, world_clearance=dw[:, :3])


def test_a_certified_sphere_is_free_at_dense_samples(robot: RobotModel, world: WorldModel) -> None:
    """The segment bound (`certified._certify`): every sphere it certifies keeps a positive
    clearance at 64 samples along the segment; and it certifies many of them. Its shortcut
    (end clearances above the largest lever times the summed motion) changes no answer: with
    the shortcut disabled (infinite largest levers) it certifies the same spheres and pairs."""
    chk = CollisionChecker(robot, world, margin=0.005, T_world_base=T_base(), dtype=torch.float64)
    f = chk.fused
    assert f is not None
    paths = _paths(robot, 12, 300, 0.3, 8)
    qa, qb = paths[:, 2], paths[:, 3]
    u = np.linspace(0.0, 1.0, 65)
    dense = qa[:, None] + u[None, :, None] * (qb - qa)[:, None]  # [n, 65, J]
    x = chk.kinematics.forward(torch.as_tensor(dense.reshape(-1, robot.n_joints))).spheres
    d = chk._sphere_world(x, prefilter=False).view(len(qa), len(u), -1).numpy()
    xs = x.view(len(qa), len(u), -1, 3).numpy()
    S, G = d.shape[-1], f.pair_lever.shape[0]
    wok, gok = np.zeros(S, dtype=bool), np.zeros(G, dtype=bool)
    big = np.full(G, 1e3)
    tables = sweep_tables(f.lever, f.pair_lever)
    no_shortcut = (np.full(S, np.inf), *tables[1:4], np.full(G, np.inf))
    wok2, gok2, adq = wok.copy(), gok.copy(), np.zeros(robot.n_joints)
    pd_a = np.random.default_rng(3).uniform(0.0, 0.05, G)  # pair clearances near and far
    certified = 0
    for k in range(len(qa)):
        if d[k, 0].min() < 0 or d[k, -1].min() < 0:
            continue
        ends = (xs[k, 0], xs[k, -1], d[k, 0], d[k, -1], big, big)
        _certify(qa[k], qb[k], *ends, f.lever, *tables, adq, wok, gok)
        assert np.all(d[k][:, wok] > 0), f"path {k}: a certified sphere touches the world"
        n_ok = int(wok.sum())
        near = (xs[k, 0], xs[k, -1], d[k, 0], d[k, -1], pd_a, pd_a[::-1].copy())
        _certify(qa[k], qb[k], *near, f.lever, *tables, adq, wok, gok)
        _certify(qa[k], qb[k], *near, f.lever, *no_shortcut, adq, wok2, gok2)
        np.testing.assert_array_equal(wok, wok2)
        np.testing.assert_array_equal(gok, gok2)
        certified += n_ok
    assert certified > 0.3 * S * len(qa)
    assert 0 < gok.sum() < G  # the pair comparison saw pairs certified and pairs not


def test_rollout_world_clearances_are_the_exact_distances_below_reach(
    robot: RobotModel, world: WorldModel
) -> None:
    """The rollout's per-sphere world clearances of its states: where the policy was evaluated,
    the checker's exact distances (margin included) below the kernel's reach minus the margin,
    lower bounds of them elsewhere; at the midpoint of a free step, positive lower bounds. So
    a clearance is negative exactly where the checker's distance is."""
    chk = CollisionChecker(robot, world, margin=0.005, T_world_base=T_base(), dtype=torch.float64)
    targets = targets_for(robot, palm_targets_around(OBJECT, 12, np.random.default_rng(5)))
    for config in (FabricsConfig(free_step_factor=1), FabricsConfig()):
        planner = FabricsPlanner(robot, T_base(), config=config)
        traj, _, timings, clear_w = rollout_cpu(planner.core, config, robot.q_home, targets, chk)
        assert clear_w.shape == traj.shape[:2] + (len(robot.collision_spheres.radii),)
        x = chk.kinematics.forward(torch.as_tensor(traj.reshape(-1, robot.n_joints))).spheres
        exact = chk._sphere_world(x, prefilter=False).view(clear_w.shape).numpy()
        reach = config.distance_reach
        near = clear_w < reach - chk.margin - 1e-6
        assert near.mean() > 0.01  # the comparison covers spheres near the world
        assert np.all(clear_w <= exact + 1e-6)
        np.testing.assert_array_equal(clear_w < -1e-6, exact < -1e-6)
        is_exact = np.isclose(clear_w[near], exact[near], atol=1e-6, rtol=0.0)
        if config.free_step_factor == 1:
            assert timings["copy_evaluations"] == timings["copy_steps"] and is_exact.all()
        else:  # free steps were taken; their midpoints are the rows that are not exact
            assert timings["copy_evaluations"] < 0.9 * timings["copy_steps"]
            assert 0.0 < is_exact.mean() < 1.0
            # at most one midpoint row per free step holds an inexact clearance
            off = np.zeros(clear_w.shape, dtype=bool)
            off[near] = ~is_exact
            midpoints = timings["copy_steps"] - timings["copy_evaluations"]
            assert 0 < off.any(axis=2).sum() <= midpoints
            assert np.all(clear_w[near][~is_exact] > 1e-3 - 1e-6)  # positive where not exact


def test_fabrics_verdicts_from_the_rollout_equal_the_dense_check(
    robot: RobotModel, world: WorldModel
) -> None:
    """The fabrics planner's collision-free flags (the path check reading the rollout's
    clearances) are the dense check's on the returned trajectories; its config unchanged."""
    targets = targets_for(robot, palm_targets_around(OBJECT, 16, np.random.default_rng(6)))
    res = FabricsPlanner(robot, T_base(), config=FabricsConfig()).plan(robot.q_home, targets, world)
    assert "path_check_s" in res.timings
    chk = CollisionChecker(robot, world, margin=0.005, T_world_base=T_base())
    dense = chk.fused.in_collision_path_dense(res.trajectories, 4, PATH_RESOLUTION_RAD)
    np.testing.assert_array_equal(res.collision_free, ~dense)
    assert res.collision_free.all()
    assert CUT_M > 0

"""The reach screen (`fpte.pipeline.reach_screen`): the turned copies are the proposals turned
about the object's vertical axis, the screen runs only under a box, and in a shelf it keeps
proposals the arm can take where the generator's own rarely are."""

from __future__ import annotations

import numpy as np
import pytest

from fpte.bps import BasisPointSet, BpsConfig
from fpte.errors import ConfigError
from fpte.grasp import Grasps
from fpte.pipeline import observe_world
from fpte.pipeline.components import load_evaluator, make_proposer
from fpte.pipeline.observation import Observation
from fpte.pipeline.reach_screen import ReachScreenConfig, reach_screen, screen_applies, yaw_copies
from fpte.planning import PlanTargets
from fpte.planning.collision import CollisionChecker
from fpte.planning.fabrics import FabricsConfig, FabricsPlanner
from fpte.planning.goal_ik import GoalIkConfig, solve_goal_ik
from fpte.robot import RobotModel
from fpte.robot.core import robot_core
from fpte.scene.environment import Environment
from fpte.scene.scene import build_scene


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _observation(yaw: float) -> Observation:
    rng = np.random.default_rng(0)
    pts = rng.uniform([0.55, -0.05, 0.6], [0.65, 0.09, 0.7], size=(200, 3))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = _rz(yaw), pts.mean(axis=0)
    cloud = (pts - T[:3, 3]) @ T[:3, :3]
    return Observation(pts, T, cloud, np.zeros(16, np.float32), table_z=0.6)


def _grasps(n: int) -> Grasps:
    rng = np.random.default_rng(1)
    Ts = np.tile(np.eye(4), (n, 1, 1))
    for k in range(n):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        Ts[k, :3, :3] = [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
        Ts[k, :3, 3] = rng.uniform(-0.1, 0.1, 3)
    return Grasps.create(Ts, rng.uniform(0, 1, (n, 16)), rng.uniform(0, 1, (n, 16)))


@pytest.mark.parametrize("view_yaw", [0.0, 0.7])
def test_turned_copies_turn_about_the_vertical_through_the_cloud_middle(view_yaw: float) -> None:
    obs, g = _observation(view_yaw), _grasps(5)
    out = yaw_copies(g, obs, (0.0, 90.0, 200.0))
    assert len(out) == 15
    np.testing.assert_allclose(out.Ts_object_hand[:5], g.Ts_object_hand, atol=1e-12)
    np.testing.assert_array_equal(out.thetas_pre[10:], g.thetas_pre)
    P = obs.points_world
    mid = 0.5 * (P[:, :2].min(axis=0) + P[:, :2].max(axis=0))
    W0 = g.to_world(obs.T_world_object)
    for j, yaw in enumerate((90.0, 200.0), start=1):
        W = out[5 * j : 5 * (j + 1)].to_world(obs.T_world_object)
        R = _rz(np.radians(yaw))
        np.testing.assert_allclose(W[:, :3, :3], R @ W0[:, :3, :3], atol=1e-12)
        np.testing.assert_allclose(W[:, :2, 3] - mid, (W0[:, :2, 3] - mid) @ R[:2, :2].T, atol=1e-12)
        np.testing.assert_allclose(W[:, 2, 3], W0[:, 2, 3], atol=1e-12)


def test_config_is_validated() -> None:
    with pytest.raises(ConfigError, match="mode"):
        ReachScreenConfig(mode="sometimes")
    with pytest.raises(ConfigError, match="yaws"):
        ReachScreenConfig(yaws_deg=())
    with pytest.raises(ConfigError):
        ReachScreenConfig(oversample=0)


@pytest.fixture(scope="module")
def shelf_and_table(robot: RobotModel) -> dict[str, tuple]:
    basis = BasisPointSet.from_config(BpsConfig())
    out = {}
    for name, env in (("shelf", Environment.named(shelf="tall")), ("table", Environment.named())):
        scene = build_scene(env.scene_config(["book_05"], "book_05", 5), robot=robot)
        obs, world = observe_world(scene, scene.new_data(), basis, rng=np.random.default_rng(5))
        out[name] = (scene, obs, world)
    return out


def test_the_screen_runs_under_a_board_only(shelf_and_table: dict) -> None:
    _, obs_s, world_s = shelf_and_table["shelf"]
    _, obs_t, world_t = shelf_and_table["table"]
    auto = ReachScreenConfig()
    assert screen_applies(auto, obs_s, world_s)
    assert not screen_applies(auto, obs_t, world_t)
    assert screen_applies(ReachScreenConfig(mode="on"), obs_t, world_t)
    assert not screen_applies(ReachScreenConfig(mode="off"), obs_s, world_s)


def test_in_a_shelf_the_screen_keeps_reachable_proposals_first(
    robot: RobotModel, shelf_and_table: dict
) -> None:
    """The generator's 16 proposals for a book in the `tall` shelf, and the 16 the screen
    keeps: those with a collision-free IK solution come first, and more of the kept ones have
    one (by the planners' own goal IK, solved again here)."""
    scene, obs, world = shelf_and_table["shelf"]
    ev = load_evaluator("evaluator")
    grasps = make_proposer("diffusion_d8", robot, ev, 4).propose(obs, 16, 0)
    out = reach_screen(
        grasps, 16, obs, world, scene.start, scene.T_world_base, robot, ev, ReachScreenConfig()
    )
    assert len(out.grasps) == 16 and out.screened == 64
    r = out.reachable
    assert r.any() and not np.any(r[1:] & ~r[:-1])  # reachable ones first
    checker = CollisionChecker(robot, world, margin=0.005, T_world_base=scene.T_world_base)

    def solvable(g: Grasps) -> np.ndarray:
        ik = solve_goal_ik(
            robot_core(robot, scene.T_world_base), g.to_world(obs.T_world_object),
            np.clip(g.thetas_pre, *(lim[robot.n_arm :] for lim in robot.joint_limits)), scene.start,
            checker, GoalIkConfig(seeds=8, restarts=0),
        )  # fmt: skip
        return ik.ok

    assert int(solvable(out.grasps).sum()) >= int(solvable(grasps).sum()) + 3
    # and fabrics, through its vias (`fpte.planning.via`), reaches more of them than pulled
    # straight at them, every trajectory collision-free
    targets = PlanTargets.create(out.grasps.to_world(obs.T_world_object), out.grasps.thetas_pre, robot.n_hand)
    straight, via = (
        FabricsPlanner(robot, scene.T_world_base, config=c).plan(scene.start, targets, world)
        for c in (FabricsConfig(via=None), FabricsConfig())
    )
    assert via.timings["vias"] == 16 and straight.timings["vias"] == 0
    assert via.collision_free.all() and straight.collision_free.all()
    assert int(via.reached.sum()) >= int(straight.reached.sum()) + 3


def test_strategies_screen_in_the_shelf_and_not_on_the_table(
    robot: RobotModel, shelf_and_table: dict
) -> None:
    """Every strategy decides from the screened proposals in the shelf (its timings say so) and
    from the proposer's own on the table; "off" turns the screen off in the shelf too."""
    from fpte.pipeline.strategy import StrategyConfig, make_strategy

    ev = load_evaluator("evaluator")
    proposer = make_proposer("diffusion_d8", robot, ev, 4)
    for name in ("fpte", "traditional", "plan-all-reached"):
        for where, mode, screened in (
            ("shelf", "auto", True),
            ("table", "auto", False),
            ("shelf", "off", False),
        ):
            scene, obs, world = shelf_and_table[where]
            cfg = StrategyConfig(k=8, reach_screen=ReachScreenConfig(mode=mode))
            d = make_strategy(name, proposer, ev, robot, config=cfg).decide(
                obs, world, scene.start, scene.T_world_base, seed=0
            )
            assert ("screen_s" in d.timings) == screened, (name, where, mode)
            assert len(d.proposals) == 8
            if screened:
                assert d.timings["screen_reachable"] > 0.0


def test_eval_takes_the_screen_mode() -> None:
    from fpte.cli.main import build_parser
    from fpte.experiments.evaluate import EvalConfig

    args = build_parser().parse_args(["eval", "--objects", "val", "--scenes", "1", "--reach-screen", "off"])
    assert args.reach_screen == "off"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["eval", "--objects", "val", "--scenes", "1", "--reach-screen", "maybe"])
    with pytest.raises(ConfigError, match="reach_screen"):
        EvalConfig(objects="val", n_scenes=1, reach_screen="maybe")

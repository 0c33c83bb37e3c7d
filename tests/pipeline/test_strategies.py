"""FPTE and the traditional pipeline on a real scene (heuristic proposals, teleport planner,
a small untrained evaluator: its scores are arbitrary but fixed, which is all the selection
logic needs)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fpte.bps import BasisPointSet, BpsConfig
from fpte.errors import ConfigError, PerceptionError, ShapeError
from fpte.grasp.frames import compose, invert_transform
from fpte.models import GraspEvaluator, make_model
from fpte.pipeline import (
    HeuristicProposer,
    StrategyConfig,
    available_strategies,
    make_strategy,
    observation_from_cloud,
    observe_scene,
    run_episode,
)
from fpte.planning.world_model import WorldModel
from fpte.robot import BatchKinematics, RobotModel
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig

K = 12


@pytest.fixture(scope="module")
def setup() -> dict:
    robot = RobotModel.lbr4_allegro()
    scene = build_scene(SceneConfig(objects=(ObjectPlacement("box_01"),), seed=0), robot=robot)
    basis = BasisPointSet.from_config(BpsConfig())
    obs = observe_scene(scene, scene.new_data(), basis, n_points=512, rng=np.random.default_rng(0))
    world = WorldModel.from_scene(scene, include_objects=False).with_object_cloud(obs.points_world)
    torch.manual_seed(0)
    ev = make_model("evaluator", width=16, blocks=1, bps_blocks=1)
    assert isinstance(ev, GraspEvaluator)
    return {"robot": robot, "scene": scene, "basis": basis, "obs": obs, "world": world, "ev": ev.eval()}


def _strategy(setup: dict, name: str, **cfg: object):  # type: ignore[no-untyped-def]
    proposer = HeuristicProposer(setup["robot"], setup["scene"].table_top_z)
    config = StrategyConfig(k=K, planner="teleport", **cfg)  # type: ignore[arg-type]
    return make_strategy(name, proposer, setup["ev"], setup["robot"], config=config)


def test_registry() -> None:
    assert available_strategies() == ["fpte", "plan-all-reached", "traditional"]
    with pytest.raises(ConfigError, match="unknown strategy"):
        make_strategy("greedy", None, None, None)  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        StrategyConfig(abstain_below=1.5)


def test_fpte_executes_the_best_terminal_grasp(setup: dict) -> None:
    obs, robot = setup["obs"], setup["robot"]
    d = _strategy(setup, "fpte").decide(obs, setup["world"], robot.q_home, setup["scene"].T_world_base)
    assert d.plan_calls == 1 and d.planned.all() and len(d.proposals) == K
    # scores are the evaluator's on the terminal grasps, which keep the targets' theta_g
    np.testing.assert_array_equal(d.scores, setup["ev"].score(obs.bps, d.evaluated))
    np.testing.assert_array_equal(d.evaluated.thetas_grasp, d.proposals.thetas_grasp)
    assert d.index is not None and d.collision_free[d.index]
    assert d.score == pytest.approx(np.max(d.scores[d.collision_free]))
    # the evaluated grasp is where the executed trajectory ends
    kin = BatchKinematics(robot, setup["scene"].T_world_base)
    T_wp = kin.forward(d.trajectory[-1:]).Ts_world_palm[0]
    T_oh = compose(invert_transform(obs.T_world_object), T_wp)
    np.testing.assert_allclose(T_oh, d.evaluated.Ts_object_hand[d.index], atol=1e-6)
    np.testing.assert_allclose(d.trajectory[-1, robot.n_arm :], d.evaluated.thetas_pre[d.index], atol=1e-9)


def _hide(strategy, T_world_base: np.ndarray, hidden: np.ndarray) -> None:  # type: ignore[no-untyped-def]
    """Make the strategy's planner call the trajectories ``hidden`` [K] bool in collision."""
    from dataclasses import replace

    planner = strategy.planner_for(T_world_base)
    plan = planner.plan

    def hiding(*args: object, **kwargs: object):  # type: ignore[no-untyped-def]
        res = plan(*args, **kwargs)
        if res.checked is None:
            return replace(res, collision_free=res.collision_free & ~hidden)
        base = res.deferred
        return replace(res, deferred=lambda idx: base(idx) & ~hidden[idx])

    planner.plan = hiding


@pytest.mark.parametrize("abstain", [None, 0.0])
def test_best_first_check_makes_the_decision_of_checking_all(setup: dict, abstain: float | None) -> None:
    """Checking in score order up to the first free trajectory chooses what checking every
    trajectory chooses, with the best-scored trajectories in collision."""
    obs, robot, T_wb = setup["obs"], setup["robot"], setup["scene"].T_world_base
    decided = {}
    for mode in ("all", "best-first"):
        st = _strategy(setup, "fpte", check_paths=mode, abstain_below=abstain)
        scores = st.decide(obs, setup["world"], robot.q_home, T_wb).scores
        hidden = np.zeros(K, dtype=bool)
        hidden[np.argsort(-scores, kind="stable")[:5]] = True  # the five best collide
        _hide(st, T_wb, hidden)
        decided[mode] = st.decide(obs, setup["world"], robot.q_home, T_wb)
    every, first = decided["all"], decided["best-first"]
    assert every.checked is None and every.path_checked.all()
    assert first.index == every.index and first.index is not None
    assert first.score == every.score and not every.collision_free[np.argsort(-every.scores)[:5]].any()
    np.testing.assert_array_equal(first.trajectory, every.trajectory)
    checked = first.path_checked
    assert 6 <= checked.sum() < K  # the five in collision and at least the chosen one
    np.testing.assert_array_equal(first.collision_free[checked], every.collision_free[checked])
    assert first.scores[~checked].max() <= first.score


def test_traditional_plans_best_ranked_targets_in_order(setup: dict) -> None:
    obs, robot = setup["obs"], setup["robot"]
    d = _strategy(setup, "traditional", max_plans=4).decide(
        obs, setup["world"], robot.q_home, setup["scene"].T_world_base
    )
    np.testing.assert_array_equal(d.scores, setup["ev"].score(obs.bps, d.proposals))
    order = np.argsort(-d.scores, kind="stable")
    assert 1 <= d.plan_calls <= 4
    np.testing.assert_array_equal(np.flatnonzero(d.planned), np.sort(order[: d.plan_calls]))
    ok = d.reached & d.collision_free
    if d.index is not None:
        assert d.index == order[d.plan_calls - 1] and ok[d.index]
        assert not ok[order[: d.plan_calls - 1]].any()  # the better-ranked ones were rejected
    else:
        assert d.plan_calls == 4 and not ok.any()


def test_plan_all_reached_executes_the_best_reached_target(setup: dict) -> None:
    obs, robot, T_wb = setup["obs"], setup["robot"], setup["scene"].T_world_base
    # on this scene teleport's reached targets all touch the object's cloud spheres; without
    # them in the planner's world some are reached collision-free, which the selection needs
    world = WorldModel.from_scene(setup["scene"], include_objects=False)
    st = _strategy(setup, "plan-all-reached")
    d = st.decide(obs, world, robot.q_home, T_wb)
    # one plan call to all K; the scores are the evaluator's on the targets themselves
    assert d.plan_calls == 1 and d.planned.all() and len(d.proposals) == K
    np.testing.assert_array_equal(d.scores, setup["ev"].score(obs.bps, d.proposals))
    # reached / collision-free are the planner's own verdicts on the same K targets
    plan = st.planner_for(T_wb).plan(robot.q_home, st.targets(obs, d.proposals), world)
    np.testing.assert_array_equal(d.reached, plan.reached)
    np.testing.assert_array_equal(d.collision_free, plan.collision_free)
    ok = d.reached & d.collision_free
    assert ok.any() and not ok.all(), "the test needs reached and unreached targets"
    assert d.index is not None and ok[d.index]
    assert d.score == d.scores[d.index] == np.max(d.scores[ok])
    np.testing.assert_array_equal(d.theta_grasp, d.proposals.thetas_grasp[d.index])
    # the executed trajectory ends at its target (0.5 cm), hand at the target's theta_p
    kin = BatchKinematics(robot, T_wb)
    T_wp = kin.forward(d.trajectory[-1:]).Ts_world_palm[0]
    T_target = compose(obs.T_world_object, d.proposals.Ts_object_hand[d.index])
    assert np.linalg.norm(T_wp[:3, 3] - T_target[:3, 3]) <= 0.005 + 1e-9
    np.testing.assert_allclose(d.trajectory[-1, robot.n_arm :], d.proposals.thetas_pre[d.index], atol=1e-6)
    # abstention reads the best executable score
    a = _strategy(setup, "plan-all-reached", abstain_below=1.0).decide(obs, world, robot.q_home, T_wb)
    assert a.abstained and not a.executes and a.score == d.score and "below" in a.reason


@pytest.mark.parametrize("name", available_strategies())
def test_every_strategy_decides_consistently(setup: dict, name: str) -> None:
    obs, robot = setup["obs"], setup["robot"]
    d = _strategy(setup, name).decide(obs, setup["world"], robot.q_home, setup["scene"].T_world_base)
    assert d.strategy == name and d.plan_calls >= 1 and d.scores.shape == (K,)
    assert d.planned.sum() >= d.plan_calls if name == "traditional" else d.planned.all()
    if d.executes:
        assert d.index is not None and d.trajectory is not None and d.collision_free[d.index]
        assert d.score == d.scores[d.index] and d.reason == ""
        np.testing.assert_allclose(d.trajectory[0], robot.q_home, atol=1e-9)
    else:
        assert d.reason


@pytest.mark.parametrize("name", ["fpte", "traditional"])  # plan-all-reached: in its own test
def test_abstention_executes_nothing(setup: dict, name: str) -> None:
    res = run_episode(setup["scene"], _strategy(setup, name, abstain_below=1.0), setup["basis"], n_points=512)
    assert res.decision.abstained and not res.executed and not res.success
    assert "below" in res.decision.reason


def test_episode_executes_in_physics(setup: dict) -> None:
    res = run_episode(setup["scene"], _strategy(setup, "fpte"), setup["basis"], n_points=512)
    assert res.executed and not res.diverged and np.isfinite(res.object_rise)
    from fpte.sim.execution import ExecutionConfig

    # a success is an object raised at least success_height (the labels' rule)
    assert not res.success or res.object_rise >= ExecutionConfig().success_height
    assert res.decision.timings["total_s"] <= res.wall_s


def test_a_teleported_decision_is_executed_from_its_goal(
    setup: dict, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Teleport places the robot at its goal (the paper's "directly teleported to the IK
    solution"): the episode starts physics at the trajectory's last waypoint, at rest, so the
    measured joints at the end of the approach are the goal's, not the end of a tracked line."""
    from dataclasses import replace

    from fpte.pipeline.episode import execute_decision
    from fpte.sim.execution import GraspExecutor

    obs, robot, scene = setup["obs"], setup["robot"], setup["scene"]
    d = _strategy(setup, "fpte").decide(obs, setup["world"], robot.q_home, scene.T_world_base)
    assert d.executes and d.teleported and d.trajectory is not None
    seen: list[object] = []
    results: list[object] = []
    run = GraspExecutor.execute

    def spy(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(kwargs.get("start_index"))
        results.append(run(self, *args, **kwargs))
        return results[-1]

    monkeypatch.setattr(GraspExecutor, "execute", spy)
    execute_decision(scene, d)
    execute_decision(scene, replace(d, teleported=False))
    assert list(np.asarray(seen[0])) == [len(d.trajectory) - 1] and seen[1] is None
    placed = results[0].q_terminal[0, : robot.n_arm]  # type: ignore[attr-defined]
    np.testing.assert_allclose(placed, d.trajectory[-1, : robot.n_arm], atol=0.02)


def test_observation_from_cloud_errors(setup: dict) -> None:
    basis = setup["basis"]
    with pytest.raises(PerceptionError):
        observation_from_cloud(np.full((50, 3), np.nan), basis)
    with pytest.raises(PerceptionError):
        observation_from_cloud(np.zeros((0, 3)), basis)
    with pytest.raises(ShapeError):
        observation_from_cloud(np.zeros((50, 2)), basis)
    obs = observation_from_cloud(setup["obs"].points_world, basis)
    np.testing.assert_array_equal(obs.bps, setup["obs"].bps)


def test_evaluator_guided_proposer_keeps_the_k_best_of_the_oversampled(setup: dict) -> None:
    """Oversampling x3 then keeping the K best by the evaluator's target score: the kept K are
    exactly the top K of the 3K proposals, best first, and no kept grasp scores below any
    dropped one."""
    from fpte.pipeline import EvaluatorGuidedProposer

    obs, robot, ev = setup["obs"], setup["robot"], setup["ev"]
    inner = HeuristicProposer(robot, setup["scene"].table_top_z)
    pool = inner.propose(obs, 3 * K, seed=5)
    pool_scores = ev.score(obs.bps, pool)
    guided = EvaluatorGuidedProposer(inner, ev, oversample=3)
    kept = guided.propose(obs, K, seed=5)
    assert len(kept) == min(K, len(pool)) and guided.name == "heuristicx3"
    kept_scores = ev.score(obs.bps, kept)
    assert np.all(np.diff(kept_scores) <= 1e-6)  # best first (float32 batches differ by ~1e-7)
    np.testing.assert_allclose(np.sort(kept_scores)[::-1], np.sort(pool_scores)[::-1][: len(kept)], atol=1e-6)
    assert kept_scores.min() >= np.sort(pool_scores)[::-1][len(kept) :].max(initial=-np.inf) - 1e-6
    # every kept grasp is one of the pool's
    flat_pool = pool.Ts_object_hand.reshape(len(pool), -1)
    for T in kept.Ts_object_hand.reshape(len(kept), -1):
        assert np.any(np.all(np.isclose(flat_pool, T), axis=1))
    # oversample 1 is the inner proposer itself; bad values are ConfigErrors
    np.testing.assert_array_equal(
        EvaluatorGuidedProposer(inner, ev, 1).propose(obs, K, seed=5).Ts_object_hand,
        inner.propose(obs, K, seed=5).Ts_object_hand,
    )
    for bad in (0, 1.5, True):
        with pytest.raises(ConfigError, match="oversample"):
            EvaluatorGuidedProposer(inner, ev, bad)  # type: ignore[arg-type]


def test_a_start_state_in_collision_stops_every_strategy(setup: dict) -> None:
    """A start state inside an obstacle is a `StartStateError` (a `PlanningError`) from the
    planner, and `run_side_by_side` raises it rather than booking it against one strategy:
    no strategy could plan from there, so the caller redraws the placement."""
    from fpte.errors import PlanningError, StartStateError
    from fpte.pipeline.side_by_side import run_side_by_side
    from fpte.planning.planner import PlanTargets, make_planner

    robot, scene = setup["robot"], setup["scene"]
    T_palm = BatchKinematics(robot, scene.T_world_base).forward(robot.q_home[None]).Ts_world_palm
    world = WorldModel.from_boxes([T_palm[0, :3, 3]], [[0.04, 0.04, 0.04]])  # around the hand
    planner = make_planner("teleport", robot, scene.T_world_base)
    targets = PlanTargets.create(T_palm, robot.q_home[None, robot.n_arm :], robot.n_hand)
    with pytest.raises(StartStateError, match="start state is in collision") as err:
        planner.plan(robot.q_home, targets, world)
    assert isinstance(err.value, PlanningError)

    class Touching:
        name = "touching"

        def __init__(self) -> None:
            self.robot = robot

        def decide(self, *args: object, **kwargs: object) -> None:
            raise StartStateError("start state is in collision (simulated)")

    with pytest.raises(StartStateError):
        run_side_by_side(scene, [_strategy(setup, "traditional"), Touching()], setup["basis"], n_points=256)  # type: ignore[list-item]


def test_evaluator_refinement_raises_scores_inside_its_trust_region(setup: dict) -> None:
    """Refinement is gradient ascent on the evaluator's logit: no grasp ends lower than it
    started (each keeps its best iterate), some end higher, every refined grasp stays within
    its trust region (palm shift, palm rotation, each joint) with a proper rotation and joints
    in the hand's limits, and a grasp no step improved is returned exactly as proposed."""
    from fpte.pipeline.components import make_proposer
    from fpte.pipeline.proposers import EvaluatorRefinedProposer, RefineConfig, refine_grasps

    obs, robot, ev = setup["obs"], setup["robot"], setup["ev"]
    grasps = HeuristicProposer(robot, setup["scene"].table_top_z).propose(obs, K, seed=3)
    lo, hi = robot.joint_limits
    lim = (lo[robot.n_arm :], hi[robot.n_arm :])
    cfg = RefineConfig(steps=8)
    out, before, after = refine_grasps(ev, obs.bps, grasps, lim, cfg)
    assert len(out) == len(grasps) and np.all(after >= before) and np.any(after > before)
    shift = np.linalg.norm(out.Ts_object_hand[:, :3, 3] - grasps.Ts_object_hand[:, :3, 3], axis=1)
    assert shift.max() <= cfg.max_shift_m + 1e-6
    R0, R1 = grasps.Ts_object_hand[:, :3, :3], out.Ts_object_hand[:, :3, :3]
    cos = (np.einsum("kij,kij->k", R0, R1) - 1.0) / 2.0
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() <= cfg.max_angle_deg + 1e-3
    np.testing.assert_allclose(np.einsum("kji,kjl->kil", R1, R1), np.tile(np.eye(3), (K, 1, 1)), atol=1e-9)
    for new, old in ((out.thetas_pre, grasps.thetas_pre), (out.thetas_grasp, grasps.thetas_grasp)):
        assert np.all(np.abs(new - old) <= cfg.max_joint + 1e-6)
        assert np.all(new >= lim[0] - 1e-6) and np.all(new <= lim[1] + 1e-6)
    # the scores the pipeline reads agree with the refinement's own (calibrated logits)
    p_after = ev.score(obs.bps, out)
    np.testing.assert_allclose(p_after, 1 / (1 + np.exp(-after)), atol=1e-5)
    same = after == before
    np.testing.assert_array_equal(out.Ts_object_hand[same], grasps.Ts_object_hand[same])
    # through the components: the refined proposer, and bad settings
    prop = make_proposer("heuristic", robot, ev, refine_steps=8)
    assert isinstance(prop, EvaluatorRefinedProposer) and prop.name == "heuristic+refine8"
    with pytest.raises(ConfigError, match="evaluator"):
        make_proposer("heuristic", robot, None, refine_steps=2)
    for bad in (-1, 1.5, True):
        with pytest.raises(ConfigError, match="steps"):
            RefineConfig(steps=bad)  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        RefineConfig(steps=2, max_shift_m=0.0)

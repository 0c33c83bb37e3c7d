"""A fixed-seed FPTE decision is the same computation every time: the same proposals, plans,
scores and choice, bit for bit (at a fixed torch thread count), and the decision bench's fresh
models are seeded."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fpte.bps import BasisPointSet, BpsConfig
from fpte.experiments.decision_bench import fresh_model
from fpte.models import GraspEvaluator, GraspGenerator, load_pretrained
from fpte.pipeline import FpteStrategy, GeneratorProposer, StrategyConfig
from fpte.pipeline.decision import Decision
from fpte.pipeline.observation import observe_world
from fpte.robot import RobotModel
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig


def _same(a: Decision, b: Decision) -> None:
    assert a.index == b.index
    assert np.array_equal(a.proposals.to_vector(), b.proposals.to_vector())
    assert np.array_equal(a.evaluated.to_vector(), b.evaluated.to_vector())
    assert np.array_equal(a.scores, b.scores)
    assert np.array_equal(a.reached, b.reached)
    assert np.array_equal(a.collision_free, b.collision_free)
    assert (a.trajectory is None) == (b.trajectory is None)
    if a.trajectory is not None:
        assert np.array_equal(a.trajectory, b.trajectory)
        assert np.array_equal(a.theta_grasp, b.theta_grasp)


def test_decision_is_repeatable_bit_for_bit(robot: RobotModel) -> None:
    scene = build_scene(SceneConfig(objects=(ObjectPlacement("box_01"),), seed=0), robot=robot)
    basis = BasisPointSet.from_config(BpsConfig())
    obs, world = observe_world(scene, scene.new_data(), basis, n_points=512, rng=np.random.default_rng(0))
    gen, ev = load_pretrained("diffusion_d8", "generator"), load_pretrained("evaluator", "evaluator")
    assert isinstance(gen, GraspGenerator) and isinstance(ev, GraspEvaluator)
    proposer = GeneratorProposer(gen, robot)

    def decide() -> Decision:  # a new strategy (and planner) each time: nothing cached
        st = FpteStrategy(proposer, ev, robot, StrategyConfig(k=24, seed=3))
        return st.decide(obs, world, scene.start, scene.T_world_base)

    first = decide()
    # something to compare: proposals that differ, some planned to collision-free
    assert len(np.unique(first.proposals.to_vector(), axis=0)) == 24 and first.collision_free.any()
    torch.randn(7)  # the global generator moved on: a seeded decision does not read it
    _same(first, decide())
    _same(first, decide())


@pytest.mark.parametrize("name", ["cvae", "evaluator"])
def test_bench_fresh_models_are_seeded(name: str) -> None:
    bps = torch.rand(1, BpsConfig().n_points)
    grasps = torch.randn(32, 9 + 2 * RobotModel.lbr4_allegro().n_hand)
    a, b = fresh_model(name, 0, bps, grasps), fresh_model(name, 0, bps, grasps)
    c = fresh_model(name, 1, bps, grasps)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert any(not torch.equal(sa[k], sc[k]) for k in sa if sa[k].is_floating_point())

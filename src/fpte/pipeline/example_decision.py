"""A real decision on a built-in object, for tests, screenshots and trying the viewer.

Heuristic proposals, a freshly initialised (untrained, seeded) evaluator, the ``fabrics``
planner; FPTE and the traditional pipeline decide on the same observation and the chosen
trajectories are executed in physics. The evaluator's scores are arbitrary but fixed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fpte.pipeline.decision import Decision
from fpte.pipeline.observation import Observation


@dataclass(frozen=True)
class ExampleDecision:
    decisions: dict[str, Decision]
    observation: Observation
    scene: dict[str, Any]  # scene-description dict (see decision_file.scene_description)
    T_world_base: np.ndarray
    q_start: np.ndarray
    outcomes: dict[str, bool | None]
    meta: dict[str, Any]


def run_example_decision(
    object_name: str = "box_01",
    k: int = 16,
    planner: str = "fabrics",
    seed: int = 0,
    strategies: Sequence[str] = ("fpte", "traditional"),
    execute: bool = True,
    n_points: int = 512,
) -> ExampleDecision:
    """Build the default scene with ``object_name``, observe it, let each of ``strategies``
    decide on K proposals; with ``execute`` run each chosen trajectory in physics."""
    import torch

    from fpte.bps import BasisPointSet, BpsConfig
    from fpte.models import GraspEvaluator, make_model
    from fpte.pipeline.decision_file import scene_description
    from fpte.pipeline.observation import observe_world
    from fpte.pipeline.proposers import HeuristicProposer
    from fpte.pipeline.strategy import StrategyConfig, make_strategy
    from fpte.robot import RobotModel
    from fpte.scene.scene import build_scene
    from fpte.scene.scene_config import ObjectPlacement, SceneConfig

    robot = RobotModel.lbr4_allegro()
    scene = build_scene(SceneConfig(objects=(ObjectPlacement(object_name),), seed=seed), robot=robot)
    basis = BasisPointSet.from_config(BpsConfig())
    d = scene.new_data()
    obs, world = observe_world(scene, d, basis, n_points=n_points, rng=np.random.default_rng(seed))
    torch.manual_seed(seed)
    evaluator = make_model("evaluator").eval()
    assert isinstance(evaluator, GraspEvaluator)
    proposer = HeuristicProposer(robot, scene.table_top_z)
    decisions: dict[str, Decision] = {}
    outcomes: dict[str, bool | None] = {}
    for name in strategies:
        strat = make_strategy(
            name,
            proposer,
            evaluator,
            robot,
            config=StrategyConfig(k=k, planner=planner, seed=seed),
        )
        dec = strat.decide(obs, world, scene.start, scene.T_world_base, seed=seed)
        decisions[name] = dec
        outcomes[name] = None
        if execute and dec.trajectory is not None and dec.theta_grasp is not None:
            from fpte.sim.execution import GraspExecutor

            res = GraspExecutor(scene).execute(dec.trajectory[None], dec.dt, dec.theta_grasp[None])
            outcomes[name] = bool(res.success[0])
    meta = {
        "object": object_name,
        "k": k,
        "planner": planner,
        "seed": seed,
        "proposer": "heuristic",
        "evaluator": "untrained (seeded)",
    }
    return ExampleDecision(
        decisions,
        obs,
        scene_description(scene, d),
        scene.T_world_base.copy(),
        scene.start,
        outcomes,
        meta,
    )


def write_example_decision(path: str | Path, **kwargs: Any) -> Path:
    """`run_example_decision(**kwargs)` saved with `save_decision_file`; returns the file."""
    from fpte.pipeline.decision_file import save_decision_file

    ex = run_example_decision(**kwargs)
    return save_decision_file(
        path,
        ex.decisions,
        ex.observation,
        ex.scene,
        T_world_base=ex.T_world_base,
        q_start=ex.q_start,
        outcomes=ex.outcomes,
        meta=ex.meta,
    )

"""Grasping pipelines: FPTE (plan to all K targets, evaluate the terminal grasps, execute the
best), the traditional generator-evaluator-planner baseline and plan-all-reached (plan to all,
execute the best-scored target that was reached), behind one `Strategy`
interface; `run_episode` runs one in simulation."""

from fpte.pipeline.decision import Decision
from fpte.pipeline.episode import EpisodeResult, run_episode
from fpte.pipeline.fpte_strategy import FpteStrategy, terminal_grasps
from fpte.pipeline.observation import (
    Observation,
    observation_from_cloud,
    observe_scene,
    observe_world,
    planning_world,
)
from fpte.pipeline.plan_all_reached import PlanAllReachedStrategy
from fpte.pipeline.proposers import (
    EvaluatorGuidedProposer,
    GeneratorProposer,
    HeuristicProposer,
    MixtureProposer,
    Proposer,
)
from fpte.pipeline.robot_interface import GraspCommand, GraspRequest, plan_grasp
from fpte.pipeline.strategy import (
    Strategy,
    StrategyConfig,
    available_strategies,
    make_strategy,
    register_strategy,
)
from fpte.pipeline.traditional import TraditionalStrategy
from fpte.pipeline.warmup import WarmupResult, compile_notices, warm_up

__all__ = [
    "Decision",
    "EpisodeResult",
    "FpteStrategy",
    "EvaluatorGuidedProposer",
    "GeneratorProposer",
    "MixtureProposer",
    "GraspCommand",
    "GraspRequest",
    "HeuristicProposer",
    "Observation",
    "PlanAllReachedStrategy",
    "Proposer",
    "Strategy",
    "StrategyConfig",
    "TraditionalStrategy",
    "WarmupResult",
    "available_strategies",
    "compile_notices",
    "make_strategy",
    "observation_from_cloud",
    "observe_scene",
    "observe_world",
    "planning_world",
    "plan_grasp",
    "register_strategy",
    "run_episode",
    "terminal_grasps",
    "warm_up",
]

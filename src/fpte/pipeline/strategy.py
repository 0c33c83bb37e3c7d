"""The strategy interface and registry; `fpte.py` and `traditional.py` implement it.

A strategy owns a proposer, an evaluator and a planner (by name, built per robot base pose)
and turns an `Observation` plus the planner's world and the robot's start state into a
`Decision`.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from fpte._defaults import DEFAULT_K
from fpte._registry import Registry
from fpte.errors import ConfigError
from fpte.grasp import Grasps
from fpte.models.evaluator import GraspEvaluator
from fpte.pipeline.decision import Decision
from fpte.pipeline.lift_room_choice import LiftRoomConfig
from fpte.pipeline.observation import Observation
from fpte.pipeline.proposers import Proposer
from fpte.pipeline.reach_screen import ReachScreenConfig, reach_screen, screen_applies
from fpte.pipeline.sanity import gate_decision_inputs
from fpte.planning import PlanTargets, make_planner
from fpte.planning.planner import Planner
from fpte.robot import RobotModel

CHECK_PATHS = ("best-first", "all")


@dataclass(frozen=True)
class StrategyConfig:
    k: int = DEFAULT_K  # grasp targets proposed per decision
    planner: str = "fabrics"
    abstain_below: float | None = None  # execute nothing when the best score is lower
    max_plans: int = 3  # traditional: targets tried, best-ranked first (the paper's real-world 3)
    seed: int = 0
    # proposals the arm can reach under a shelf's board (`fpte.pipeline.reach_screen`)
    reach_screen: ReachScreenConfig = ReachScreenConfig()
    # FPTE: "best-first" runs the final collision check of the trajectories in score order and
    # stops at the first free one (the same choice, without checking the rest); "all" checks
    # every trajectory, for a decision whose every flag is wanted (`Decision.checked`)
    check_paths: str = "best-first"
    # FPTE under an obstacle above the object: candidates whose lift meets it within
    # `LiftRoomConfig.min_room` are chosen only when no other is (`fpte.pipeline.lift_room_choice`)
    lift_room: LiftRoomConfig = LiftRoomConfig()

    def __post_init__(self) -> None:
        if self.k < 1 or self.max_plans < 1:
            raise ConfigError(f"StrategyConfig: k and max_plans must be >= 1, got {self.k}, {self.max_plans}")
        if self.abstain_below is not None and not 0.0 <= self.abstain_below <= 1.0:
            raise ConfigError(f"StrategyConfig.abstain_below must be in [0, 1], got {self.abstain_below}")
        if self.check_paths not in CHECK_PATHS:
            raise ConfigError(
                f"StrategyConfig.check_paths must be one of {CHECK_PATHS}, got {self.check_paths!r}"
            )


class Strategy(ABC):
    name: ClassVar[str] = ""

    def __init__(
        self,
        proposer: Proposer,
        evaluator: GraspEvaluator,
        robot: RobotModel,
        config: StrategyConfig | None = None,
        planner_options: dict[str, Any] | None = None,
    ) -> None:
        self.proposer, self.evaluator, self.robot = proposer, evaluator, robot
        self.config = config or StrategyConfig()
        self._planner_options = dict(planner_options or {})
        self._planners: dict[tuple[float, ...], Planner] = {}

    def planner_for(self, T_world_base: np.ndarray) -> Planner:
        key = tuple(np.round(np.asarray(T_world_base, dtype=float).ravel(), 6))
        if key not in self._planners:
            self._planners[key] = make_planner(
                self.config.planner, self.robot, T_world_base, **self._planner_options
            )
        return self._planners[key]

    def targets(self, obs: Observation, grasps: Any) -> PlanTargets:
        return PlanTargets.create(grasps.to_world(obs.T_world_object), grasps.thetas_pre, self.robot.n_hand)

    def decide(
        self,
        obs: Observation,
        world: object,
        q_start: np.ndarray,
        T_world_base: np.ndarray,
        seed: int | None = None,
    ) -> Decision:
        """Propose, plan, evaluate: the `Decision` for one observation."""
        t0 = time.perf_counter()
        gate_decision_inputs(self.robot, obs.points_world, q_start, T_world_base, obs.table_z)
        d = self._decide(
            obs,
            world,
            np.asarray(q_start, dtype=float),
            T_world_base,
            self.config.seed if seed is None else seed,
        )
        d.timings["total_s"] = time.perf_counter() - t0
        return d

    @abstractmethod
    def _decide(
        self, obs: Observation, world: object, q_start: np.ndarray, T_world_base: np.ndarray, seed: int
    ) -> Decision: ...

    def _propose(
        self,
        obs: Observation,
        seed: int,
        timings: dict[str, float],
        world: object = None,
        q_start: np.ndarray | None = None,
        T_world_base: np.ndarray | None = None,
    ) -> Grasps:
        """Step 1 for every strategy: K proposals, timed into ``timings["propose_s"]``; where
        the reach screen applies (`fpte.pipeline.reach_screen`, given the world, the start and
        the base), the K it keeps, its time in ``timings["screen_s"]`` and the share it found
        reachable in ``timings["screen_reachable"]``."""
        t0 = time.perf_counter()
        grasps = self.proposer.propose(obs, self.config.k, seed)
        timings["propose_s"] = time.perf_counter() - t0
        rs = self.config.reach_screen
        if (
            q_start is not None
            and T_world_base is not None
            and world is not None
            and screen_applies(rs, obs, world)
        ):
            out = reach_screen(
                grasps, self.config.k, obs, world, q_start, T_world_base, self.robot, self.evaluator, rs
            )
            timings["screen_s"] = out.seconds
            timings["screen_reachable"] = float(out.reachable.mean())
            grasps = out.grasps
        return grasps

    def _abstains(self, score: float) -> bool:
        a = self.config.abstain_below
        return a is not None and score < a

    def _choose(
        self,
        none: Decision,
        eligible: np.ndarray,
        plan: Any,
        grasps: Grasps,
        prefer: np.ndarray | None = None,
    ) -> Decision:
        """Of one plan to all K: the best-scored eligible candidate's trajectory (``none``
        carries the scores and what to say when nothing is eligible), or an abstention. With
        ``prefer`` [K] bool, the best-scored eligible one among the preferred where there is
        one."""
        from dataclasses import replace

        if not eligible.any():
            return none
        if prefer is not None and (eligible & prefer).any():
            eligible = eligible & prefer
        i = int(np.argmax(np.where(eligible, none.scores, -np.inf)))
        best = float(none.scores[i])
        if self._abstains(best):
            reason = f"best score {best:.3f} below {self.config.abstain_below}"
            return replace(none, score=best, abstained=True, reason=reason)
        return replace(
            none,
            index=i,
            trajectory=plan.trajectories[i].copy(),
            theta_grasp=grasps.thetas_grasp[i].copy(),
            score=best,
            reason="",
            teleported=bool(plan.teleported),
        )


_REGISTRY: Registry[type[Strategy]] = Registry("strategy")


def register_strategy(name: str) -> Callable[[type[Strategy]], type[Strategy]]:
    return _REGISTRY.register(name)


def available_strategies() -> list[str]:
    import fpte.pipeline  # noqa: F401  (registers the built-in strategies)

    return _REGISTRY.names()


def make_strategy(
    name: str, proposer: Proposer, evaluator: GraspEvaluator, robot: RobotModel, **kwargs: Any
) -> Strategy:
    available_strategies()
    return _REGISTRY.get(name)(proposer, evaluator, robot, **kwargs)

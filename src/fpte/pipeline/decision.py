"""What a strategy decides for one observation."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fpte.grasp import Grasps


@dataclass(frozen=True)
class Decision:
    """The trajectory to execute, or none (nothing executable, or abstained).

    Per-candidate arrays have one row per proposal k; ``scores`` are the evaluator's
    probabilities of what the strategy evaluated (FPTE: the grasp at each trajectory's terminal
    configuration; traditional: the targets), NaN where it evaluated nothing.
    """

    strategy: str
    index: int | None  # chosen proposal, None: nothing is executed
    trajectory: np.ndarray | None  # [T, J] joint waypoints dt apart (world of the planner)
    dt: float
    theta_grasp: np.ndarray | None  # [H] the closing target
    score: float  # the evaluator's probability of success of the chosen grasp (NaN: none)
    abstained: bool  # a grasp was available but scored below the abstention threshold
    reason: str  # why nothing is executed ("" when something is)
    proposals: Grasps  # [K] targets, object frame
    evaluated: Grasps  # [K] what was scored: FPTE the terminal grasps, traditional the targets
    scores: np.ndarray  # [K]
    planned: np.ndarray  # [K] bool: a trajectory was planned to this target
    reached: np.ndarray  # [K] bool: ... and reached it (cuRobo's 0.5 cm / 14 deg per axis by default)
    collision_free: np.ndarray  # [K] bool (where ``checked``)
    plan_calls: int  # planner invocations (FPTE: 1; traditional: one per tried target)
    timings: dict[str, float] = field(default_factory=dict)  # propose_s, plan_s, evaluate_s, total_s
    # the planner places the robot at the trajectory's end (`PlanResult.teleported`): execution
    # in simulation starts there
    teleported: bool = False
    # [K] bool: the planned trajectories whose final collision check ran; None: every planned
    # one (FPTE checks in score order and stops at the first free one,
    # `StrategyConfig.check_paths`); ``collision_free`` is False where unchecked
    checked: np.ndarray | None = None

    @property
    def executes(self) -> bool:
        return self.index is not None

    @property
    def path_checked(self) -> np.ndarray:
        """[K] bool: whose collision-free flag is known (planned and checked)."""
        planned = np.asarray(self.planned, dtype=bool)
        return planned.copy() if self.checked is None else planned & np.asarray(self.checked, dtype=bool)

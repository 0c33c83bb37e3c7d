"""Plan to all, keep the reached: the baseline of the public pipelines that plan to many grasps.

Score the K *targets* with the evaluator, plan to all K in one call, keep the trajectories that
reach their target (the planner's threshold, cuRobo's 0.5 cm / 14 degrees per axis by default)
without collision, and execute the best-scored target among them. It shares FPTE's single
vectorized plan call but the traditional pipeline's trust in the targets: a trajectory that
stops short is discarded, never evaluated where it ends.
"""

from __future__ import annotations

import time

import numpy as np

from fpte.pipeline.decision import Decision
from fpte.pipeline.observation import Observation
from fpte.pipeline.strategy import Strategy, register_strategy


@register_strategy("plan-all-reached")
class PlanAllReachedStrategy(Strategy):
    def _decide(
        self, obs: Observation, world: object, q_start: np.ndarray, T_world_base: np.ndarray, seed: int
    ) -> Decision:
        t = dict[str, float]()
        grasps = self._propose(obs, seed, t, world, q_start, T_world_base)
        t0 = time.perf_counter()
        scores = self.evaluator.score(obs.bps, grasps)
        t["evaluate_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        plan = self.planner_for(T_world_base).plan(q_start, self.targets(obs, grasps), world)
        t["plan_s"] = time.perf_counter() - t0
        ok = plan.reached & plan.collision_free
        none = Decision(
            strategy=self.name,
            index=None,
            trajectory=None,
            dt=plan.dt,
            theta_grasp=None,
            score=float("nan"),
            abstained=False,
            reason=f"none of the {len(grasps)} targets was reached collision-free",
            proposals=grasps,
            evaluated=grasps,
            scores=scores,
            planned=np.ones(len(grasps), bool),
            reached=plan.reached.copy(),
            collision_free=plan.collision_free.copy(),
            plan_calls=1,
            timings=t,
        )
        return self._choose(none, ok, plan, grasps)

"""The traditional generator-evaluator-planner pipeline: rank the targets with the evaluator,
plan to the best, accept the trajectory only if it reaches the target (the planner's
threshold, cuRobo's 0.5 cm / 14 degrees per axis by default) without collision, else plan to
the next-best; give up after ``max_plans`` targets."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from fpte.pipeline.decision import Decision
from fpte.pipeline.observation import Observation
from fpte.pipeline.strategy import Strategy, register_strategy
from fpte.planning import PlanTargets


@register_strategy("traditional")
class TraditionalStrategy(Strategy):
    def _decide(
        self, obs: Observation, world: object, q_start: np.ndarray, T_world_base: np.ndarray, seed: int
    ) -> Decision:
        c, t = self.config, dict[str, float]()
        grasps = self._propose(obs, seed, t, world, q_start, T_world_base)
        t0 = time.perf_counter()
        scores = self.evaluator.score(obs.bps, grasps)
        t["evaluate_s"] = time.perf_counter() - t0
        K = len(grasps)
        planned, reached, free = np.zeros(K, bool), np.zeros(K, bool), np.zeros(K, bool)
        order = np.argsort(-scores, kind="stable")
        none = Decision(
            strategy=self.name,
            index=None,
            trajectory=None,
            dt=0.0,
            theta_grasp=None,
            score=float("nan"),
            abstained=False,
            reason="",
            proposals=grasps,
            evaluated=grasps,
            scores=scores,
            planned=planned,
            reached=reached,
            collision_free=free,
            plan_calls=0,
            timings=t,
        )
        top = float(scores[order[0]])
        if self._abstains(top):
            return replace(
                none, score=top, abstained=True, reason=f"best score {top:.3f} below {c.abstain_below}"
            )
        all_targets = self.targets(obs, grasps)
        planner = self.planner_for(T_world_base)
        t0, calls = time.perf_counter(), 0
        for i in order[: c.max_plans].tolist():
            sl = slice(i, i + 1)
            one = PlanTargets.create(
                all_targets.Ts_world_palm[sl], all_targets.thetas_pre[sl], self.robot.n_hand
            )
            plan = planner.plan(q_start, one, world)
            calls += 1
            planned[i], reached[i], free[i] = True, bool(plan.reached[0]), bool(plan.collision_free[0])
            if reached[i] and free[i]:
                t["plan_s"] = time.perf_counter() - t0
                return replace(
                    none,
                    index=i,
                    trajectory=plan.trajectories[0].copy(),
                    dt=plan.dt,
                    theta_grasp=grasps.thetas_grasp[i].copy(),
                    score=float(scores[i]),
                    plan_calls=calls,
                    teleported=bool(plan.teleported),
                )
        t["plan_s"] = time.perf_counter() - t0
        return replace(
            none,
            plan_calls=calls,
            reason=f"none of the {calls} best-ranked targets was reached collision-free",
        )

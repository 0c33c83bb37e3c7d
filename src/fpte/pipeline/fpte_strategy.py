"""First Plan, Then Evaluate: plan to all K targets at once, evaluate the grasp at each
collision-free trajectory's terminal configuration (pose and theta_p from the final state,
theta_g from its target), execute the best."""

from __future__ import annotations

import time

import numpy as np

from fpte.grasp import Grasps
from fpte.grasp.frames import compose, invert_transform
from fpte.pipeline.decision import Decision
from fpte.pipeline.observation import Observation
from fpte.pipeline.strategy import Strategy, register_strategy


def terminal_grasps(
    obs: Observation, Ts_world_palm: np.ndarray, q_terminal: np.ndarray, targets: Grasps, n_arm: int
) -> Grasps:
    """The grasps the trajectories end in, object frame: [K] poses/joints of the final states
    with each target's theta_g."""
    Ts_oh = compose(invert_transform(obs.T_world_object), Ts_world_palm)
    return Grasps.create(Ts_oh, q_terminal[:, n_arm:], targets.thetas_grasp)


@register_strategy("fpte")
class FpteStrategy(Strategy):
    def _decide(
        self, obs: Observation, world: object, q_start: np.ndarray, T_world_base: np.ndarray, seed: int
    ) -> Decision:
        t = dict[str, float]()
        grasps = self._propose(obs, seed, t, world, q_start, T_world_base)
        t0 = time.perf_counter()
        plan = self.planner_for(T_world_base).plan(q_start, self.targets(obs, grasps), world)
        t["plan_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        result = terminal_grasps(obs, plan.Ts_world_palm_terminal, plan.q_terminal, grasps, self.robot.n_arm)
        scores = self.evaluator.score(obs.bps, result)
        t["evaluate_s"] = time.perf_counter() - t0
        none = Decision(
            strategy=self.name,
            index=None,
            trajectory=None,
            dt=plan.dt,
            theta_grasp=None,
            score=float("nan"),
            abstained=False,
            reason="no collision-free trajectory",
            proposals=grasps,
            evaluated=result,
            scores=scores,
            planned=np.ones(len(grasps), bool),
            reached=plan.reached.copy(),
            collision_free=plan.collision_free.copy(),
            plan_calls=1,
            timings=t,
        )
        return self._choose(none, plan.collision_free, plan, grasps)

"""First Plan, Then Evaluate: plan to all K targets at once, evaluate the grasp at each
collision-free trajectory's terminal configuration (pose and theta_p from the final state,
theta_g from its target), execute the best."""

from __future__ import annotations

import time

import numpy as np

from fpte.grasp import Grasps
from fpte.grasp.frames import compose, invert_transform
from fpte.pipeline.decision import Decision
from fpte.pipeline.lift_room_choice import roomy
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
        best_first = self.config.check_paths == "best-first"
        t0 = time.perf_counter()
        plan = self.planner_for(T_world_base).plan(
            q_start, self.targets(obs, grasps), world, defer_check=best_first
        )
        t["plan_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        result = terminal_grasps(obs, plan.Ts_world_palm_terminal, plan.q_terminal, grasps, self.robot.n_arm)
        scores = self.evaluator.score(obs.bps, result)
        t["evaluate_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        # under an obstacle above the object: the candidates with room to lift, preferred
        # (`fpte.pipeline.lift_room_choice`); those known to collide are not candidates
        candidates = plan.collision_free if plan.checked is None else ~plan.checked | plan.collision_free
        prefer = roomy(
            self.robot, T_world_base, world, obs.points_world, scores, candidates, plan.q_terminal,
            grasps.thetas_grasp, self.config.lift_room,
        )  # fmt: skip
        if prefer is not None:
            t["lift_room_s"] = time.perf_counter() - t0
            t["lift_room_ok"] = float(np.count_nonzero(prefer))
        if plan.checked is not None and not plan.all_checked:
            # the final check in score order (ties: the lower index first, as argmax picks),
            # up to the first free trajectory: the best-scored free one, which FPTE executes
            # (the preferred ones first, where there are)
            t0 = time.perf_counter()
            order = np.argsort(-np.nan_to_num(scores, nan=-np.inf), kind="stable")
            if prefer is not None:
                order = np.concatenate([order[prefer[order]], order[~prefer[order]]])
            plan.first_free(order)
            t["check_s"] = time.perf_counter() - t0
            t["checked"] = float(np.count_nonzero(plan.checked))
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
            checked=None if plan.checked is None else plan.checked.copy(),
        )
        return self._choose(none, plan.collision_free, plan, grasps, prefer)

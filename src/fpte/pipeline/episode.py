"""One grasp episode in simulation: observe with the fixed camera, decide, execute the chosen
trajectory in physics (close along the cubic spline, stiffen, lift), label."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from fpte.bps import BasisPointSet
from fpte.pipeline.decision import Decision
from fpte.pipeline.observation import observe_scene
from fpte.pipeline.strategy import Strategy


@dataclass(frozen=True)
class EpisodeResult:
    decision: Decision
    executed: bool
    success: bool  # False when nothing was executed
    diverged: bool  # the physics of the executed grasp diverged (never a success)
    object_rise: float  # m (NaN when nothing was executed or the simulation diverged)
    unintended_contact: bool
    wall_s: float


def run_episode(
    scene: object,
    strategy: Strategy,
    basis: BasisPointSet,
    n_points: int = 1024,
    seed: int = 0,
    execution_overrides: dict[str, object] | None = None,
) -> EpisodeResult:
    """``scene``: a built `fpte.scene.Scene` with one object; the robot starts at ``q_home``."""
    from fpte.planning.world_model import WorldModel

    t0 = time.perf_counter()
    sc = scene
    d = sc.new_data()  # type: ignore[attr-defined]
    obs = observe_scene(sc, d, basis, n_points=n_points, rng=np.random.default_rng(seed))
    world = WorldModel.from_scene(sc, include_objects=False).with_object_cloud(obs.points_world)  # type: ignore[arg-type]
    robot = strategy.robot
    decision = strategy.decide(obs, world, robot.q_home, sc.T_world_base, seed=seed)  # type: ignore[attr-defined]
    return execute_decision(sc, decision, execution_overrides, t0)


def execute_decision(
    scene: object,
    decision: Decision,
    execution_overrides: dict[str, object] | None = None,
    t_start: float | None = None,
) -> EpisodeResult:
    """Execute a decision's trajectory in physics (close, stiffen, lift, hold) in ``scene`` as
    built, and label it; a decision that executes nothing is a failed, unexecuted episode."""
    from dataclasses import replace

    from fpte.sim.execution import ExecutionConfig, GraspExecutor

    t0 = time.perf_counter() if t_start is None else t_start
    if not decision.executes:
        return EpisodeResult(decision, False, False, False, float("nan"), False, time.perf_counter() - t0)
    assert decision.trajectory is not None and decision.theta_grasp is not None
    cfg = replace(ExecutionConfig(), **dict(execution_overrides or {}))  # type: ignore[arg-type]
    # a teleported robot starts at rest at the trajectory's end
    start = np.array([len(decision.trajectory) - 1]) if decision.teleported else None
    res = GraspExecutor(scene, cfg).execute(  # type: ignore[arg-type]
        decision.trajectory[None], decision.dt, decision.theta_grasp[None], start_index=start
    )
    return EpisodeResult(
        decision,
        True,
        bool(res.success[0]),
        bool(res.diverged[0]),
        float(res.object_rise[0]),
        bool(res.unintended_contact[0]),
        time.perf_counter() - t0,
    )

"""One grasp episode in simulation: observe with the fixed camera, decide, execute the chosen
trajectory in physics (close along the cubic spline, stiffen, lift), label, and count the
contacts of the approach."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from fpte.bps import BasisPointSet
from fpte.pipeline.decision import Decision
from fpte.pipeline.observation import observe_world
from fpte.pipeline.strategy import Strategy
from fpte.scene.scene import Scene


@dataclass(frozen=True)
class EpisodeResult:
    decision: Decision
    executed: bool
    success: bool  # False when nothing was executed
    diverged: bool  # the physics of the executed grasp diverged (never a success)
    object_rise: float  # m (NaN when nothing was executed or the simulation diverged)
    unintended_contact: bool  # the robot touched the target before closing
    wall_s: float
    # contacts of the approach (before closing; False when nothing was executed): the robot
    # with the table, with the obstacles (shelf boards, boxes), and the number of other objects
    # than the target it touched
    table_contact: bool = False
    obstacle_contact: bool = False
    other_objects_touched: int = 0


def run_episode(
    scene: Scene,
    strategy: Strategy,
    basis: BasisPointSet,
    n_points: int = 1024,
    seed: int = 0,
    execution_overrides: dict[str, object] | None = None,
) -> EpisodeResult:
    """``scene``: a built `fpte.scene.Scene`, object 0 the target; the robot starts at the
    scene's start posture (`Scene.start`)."""
    t0 = time.perf_counter()
    d = scene.new_data()
    obs, world = observe_world(scene, d, basis, n_points=n_points, rng=np.random.default_rng(seed))
    decision = strategy.decide(obs, world, scene.start, scene.T_world_base, seed=seed)
    return execute_decision(scene, decision, execution_overrides, t0)


def execute_decision(
    scene: Scene,
    decision: Decision,
    execution_overrides: dict[str, object] | None = None,
    t_start: float | None = None,
) -> EpisodeResult:
    """Execute a decision's trajectory in physics (close, stiffen, lift, hold) in ``scene`` as
    built, and label it; a decision that executes nothing is a failed, unexecuted episode.

    The robot's contacts with each other object than the target, and with the obstacles, during
    the approach come from approach-only runs of the same trajectory (the same physics up to
    closing): one per other object, or one when there are obstacles and no other object."""
    from dataclasses import replace

    from fpte.sim.execution import ExecutionConfig, GraspExecutor

    t0 = time.perf_counter() if t_start is None else t_start
    if not decision.executes:
        return EpisodeResult(decision, False, False, False, float("nan"), False, time.perf_counter() - t0)
    assert decision.trajectory is not None and decision.theta_grasp is not None
    cfg = replace(ExecutionConfig(), **dict(execution_overrides or {}))  # type: ignore[arg-type]
    # a teleported robot starts at rest at the trajectory's end
    start = np.array([len(decision.trajectory) - 1]) if decision.teleported else None
    ex = GraspExecutor(scene, cfg)
    args = (decision.trajectory[None], decision.dt, decision.theta_grasp[None])
    res = ex.execute(*args, start_index=start)
    touched, obstacle = 0, False
    # approach-only runs: one per other object (its contact sensors), or one for the obstacles
    others = range(1, scene.n_objects) if scene.n_objects > 1 else range(int(len(scene.obstacle_geoms) > 0))
    for j in others:
        approach = ex.execute(*args, object_index=j, approach_only=True, start_index=start)
        touched += int(j > 0 and approach.unintended_contact[0])
        obstacle |= bool(approach.robot_obstacle_contact[0])
    return EpisodeResult(
        decision,
        True,
        bool(res.success[0]),
        bool(res.diverged[0]),
        float(res.object_rise[0]),
        bool(res.unintended_contact[0]),
        time.perf_counter() - t0,
        table_contact=bool(res.robot_table_contact_approach[0]),
        obstacle_contact=obstacle,
        other_objects_touched=touched,
    )

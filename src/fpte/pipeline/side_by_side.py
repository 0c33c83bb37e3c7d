"""Several strategies on one observation: the same camera image, the same proposals (each
strategy's proposer is called with the same seed), each decision executed in its own physics
copy of the same scene. What `fpte demo` shows."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from fpte.bps import BasisPointSet
from fpte.pipeline.episode import EpisodeResult, execute_decision
from fpte.pipeline.observation import DEFAULT_NOISE, Observation, observe_world
from fpte.pipeline.strategy import Strategy
from fpte.scene.randomization import CameraNoise
from fpte.scene.scene import Scene


@dataclass(frozen=True)
class SideBySide:
    observation: Observation
    world: object  # the planner's world (table, obstacles, the observed clouds)
    results: dict[str, EpisodeResult]  # by strategy name, in the order given
    errors: dict[str, str]  # strategies whose decision or execution raised an FpteError
    wall_s: float
    same_proposals: bool  # every strategy planned from identical proposals
    timings: dict[str, float] = field(default_factory=dict)


def run_side_by_side(
    scene: Scene,
    strategies: list[Strategy],
    basis: BasisPointSet,
    n_points: int = 1024,
    seed: int = 0,
    execution_overrides: dict[str, object] | None = None,
    noise: CameraNoise | None = DEFAULT_NOISE,
    camera_refine: str = "none",
    occluded_depth: float | None = None,
) -> SideBySide:
    """Observe ``scene`` once, let every strategy decide on that observation, execute each. An
    `FpteError` of one strategy is booked in ``errors`` and does not stop the others, except a
    `StartStateError`: the start state touches the observed world, so no strategy can plan, and
    it is raised (the caller may redraw the placement). ``noise``: the episode's camera;
    ``camera_refine``: its believed pose refined against the table or the robot (`observe_world`);
    ``occluded_depth``: the planner's fill of the target's unseen side (`planning_world`; None:
    its default)."""
    from fpte.errors import FpteError, StartStateError

    t0 = time.perf_counter()
    d = scene.new_data()
    obs, world = observe_world(
        scene,
        d,
        basis,
        n_points=n_points,
        rng=np.random.default_rng(seed),
        noise=noise,
        camera_refine=camera_refine,
        occluded_depth=occluded_depth,
    )
    results: dict[str, EpisodeResult] = {}
    errors: dict[str, str] = {}
    for st in strategies:
        t_st = time.perf_counter()
        try:
            decision = st.decide(obs, world, scene.start, scene.T_world_base, seed=seed)
            results[st.name] = execute_decision(scene, decision, execution_overrides, t_st)
        except StartStateError:
            raise
        except FpteError as exc:
            errors[st.name] = f"{type(exc).__name__}: {exc}"
    vecs = [r.decision.proposals.to_vector() for r in results.values()]
    same = all(v.shape == vecs[0].shape and np.array_equal(v, vecs[0]) for v in vecs)
    return SideBySide(obs, world, results, errors, time.perf_counter() - t0, same)

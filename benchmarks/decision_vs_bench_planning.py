"""Planning inside an FPTE decision against planning on `fpte bench planners`' problem, at one K.

The decision's problem is `fpte bench decision`'s (scene seed 0, the observed cloud's world,
the shipped diffusion_d8 proposals, `FpteStrategy.targets`); the bench problem is
`make_problem(0, K)`. Both plan with the default fabrics planner after one warm-up; the plans'
timings (rollout, copy steps, checks) are printed side by side, twice, then a cProfile of the
decision's plan.

    python benchmarks/decision_vs_bench_planning.py [K]
"""

from __future__ import annotations

import cProfile
import pstats
import sys
import time

import numpy as np


def main() -> None:
    from fpte.bps import BasisPointSet, BpsConfig
    from fpte.models import load_model
    from fpte.pipeline import FpteStrategy, GeneratorProposer, StrategyConfig
    from fpte.pipeline.observation import observation_from_cloud
    from fpte.planning import WorldModel, make_planner
    from fpte.planning.problems import make_problem
    from fpte.scene.camera import DepthCamera
    from fpte.scene.objects import list_objects
    from fpte.scene.scene import build_scene
    from fpte.scene.scene_config import ObjectPlacement, SceneConfig

    K = int(sys.argv[1]) if len(sys.argv) > 1 else 512
    models, seed = "src/fpte/assets/models", 0
    rng = np.random.default_rng(seed)
    names = list_objects("train")
    name = names[int(rng.integers(len(names)))]
    scene = build_scene(SceneConfig(objects=(ObjectPlacement(name),), seed=seed))
    robot = scene.robot
    cloud = DepthCamera(scene).observe(scene.new_data(), n_points=1024, rng=np.random.default_rng(seed))
    obs = observation_from_cloud(
        cloud.points_world, BasisPointSet.from_config(BpsConfig()), float(scene.table_top_z)
    )
    world = WorldModel.from_scene(scene, include_objects=False).with_object_cloud(obs.points_world)
    gen = load_model(f"{models}/diffusion_d8.safetensors", kind="generator")
    ev = load_model(f"{models}/evaluator.safetensors", kind="evaluator")
    prop = GeneratorProposer(gen, robot)  # type: ignore[arg-type]
    st = FpteStrategy(prop, ev, robot, StrategyConfig(k=K, planner="fabrics", seed=seed))  # type: ignore[arg-type]
    targets = st.targets(obs, prop.propose(obs, K, seed))
    planner = st.planner_for(scene.T_world_base)
    base = make_problem(seed, K)
    bench = make_planner("fabrics", base.scene.robot, base.scene.T_world_base)
    n_obj = (world.n_object_spheres, base.world.n_object_spheres)
    print(f"object {name}; object spheres: decision {n_obj[0]}, bench {n_obj[1]}")
    runs = (
        ("decision", planner, robot.q_home, targets, world),
        ("bench", bench, base.q_start, base.targets, base.world),
    )
    for _, p, q, tg, w in runs:  # warm-up
        p.plan(q, tg, w)
    for _ in range(2):
        for tag, p, q, tg, w in runs:
            t = time.perf_counter()
            res = p.plan(q, tg, w)
            wall = time.perf_counter() - t
            tm = {k: round(v, 3) for k, v in res.timings.items()}
            print(f"{tag:9s} K={K} wall {wall:.3f} s reached {res.reached.mean():.2f} "
                  f"free {res.collision_free.mean():.2f} {tm}", flush=True)  # fmt: skip
    prof = cProfile.Profile()
    prof.enable()
    planner.plan(robot.q_home, targets, world)
    prof.disable()
    pstats.Stats(prof).sort_stats("cumulative").print_stats(15)


if __name__ == "__main__":
    main()

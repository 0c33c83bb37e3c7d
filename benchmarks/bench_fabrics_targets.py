"""Fabrics (or another planner) at K targets on one fixed scene: wall and CPU time, outcome.

The targets are the heuristic's grasps on can_03 (seed 0), cached in ``/tmp/targets_K.npz`` so
that two source trees plan to the same targets; run it once per tree:

    PYTHONPATH=OLD/src python benchmarks/bench_fabrics_targets.py 128
    PYTHONPATH=NEW/src python benchmarks/bench_fabrics_targets.py 128

CPU time (``time.process_time``) is the comparable number on a machine with other jobs.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
import torch

from fpte.bps import BasisPointSet, BpsConfig
from fpte.grasp.heuristic import HeuristicConfig, propose_grasps
from fpte.pipeline.observation import observation_from_cloud
from fpte.planning.planner import PlanTargets, make_planner
from fpte.planning.world_model import WorldModel
from fpte.scene.camera import DepthCamera
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig


def main() -> None:
    torch.set_num_threads(1)
    k = int(sys.argv[1]) if len(sys.argv) > 1 else 128
    planner_name = sys.argv[2] if len(sys.argv) > 2 else "fabrics"
    scene = build_scene(SceneConfig(objects=(ObjectPlacement("can_03"),), seed=0))
    cloud = DepthCamera(scene).observe(scene.new_data(), n_points=1024, rng=np.random.default_rng(0))
    basis = BasisPointSet.from_config(BpsConfig())
    obs = observation_from_cloud(cloud.points_world, basis, float(scene.table_top_z))
    world = WorldModel.from_scene(scene, include_objects=False).with_object_cloud(obs.points_world)
    robot = scene.robot
    cache = f"/tmp/targets_{k}.npz"
    if os.path.exists(cache):
        z = np.load(cache)
        T, th = z["T"], z["th"]
    else:
        g = propose_grasps(
            obs.points_world, obs.T_world_object, robot, HeuristicConfig(n_grasps=k, seed=0), obs.table_z
        )
        T, th = g.to_world(obs.T_world_object), g.thetas_pre
        np.savez(cache, T=T, th=th)
    planner = make_planner(planner_name, robot, scene.T_world_base)
    planner.plan(robot.q_home, PlanTargets.create(T[:2], th[:2], robot.n_hand), world)  # warm-up
    targets = PlanTargets.create(T, th, robot.n_hand)
    t, c = time.perf_counter(), time.process_time()
    r = planner.plan(robot.q_home, targets, world)
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    timings = {key: round(v, 3) for key, v in r.timings.items()}
    print(
        f"{planner_name} K={len(targets)} wall {wall:.2f}s cpu {cpu:.2f}s reached {r.reached.mean():.3f} "
        f"collision-free {r.collision_free.mean():.3f} {timings}"
    )


if __name__ == "__main__":
    main()

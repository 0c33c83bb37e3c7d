"""Fabrics with several configurations on the same targets: CPU time and outcome per object.

Each object is placed alone (seed 0), observed, and given the heuristic's K grasps as targets;
every configuration plans to the same targets, one after the other, in one process:

    python benchmarks/bench_fabrics_configs.py --objects box_05,can_03 --k 64 \\
        --configs 'dt=0.02' 'dt=0.03' 'dt=0.04'

A configuration is a comma-separated list of `FabricsConfig` overrides (``base`` for the
defaults). CPU time (``time.process_time``, one torch thread) is the comparable number.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
import torch

from fpte.bps import BasisPointSet, BpsConfig
from fpte.grasp.heuristic import HeuristicConfig, propose_grasps
from fpte.pipeline.observation import observation_from_cloud
from fpte.planning.fabrics import FabricsConfig, FabricsPlanner
from fpte.planning.planner import PlanTargets
from fpte.planning.world_model import WorldModel
from fpte.scene.camera import DepthCamera
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig


def parse_config(spec: str) -> FabricsConfig:
    if spec == "base":
        return FabricsConfig()
    kw = {}
    for item in spec.split(","):
        key, value = item.split("=")
        kw[key.strip()] = float(value)
    return replace(FabricsConfig(), **kw)  # type: ignore[arg-type]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", default="box_05,bottle_03,superquadric_02,cylinder_02,mug_02,can_03")
    ap.add_argument("--k", type=int, default=64)
    ap.add_argument("--configs", nargs="+", default=["dt=0.02", "dt=0.03", "dt=0.04"])
    args = ap.parse_args()
    torch.set_num_threads(1)
    basis = BasisPointSet.from_config(BpsConfig())
    totals = {c: np.zeros(5) for c in args.configs}
    for name in args.objects.split(","):
        scene = build_scene(SceneConfig(objects=(ObjectPlacement(name),), seed=0))
        cloud = DepthCamera(scene).observe(scene.new_data(), n_points=1024, rng=np.random.default_rng(0))
        obs = observation_from_cloud(cloud.points_world, basis, float(scene.table_top_z))
        world = WorldModel.from_scene(scene, include_objects=False).with_object_cloud(obs.points_world)
        robot = scene.robot
        g = propose_grasps(
            obs.points_world, obs.T_world_object, robot, HeuristicConfig(n_grasps=args.k, seed=0), obs.table_z
        )
        targets = PlanTargets.create(g.to_world(obs.T_world_object), g.thetas_pre, robot.n_hand)
        for spec in args.configs:
            planner = FabricsPlanner(robot, scene.T_world_base, config=parse_config(spec))
            t = time.process_time()
            r = planner.plan(robot.q_home, targets, world)
            cpu = time.process_time() - t
            row = [len(targets), r.reached.sum(), r.collision_free.sum(), r.timings.get("n_cut", 0.0), cpu]
            totals[spec] += row
            print(
                f"{name:16s} {spec:12s} K={len(targets)} cpu {cpu:6.2f} s reached {int(r.reached.sum()):3d} "
                f"collision-free {int(r.collision_free.sum()):3d} cut {int(row[3])} "
                f"steps {int(r.timings['steps'])} "
                f"rollout {r.timings['rollout_s']:.2f} s final check {r.timings['final_check_s']:.2f} s",
                flush=True,
            )
    for spec, (n, reached, free, cut, cpu) in totals.items():
        print(
            f"TOTAL {spec:12s} targets {int(n)} reached {int(reached)} collision-free {int(free)} "
            f"cut {int(cut)} cpu {cpu:.2f} s"
        )


if __name__ == "__main__":
    main()

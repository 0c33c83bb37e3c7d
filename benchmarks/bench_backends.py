"""The compiled core against the tensor backends, in one process on the same targets.

Fabrics and trajopt at K targets (the heuristic's grasps on can_03, seed 0, cached in
``/tmp/targets_K.npz`` as `bench_fabrics_targets.py` does), each planned with
``backend="cpu"`` and ``backend="torch"`` (float32, the tensor default), after a warm-up of
each; then the path check of the fused fabrics' trajectories by the compiled verdicts and by
the tensor checker, and the heuristic proposer with ``compiled`` on and off.

    python benchmarks/bench_backends.py [K] [--threads N]

Wall and CPU time per row; the compiled kernels use numba's threads (N, default 2), the
tensor backends torch's (the same N).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from fpte.bps import BasisPointSet, BpsConfig
from fpte.grasp.heuristic import HeuristicConfig, propose_grasps
from fpte.pipeline.observation import observation_from_cloud
from fpte.planning.collision import CollisionChecker
from fpte.planning.fabrics import FabricsConfig, FabricsPlanner
from fpte.planning.planner import PlanTargets
from fpte.planning.trajopt import TrajOptConfig, TrajOptPlanner
from fpte.planning.world_model import WorldModel
from fpte.robot.numba_kinematics import set_kernel_threads
from fpte.scene.camera import DepthCamera
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig


def timed(f):  # type: ignore[no-untyped-def]
    t, c = time.perf_counter(), time.process_time()
    out = f()
    return out, time.perf_counter() - t, time.process_time() - c


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("k", type=int, nargs="?", default=128)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    set_kernel_threads(args.threads)
    scene = build_scene(SceneConfig(objects=(ObjectPlacement("can_03"),), seed=0))
    cloud = DepthCamera(scene).observe(scene.new_data(), n_points=1024, rng=np.random.default_rng(0))
    basis = BasisPointSet.from_config(BpsConfig())
    obs = observation_from_cloud(cloud.points_world, basis, float(scene.table_top_z))
    world = WorldModel.from_scene(scene, include_objects=False).with_object_cloud(obs.points_world)
    robot = scene.robot
    cache = f"/tmp/targets_{args.k}.npz"
    try:
        z = np.load(cache)
        T, th = z["T"], z["th"]
    except FileNotFoundError:
        g = propose_grasps(
            obs.points_world, obs.T_world_object, robot, HeuristicConfig(n_grasps=args.k, seed=0), obs.table_z
        )
        T, th = g.to_world(obs.T_world_object), g.thetas_pre
        np.savez(cache, T=T, th=th)
    targets = PlanTargets.create(T, th, robot.n_hand)
    warm = PlanTargets.create(T[:2], th[:2], robot.n_hand)
    print(f"bench_backends: can_03, K = {len(targets)}, {args.threads} threads")
    rows = []
    fused_traj = None
    base = scene.T_world_base
    makers = [
        ("fabrics fused", lambda: FabricsPlanner(robot, base, config=FabricsConfig(backend="cpu"))),
        ("fabrics torch", lambda: FabricsPlanner(robot, base, config=FabricsConfig(backend="torch"))),
        ("trajopt fused", lambda: TrajOptPlanner(robot, base, config=TrajOptConfig(backend="cpu"))),
        ("trajopt torch", lambda: TrajOptPlanner(robot, base, config=TrajOptConfig(backend="torch"))),
    ]
    for name, make in makers:
        p = make()
        p.plan(robot.q_home, warm, world)
        r, wall, cpu = timed(lambda p=p: p.plan(robot.q_home, targets, world))
        if name == "fabrics fused":
            fused_traj = r.trajectories
        keys = ("rollout_s", "optimize_s", "ik_s", "final_check_s")
        parts = " ".join(f"{k} {r.timings[k]:.3f}" for k in keys if k in r.timings)
        rows.append((name, wall, cpu))
        print(f"  {name:14s} wall {wall:6.2f} s  cpu {cpu:6.2f} s  reached {r.reached.mean():.3f}  "
              f"collision-free {r.collision_free.mean():.3f}  ({parts})")  # fmt: skip
    assert fused_traj is not None
    for comp in (True, False):
        chk = CollisionChecker(
            robot, world, margin=0.005, T_world_base=scene.T_world_base, backend="cpu" if comp else "torch"
        )
        chk.in_collision_path(fused_traj[:2])
        v, wall, cpu = timed(lambda chk=chk: chk.in_collision_path(fused_traj))
        name = "path check " + ("compiled" if comp else "torch")
        rows.append((name, wall, cpu))
        print(f"  {name:22s} wall {wall:6.3f} s  cpu {cpu:6.3f} s  ({fused_traj.shape[0]} x "
              f"{fused_traj.shape[1]} waypoints, {int(v.sum())} in collision)")  # fmt: skip
    for comp in (True, False):
        cfg = HeuristicConfig(n_grasps=args.k, seed=1, compiled=comp)
        g, wall, cpu = timed(
            lambda cfg=cfg: propose_grasps(obs.points_world, obs.T_world_object, robot, cfg, obs.table_z)
        )
        name = "heuristic " + ("compiled" if comp else "numpy")
        rows.append((name, wall, cpu))
        print(f"  {name:22s} wall {wall:6.2f} s  cpu {cpu:6.2f} s  ({len(g)} grasps)")
    t = dict((n, w) for n, w, _ in rows)
    ratios = {
        "fabrics": t["fabrics torch"] / t["fabrics fused"],
        "trajopt": t["trajopt torch"] / t["trajopt fused"],
        "path check": t["path check torch"] / t["path check compiled"],
        "heuristic": t["heuristic numpy"] / t["heuristic compiled"],
    }
    listed = ", ".join(f"{k} {v:.1f}x" for k, v in ratios.items())
    print(f"  ratios (tensor or numpy wall / compiled wall): {listed}")


if __name__ == "__main__":
    main()

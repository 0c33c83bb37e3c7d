"""Where do the table pinches of small objects fail: the planner's terminal state, or physics?

For each mesh of DIR under ``--max-cm``, ``--scenes`` placements (yaw drawn from the seed): the
fixed camera's cloud, the heuristic's proposals with the table pinch family
(`HeuristicConfig.pinch_grasps`), each planner of ``--planners`` plans to all of them, and
**every** trajectory is executed in physics (not only a chosen one). Prints, per planner, over
the pinch targets: how many were reached (the 0.5 cm / 14 degree threshold), the terminal palm
error, and how many lifted the object, among the reached and among all.

Usage: python benchmarks/probe_pinch_planners.py DIR [--scenes 2] [--planners teleport,fabrics]
"""

from __future__ import annotations

import argparse
import json
import warnings

import numpy as np

from fpte.bps import BasisPointSet, BpsConfig
from fpte.errors import PlanningError
from fpte.grasp.heuristic import HeuristicConfig, propose_grasps_detailed
from fpte.pipeline.observation import observe_scene
from fpte.planning import PlanTargets, make_planner
from fpte.planning.world_model import WorldModel
from fpte.scene.objects import load_mesh_directory
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig
from fpte.sim.execution import GraspExecutor


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("--max-cm", type=float, default=5.0)
    ap.add_argument("--scenes", type=int, default=2, help="placements per object")
    ap.add_argument("--planners", default="teleport,fabrics")
    ap.add_argument("--k", type=int, default=32)
    ap.add_argument("--yaw-deg", default="0,180", help="range of the pinch axis' world yaw (degrees)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        objs = load_mesh_directory(a.dir)
    basis = BasisPointSet.from_config(BpsConfig())
    planners = a.planners.split(",")
    lo_deg, hi_deg = (float(x) for x in a.yaw_deg.split(","))
    yaw = (float(np.radians(lo_deg)), float(np.radians(hi_deg)))
    tally = {
        p: {"pinch_targets": 0, "reached": 0, "lifted_reached": 0, "lifted": 0, "pos_err_cm": []}
        for p in planners
    }
    for name, spec in sorted(objs.items()):
        if 100 * float(spec.extents().max()) >= a.max_cm:
            continue
        for s in range(a.scenes):
            rng = np.random.default_rng([s, 7])
            cfg = SceneConfig(
                objects=(ObjectPlacement(name, xy=(0.62, 0.0), yaw=float(rng.uniform(0, np.pi))),)
            )
            scene = build_scene(cfg, user_objects={name: spec})
            obs = observe_scene(scene, scene.new_data(), basis, rng=np.random.default_rng(s))
            try:
                p = propose_grasps_detailed(
                    obs.points_world,
                    obs.T_world_object,
                    scene.robot,
                    HeuristicConfig(n_grasps=a.k, seed=s, pinch_grasps=True, pinch_yaw_range=yaw),
                    table_z=scene.table_top_z,
                )
            except PlanningError:
                continue
            pinch = p.is_pinch
            if not pinch.any():
                continue
            targets = PlanTargets.create(p.Ts_world_hand, p.grasps.thetas_pre, scene.robot.n_hand)
            world = WorldModel.from_scene(scene, include_objects=False).with_object_cloud(obs.points_world)
            for pl in planners:
                res = make_planner(pl, scene.robot, scene.T_world_base).plan(
                    scene.robot.q_home, targets, world
                )
                ex = GraspExecutor(scene).execute(
                    res.trajectories, res.dt, p.grasps.thetas_grasp, start_index=res.execution_start()
                )
                t = tally[pl]
                ok = ex.success & ~ex.diverged
                t["pinch_targets"] += int(pinch.sum())
                t["reached"] += int((res.reached & pinch).sum())
                t["lifted_reached"] += int((ok & res.reached & pinch).sum())
                t["lifted"] += int((ok & pinch).sum())
                t["pos_err_cm"] += list(100 * res.position_error[pinch])
            print(name, s, {pl: {k: v for k, v in tally[pl].items() if k != "pos_err_cm"} for pl in planners})
    out = {}
    for pl, t in tally.items():
        err = np.asarray(t.pop("pos_err_cm"))
        t["median_palm_error_cm"] = float(np.median(err)) if len(err) else float("nan")
        out[pl] = t
        print(
            f"{pl}: of {t['pinch_targets']} pinch targets {t['reached']} reached (median palm error "
            f"{t['median_palm_error_cm']:.2f} cm); lifted {t['lifted_reached']} of the reached, "
            f"{t['lifted']} of all"
        )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()

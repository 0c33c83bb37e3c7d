"""Heuristic proposals -> fabrics -> physics on chosen objects: how many proposals, how many
the planner reaches, how many lift (a diagnostic of the data engine's first three stages).

    python scripts/heuristic_reach.py bowl_03,mallet_01 [--seeds 2] [--physics]
        [--heuristic "hand_self_check=False"] [--fabrics "brake_range=0.03"]

Scenes are the library object at a seeded placement (seed 100 + s), observed through the
default camera; the heuristic's rejections per check are printed with --verbose.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fpte.errors import FpteError
from fpte.grasp.heuristic import HeuristicConfig, propose_grasps_detailed
from fpte.planning import PlanTargets
from fpte.planning.fabrics import FabricsConfig, FabricsPlanner
from fpte.planning.world_model import WorldModel
from fpte.robot import RobotModel
from fpte.scene.camera import DepthCamera
from fpte.scene.objects import get_object
from fpte.scene.pointcloud import object_frame_from_cloud
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig
from fpte.sim.execution import GraspExecutor


def _kwargs(text: str) -> dict[str, object]:
    out: dict[str, object] = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        key, value = item.split("=")
        out[key] = {"True": True, "False": False}.get(value, None)
        if out[key] is None:
            out[key] = float(value)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("objects")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--k", type=int, default=32)
    ap.add_argument("--physics", action="store_true")
    ap.add_argument("--heuristic", default="", help="HeuristicConfig overrides, e.g. hand_self_check=False")
    ap.add_argument("--fabrics", default="", help="FabricsConfig overrides, e.g. brake_range=0.03")
    ap.add_argument("--verbose", action="store_true")
    args = ap.parse_args()
    robot = RobotModel.lbr4_allegro()
    fab = FabricsConfig(**_kwargs(args.fabrics))  # type: ignore[arg-type]
    total = np.zeros(4, int)
    for name in args.objects.split(","):
        for s in range(args.seeds):
            cfg = SceneConfig(objects=(ObjectPlacement(name),), seed=100 + s)
            scene = build_scene(cfg, robot=robot, user_objects={name: get_object(name)})
            obs = DepthCamera(scene).observe(scene.new_data(), n_points=1024, rng=np.random.default_rng(s))
            T_wo = object_frame_from_cloud(obs.points_world)
            view = tuple(float(v) for v in obs.T_world_camera[:3, 3])
            hcfg = HeuristicConfig(n_grasps=args.k, seed=s, view_point=view, **_kwargs(args.heuristic))  # type: ignore[arg-type]
            try:
                p = propose_grasps_detailed(obs.points_world, T_wo, robot, hcfg, table_z=scene.table_top_z)
            except FpteError as exc:
                print(f"{name} s{s}: no proposals ({type(exc).__name__})")
                continue
            g = p.grasps
            world = WorldModel.from_scene(scene, include_objects=False).with_object_cloud(obs.points_world)
            targets = PlanTargets.create(g.to_world(T_wo), g.thetas_pre, robot.n_hand)
            t0 = time.perf_counter()
            plan = FabricsPlanner(robot, scene.T_world_base, config=fab).plan(robot.q_home, targets, world)
            reached = plan.reached & plan.collision_free
            line = (
                f"{name} s{s}: {len(g)} proposals (rim {int(p.is_rim.sum())}, part {int(p.is_part.sum())}), "
                f"reached {int(reached.sum())} ({time.perf_counter() - t0:.1f} s)"
            )
            total[:2] += (len(g), int(reached.sum()))
            if args.physics:
                res = GraspExecutor(scene).execute(plan.trajectories, plan.dt, g.thetas_grasp)
                ok = res.success & plan.collision_free
                line += f", lifted {int(ok.sum())} (of them reached {int((ok & reached).sum())})"
                total[2:] += (int(ok.sum()), int((ok & reached).sum()))
            print(line, flush=True)
            if args.verbose:
                print("   rejected:", {k: v for k, v in p.rejected.items() if v})
    extra = f", lifted {total[2]} (reached {total[3]})" if args.physics else ""
    print(f"total: {total[0]} proposals, reached {total[1]}{extra}")


if __name__ == "__main__":
    main()

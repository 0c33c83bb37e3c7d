"""The final path check's kernels alternating on the same fabrics trajectories: the dense check
(every sample in full, `FusedChecker.in_collision_path_dense`) against the certified one
(`collision.certified`), on the decision's problems at K (`benchmarks/plan_ab.py`'s), with their
verdicts compared; then the check split into waypoints (``substeps = 1``) and samples, and the
fabrics plan's own timings (the check reading the rollout's clearances: ``path_check_s``).

    python benchmarks/final_check_ab.py [--k 512] [--seeds 0,1]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np


def _time(fn, *args) -> float:  # type: ignore[no-untyped-def]
    fn(*args)
    t = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t


def main() -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from plan_ab import build_problems

    from fpte.planning import WorldModel, make_planner
    from fpte.planning.collision import PATH_RESOLUTION_RAD, CollisionChecker
    from fpte.planning.planner import PlanTargets
    from fpte.robot.robot_model import RobotModel

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--k", type=int, default=512)
    ap.add_argument("--seeds", default="0,1")
    args = ap.parse_args()
    robot = RobotModel.lbr4_allegro()
    probs = build_problems([args.k], [int(v) for v in args.seeds.split(",")])
    res_ = PATH_RESOLUTION_RAD
    for key, p in probs.items():
        if not key.startswith("decision"):
            continue
        w = p["world"]
        world = WorldModel(w["box_centers"], w["box_rotations"], w["box_half_sizes"], tuple(w["box_names"]),
                           w["obj_c"], w["obj_r"], w["n_obstacle"])  # fmt: skip
        tg = PlanTargets.create(p["Ts"], p["th"], robot.n_hand)
        planner = make_planner("fabrics", robot, p["Twb"])
        planner.plan(p["q"], tg, world)
        res = planner.plan(p["q"], tg, world)
        print(key, {k: round(v, 3) for k, v in res.timings.items()}, flush=True)
        f = CollisionChecker(robot, world, margin=planner.world_margin, T_world_base=p["Twb"]).fused
        assert f is not None, "needs numba"
        lo, hi = robot.joint_limits
        rng = np.random.default_rng(0)
        traj = res.trajectories
        noisy = np.clip(traj + rng.normal(0, 0.02, traj.shape), lo, hi)
        steps = rng.normal(0, 0.6, (len(traj), 1, traj.shape[2]))
        rand = np.clip(traj[:, :1] + np.linspace(0, 1, 30)[None, :, None] * steps, lo, hi)
        for name, qs in (("plans", traj), ("noisy", noisy), ("random", rand)):
            a = f.in_collision_path_dense(qs, 4, res_)
            b = f.in_collision_path(qs, 4, res_)
            for _ in range(2):  # alternating
                td = _time(f.in_collision_path_dense, qs, 4, res_)
                tc = _time(f.in_collision_path, qs, 4, res_)
                print(f"  {name}: colliding {a.mean():.3f}, differences {int((a != b).sum())}; "
                      f"dense {td:.3f} s, certified {tc:.3f} s", flush=True)  # fmt: skip
        for sub in (1, 4):
            td = _time(f.in_collision_path_dense, traj, sub, res_)
            tc = _time(f.in_collision_path, traj, sub, res_)
            print(f"  plans, substeps {sub}: dense {td:.3f} s, certified {tc:.3f} s", flush=True)
        print(f"  fabrics' own verdicts equal the dense check's: "
              f"{bool(np.all(res.collision_free == ~f.in_collision_path_dense(traj, 4, res_)))}")  # fmt: skip


if __name__ == "__main__":
    main()

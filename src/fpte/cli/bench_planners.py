"""`fpte bench planners`: every planner on the same seeded problems at several K."""

from __future__ import annotations

import argparse
import time

import numpy as np

from fpte.cli._common import write_json
from fpte.experiments.machine import machine_line, with_machine


def add_parser(bsub: argparse._SubParsersAction) -> None:
    p = bsub.add_parser("planners", help="wall time, reach and collision-free rates per planner and K")
    p.add_argument("--goals", default="1,16,64,128,512", help="comma-separated K values")
    p.add_argument("--planners", default=None, help="comma-separated names (default: all)")
    p.add_argument("--seed", type=int, default=0, help="scene seed (one scene, same for every row)")
    p.add_argument("--repeat", type=int, default=1, help="runs per row; the median time is kept")
    p.add_argument("--json", default=None)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import torch

    from fpte.planning import available_planners, make_planner
    from fpte.planning.problems import make_problem

    torch.set_num_threads(max(1, torch.get_num_threads()))
    goals = [int(g) for g in args.goals.split(",") if g]
    names = args.planners.split(",") if args.planners else available_planners()
    k_max = max(goals)
    base = make_problem(args.seed, k_max)  # the same scene and targets for every planner
    rows = []
    print(f"fpte bench planners: scene seed {args.seed} ({base.scene.objects[0].name}), K in {goals}")
    print(f"  machine: {machine_line()}")
    print(f"{'planner':18s} {'K':>5s} {'wall_s':>9s} {'per_goal_s':>11s} {'reached':>8s} {'coll_free':>9s}")
    for name in names:
        planner = make_planner(name, base.scene.robot, base.scene.T_world_base)
        # warm-up (pools, JIT, caches), not timed: on one goal and on the most (a batch of
        # many takes kernels that one goal does not, e.g. the parallel verdicts)
        from fpte.planning import PlanTargets

        for k_warm in sorted({1, k_max}):
            warm = PlanTargets(base.targets.Ts_world_palm[:k_warm], base.targets.thetas_pre[:k_warm])
            planner.plan(base.q_start, warm, base.world)
        for K in goals:
            tg = PlanTargets(base.targets.Ts_world_palm[:K], base.targets.thetas_pre[:K])
            walls, res = [], None
            for _ in range(max(1, args.repeat)):
                t = time.perf_counter()
                res = planner.plan(base.q_start, tg, base.world)
                walls.append(time.perf_counter() - t)
            assert res is not None
            wall = float(np.median(walls))
            row = {
                "planner": name,
                "goals": K,
                "wall_s": wall,
                "per_goal_s": wall / K,
                "reached_rate": float(np.mean(res.reached)),
                "collision_free_rate": float(np.mean(res.collision_free)),
            }
            rows.append(row)
            print(
                f"{name:18s} {K:5d} {wall:9.3f} {wall / K:11.5f} {row['reached_rate']:8.2f} "
                f"{row['collision_free_rate']:9.2f}",
                flush=True,
            )
    _summary(rows)
    write_json(args.json, with_machine({"seed": args.seed, "rows": rows}))
    return 0


def _summary(rows: list[dict]) -> None:
    by = {(r["planner"], r["goals"]): r["wall_s"] for r in rows}
    base = "ompl-one-by-one"
    for name in sorted({r["planner"] for r in rows}):
        if (name, 1) in by and (name, 128) in by:
            msg = f"{name}: K=128 takes {by[(name, 128)] / by[(name, 1)]:.1f}x its K=1 time"
            if (base, 128) in by and name != base:
                msg += f", {by[(base, 128)] / by[(name, 128)]:.1f}x less than {base} at K=128"
            print(msg)

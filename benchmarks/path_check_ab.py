"""The compiled verdicts and the final path check on the `fpte bench planners` problem's fabrics
and trajopt paths (scene seed 0, K = 128), timed at 1 and 2 threads (minimum of 5 calls after a
warm-up). Run it once per fpte tree to compare two:

    PYTHONPATH=OTHER_TREE/src python benchmarks/path_check_ab.py before.json
    python benchmarks/path_check_ab.py after.json
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable

import numba
import numpy as np

import fpte
from fpte.planning import make_planner
from fpte.planning.collision import CollisionChecker
from fpte.planning.problems import make_problem


def best_s(f: Callable[[], object], repeat: int = 5) -> float:
    f()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def main() -> None:
    base = make_problem(0, 128)
    out: dict[str, object] = {"tree": fpte.__file__}
    for name in ("fabrics", "trajopt"):
        p = make_planner(name, base.scene.robot, base.scene.T_world_base)
        r = p.plan(base.q_start, base.targets, base.world)
        chk = CollisionChecker(
            base.scene.robot, base.world, margin=p.world_margin, T_world_base=p.T_world_base
        )
        tr = r.trajectories
        qs = np.ascontiguousarray(tr.reshape(-1, tr.shape[-1]))
        for n in (1, 2):
            numba.set_num_threads(n)
            out[f"{name}_path_check_s_{n}thr"] = best_s(lambda c=chk, t=tr: c.in_collision_path(t))
            out[f"{name}_verdict_us_{n}thr"] = 1e6 * best_s(lambda c=chk, q=qs: c.in_collision(q)) / len(qs)
        out[f"{name}_paths"] = list(tr.shape)
        out[f"{name}_colliding"] = int(chk.in_collision_path(tr).sum())
    print(json.dumps(out, indent=1))
    if len(sys.argv) > 1:
        with open(sys.argv[1], "w") as f:
            f.write(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

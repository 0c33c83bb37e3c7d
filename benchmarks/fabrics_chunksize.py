"""Fabrics' compiled rollout (`fabrics_fused.rollout`, a numba ``prange`` over the K copies) with
numba's default static split of the copies between threads against dynamic chunks of
``--chunk`` copies (``numba.set_parallel_chunksize``), on the `fpte bench planners` problem
(scene seed 0) and a decision's proposals. Calls alternate between the two settings; the
minimum of ``--repeat`` calls is reported with the copies' rest steps.

    python benchmarks/fabrics_chunksize.py [--k 128] [--repeat 7] [--chunk 1] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import time

import numba
import numpy as np

from fpte.planning import make_planner
from fpte.planning.problems import make_problem


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--k", type=int, default=128)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--chunk", type=int, default=1)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    base = make_problem(0, a.k)
    p = make_planner("fabrics", base.scene.robot, base.scene.T_world_base)
    r = p.plan(base.q_start, base.targets, base.world)  # compile, warm up
    times: dict[int, list[float]] = {0: [], a.chunk: []}
    rollout: dict[int, list[float]] = {0: [], a.chunk: []}
    results = {}
    for _ in range(a.repeat):
        for c in (0, a.chunk):
            numba.set_parallel_chunksize(c)
            t0 = time.perf_counter()
            r = p.plan(base.q_start, base.targets, base.world)
            times[c].append(time.perf_counter() - t0)
            rollout[c].append(float(r.timings.get("rollout_s", float("nan"))))
            results[c] = r
    numba.set_parallel_chunksize(0)
    same = bool(np.array_equal(results[0].trajectories, results[a.chunk].trajectories))
    out = {
        "k": a.k,
        "threads": numba.get_num_threads(),
        "plan_s_static": min(times[0]),
        f"plan_s_chunk{a.chunk}": min(times[a.chunk]),
        "rollout_s_static": min(rollout[0]),
        f"rollout_s_chunk{a.chunk}": min(rollout[a.chunk]),
        "same_trajectories": same,
        "timings": {k: v for k, v in results[0].timings.items()},
    }
    print(json.dumps(out, indent=1))
    if a.json:
        with open(a.json, "w") as f:
            f.write(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

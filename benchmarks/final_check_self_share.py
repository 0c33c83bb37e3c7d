"""Where fabrics' final path check spends its time: the self pairs against the rest.

    python benchmarks/final_check_self_share.py [--k 512] [--seed 0] [--repeat 5]

Plans `fpte bench planners`' problem (`make_problem(seed, k)`) with fabrics, the final check
deferred, and times that check alone (best of ``--repeat``): as the planner runs it (the
rollout's world clearances given, 4 samples per segment), without the self pairs, at the
waypoints alone, and with lower cuts below which the self clearances are exact (the verdicts
must not change).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Callable

import numpy as np

import fpte.planning.collision.certified as cert
from fpte.experiments.machine import machine_line
from fpte.planning import make_planner
from fpte.planning.collision.checker import PATH_RESOLUTION_RAD
from fpte.planning.problems import make_problem


def _best(f: Callable[[], np.ndarray], n: int) -> tuple[float, np.ndarray]:
    ts, v = [], np.zeros(0)
    for _ in range(n):
        t0 = time.perf_counter()
        v = f()
        ts.append(time.perf_counter() - t0)
    return min(ts), v


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--k", type=int, default=512)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    prob = make_problem(a.seed, a.k)
    planner = make_planner("fabrics", prob.scene.robot, prob.scene.T_world_base)
    res = planner.plan(prob.q_start, prob.targets, prob.world, defer_check=True)
    check = res.deferred
    assert check is not None and check.__closure__ is not None, "fabrics returned no deferred check"
    cells = {n: c.cell_contents for n, c in zip(check.__code__.co_freevars, check.__closure__, strict=True)}
    fused, paths, clear = cells["fused"], cells["paths"], cells["clear"]
    pairs = fused.pairs
    csr = ("group_runs", "run_start")
    empty = dataclasses.replace(
        pairs,
        **{
            f.name: np.zeros(1 if f.name in csr else 0, getattr(pairs, f.name).dtype)
            for f in dataclasses.fields(pairs)
        },
    )
    no_self = dataclasses.replace(fused, pairs=empty, pair_lever=np.zeros((0, paths.shape[2])))

    def run(chk: object, substeps: int) -> Callable[[], np.ndarray]:
        return lambda: chk.in_collision_path(paths, substeps, PATH_RESOLUTION_RAD, world_clearance=clear)  # type: ignore[attr-defined]

    print(f"machine: {machine_line()}")
    n_pairs = f"{len(pairs.body_a)} body pairs, {len(pairs.j)} sphere pairs"
    print(f"{len(paths)} paths of {paths.shape[1]} waypoints; {n_pairs}")
    full, verdict = _best(run(fused, 4), a.repeat)
    print(f"as planned (4 samples a segment):  {full:.3f} s, {int(verdict.sum())} colliding")
    print(f"without the self pairs:            {_best(run(no_self, 4), a.repeat)[0]:.3f} s")
    print(f"the waypoints alone:               {_best(run(fused, 1), a.repeat)[0]:.3f} s")
    print(f"the waypoints alone, no self pairs: {_best(run(no_self, 1), a.repeat)[0]:.3f} s")
    cut0 = cert.CUT_M
    try:
        for cut in (0.02, 0.01, 0.005, 0.002):
            cert.CUT_M = cut  # read by `in_collision_path` at each call
            t, v = _best(run(fused, 4), a.repeat)
            same = bool((v == verdict).all())
            print(f"exact self clearances below {cut * 100:.1f} cm: {t:.3f} s, same verdicts {same}")
    finally:
        cert.CUT_M = cut0


if __name__ == "__main__":
    main()

"""Do torch's and numba's thread pools slow each other in one decision? A decision alternates
torch work (sampling, the evaluator) with numba's parallel kernels (fabrics, the path check);
OpenMP threads that spin after a parallel region can take the cores from the other pool.

Times, in one process, rounds of: fabrics' plan at K = 128 alone; the diffusion_d8 sampler at
K = 512 alone; and the two back to back (plan right after sampling, sampling right after the
plan). Minimum and median of ``--repeat`` rounds; run it under different settings (e.g.
``OMP_WAIT_POLICY=PASSIVE``, ``NUMBA_THREADING_LAYER=workqueue``) to compare.

    python benchmarks/torch_numba_interplay.py [--repeat 7] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numba
import numpy as np
import torch

from fpte.models.pretrained import load_pretrained
from fpte.planning import make_planner
from fpte.planning.problems import make_problem


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    torch.set_num_threads(2)
    base = make_problem(0, 128)
    planner = make_planner("fabrics", base.scene.robot, base.scene.T_world_base)
    gen = load_pretrained("diffusion_d8")
    bps = torch.rand(1, 4096, generator=torch.Generator().manual_seed(0)) * 0.2
    g = torch.Generator()

    def plan() -> float:
        t0 = time.perf_counter()
        planner.plan(base.q_start, base.targets, base.world)
        return time.perf_counter() - t0

    def sample() -> float:
        t0 = time.perf_counter()
        gen.sample(bps, 512, g.manual_seed(0))
        return time.perf_counter() - t0

    plan(), sample(), plan(), sample()  # compile, warm up
    t: dict[str, list[float]] = {
        k: [] for k in ("plan_alone", "sample_alone", "plan_after_sample", "sample_after_plan")
    }
    for _ in range(a.repeat):
        time.sleep(0.5)
        t["plan_alone"].append(plan())
        time.sleep(0.5)
        t["sample_alone"].append(sample())
        time.sleep(0.5)
        sample()
        t["plan_after_sample"].append(plan())
        t["sample_after_plan"].append(sample())
    out = {
        "env": {
            k: os.environ.get(k, "") for k in ("OMP_WAIT_POLICY", "NUMBA_THREADING_LAYER", "GOMP_SPINCOUNT")
        },
        "numba_threading_layer": numba.threading_layer(),
        "min_s": {k: round(min(v), 4) for k, v in t.items()},
        "median_s": {k: round(float(np.median(v)), 4) for k, v in t.items()},
    }
    print(json.dumps(out, indent=1))
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

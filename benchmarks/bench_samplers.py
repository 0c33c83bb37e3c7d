"""Sampling time of generators at K grasps for one observation, in one process, calls
alternating between the generators so that a machine's drift hits them alike; the minimum and
the median of ``--repeat`` rounds are reported (after two warm-up calls each).

    python benchmarks/bench_samplers.py diffusion diffusion_d8 FILE.safetensors [--k 512]
        [--threads 2] [--repeat 15] [--json FILE]

Names are shipped models (`fpte models list`), anything else a model file. The observation is
a fixed random BPS row (sampling time does not depend on it).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from fpte.models.pretrained import available_pretrained, load_pretrained
from fpte.models.weights import load_model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="+")
    ap.add_argument("--k", type=int, default=512)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    gens = {
        m: (load_pretrained(m) if m in available_pretrained() else load_model(Path(m), kind="generator"))
        for m in a.models
    }
    bps = torch.rand(1, 4096, generator=torch.Generator().manual_seed(0)) * 0.2
    g = torch.Generator()
    for gen in gens.values():
        for _ in range(2):
            gen.sample(bps, a.k, g.manual_seed(0))
    times: dict[str, list[float]] = {m: [] for m in gens}
    for _ in range(a.repeat):
        for m, gen in gens.items():
            t0 = time.perf_counter()
            gen.sample(bps, a.k, g.manual_seed(0))
            times[m].append(1e3 * (time.perf_counter() - t0))
    out = {
        "k": a.k,
        "threads": a.threads,
        "min_ms": {m: round(min(t), 2) for m, t in times.items()},
        "median_ms": {m: round(float(np.median(t)), 2) for m, t in times.items()},
    }
    print(json.dumps(out, indent=1))
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

"""Build time of the object spheres' candidate grid (`fpte.planning.object_grid`) for whole
spherical shells of 6, 10 and 25 cm in 1 cm voxels (128, 416 and 2,735 spheres: more than one
camera view gives, which sees about half a shell, thinned by the cloud's 1,024 points), with the
pad the planners use; minimum of 5 builds after a warm-up.

    python benchmarks/object_grid_build.py [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from fpte.planning.object_grid import GRID_PAD_M, object_grid


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    rows = []
    for diameter in (0.06, 0.10, 0.25):
        p = rng.normal(size=(40000, 3))
        p *= 0.5 * diameter / np.linalg.norm(p, axis=1, keepdims=True)
        c = (np.unique(np.floor(p / 0.01), axis=0) + 0.5) * 0.01
        r = np.full(len(c), 0.01)
        pad = GRID_PAD_M + 0.02
        object_grid(c, r, pad)  # warm-up (compile or load)
        ts = []
        for _ in range(5):
            t = time.perf_counter()
            _, gi = object_grid(c, r, pad)
            ts.append(time.perf_counter() - t)
        n_cells = int(gi[0] ** 3)
        per_cell = np.diff(gi[4 : 5 + n_cells])
        rows.append(
            {
                "diameter_m": diameter,
                "spheres": len(c),
                "build_ms": 1e3 * min(ts),
                "cells": n_cells,
                "listed_cells": int((per_cell > 0).sum()),
                "mean_candidates": float(per_cell[per_cell > 0].mean()),
            }
        )
        print(json.dumps(rows[-1]))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()

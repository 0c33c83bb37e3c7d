"""Write a directory of third-party-like meshes (metres) that no fpte test uses: trimesh
primitives with vertex noise, random proportions of 2-25 cm, and some non-watertight ones
(a face set removed), as OBJ, STL and PLY. Usage: python scripts/make_meshes.py DIR [N] [SEED]"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import trimesh


def main() -> None:
    out = Path(sys.argv[1])
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 8
    rng = np.random.default_rng(int(sys.argv[3]) if len(sys.argv) > 3 else 0)
    out.mkdir(parents=True, exist_ok=True)
    kinds = ["box", "cylinder", "capsule", "icosphere", "cone"]
    for i in range(n):
        kind = kinds[i % len(kinds)]
        if kind == "box":
            m = trimesh.creation.box(extents=rng.uniform([0.04, 0.04, 0.05], [0.07, 0.08, 0.2]))
        elif kind == "cylinder":
            m = trimesh.creation.cylinder(radius=rng.uniform(0.02, 0.04), height=rng.uniform(0.05, 0.2))
        elif kind == "capsule":
            m = trimesh.creation.capsule(radius=rng.uniform(0.02, 0.035), height=rng.uniform(0.03, 0.12))
        elif kind == "icosphere":
            m = trimesh.creation.icosphere(subdivisions=2, radius=rng.uniform(0.025, 0.04))
            m.apply_scale(rng.uniform([0.8, 0.8, 0.6], [1.2, 1.2, 1.0]))
        else:
            m = trimesh.creation.cone(radius=rng.uniform(0.03, 0.045), height=rng.uniform(0.06, 0.12))
        m.vertices = m.vertices + rng.normal(0.0, 0.0006, m.vertices.shape)
        if i % 3 == 2:  # not watertight: drop a few faces
            keep = np.ones(len(m.faces), bool)
            keep[rng.choice(len(m.faces), size=max(1, len(m.faces) // 20), replace=False)] = False
            m = trimesh.Trimesh(m.vertices, m.faces[keep], process=False)
        ext = ("obj", "stl", "ply")[i % 3]
        m.export(out / f"{kind}_{i:02d}.{ext}")
        print(out / f"{kind}_{i:02d}.{ext}", "watertight" if m.is_watertight else "open")


if __name__ == "__main__":
    main()

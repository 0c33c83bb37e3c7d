"""Write a directory of random shapes (metres) that no fpte test uses: convex blobs and unions of
two blobs, largest extent drawn log-uniformly from 2 to 25 cm, saved in a random orientation,
every third one with holes (not watertight), as OBJ, STL and PLY.

Usage: python scripts/make_random_shapes.py DIR [N] [SEED] [MIN_CM] [MAX_CM]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation


def blob(rng: np.random.Generator) -> trimesh.Trimesh:
    """The convex hull of points drawn in an ellipsoid of random proportions (1 : 0.3-1 : 0.3-1)."""
    axes = np.array([1.0, rng.uniform(0.3, 1.0), rng.uniform(0.3, 1.0)])
    d = rng.normal(size=(int(rng.integers(12, 60)), 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return trimesh.convex.convex_hull(d * axes * rng.uniform(0.7, 1.0, size=(len(d), 1)))


def shape(rng: np.random.Generator) -> tuple[str, trimesh.Trimesh]:
    if rng.random() < 0.6:
        return "blob", blob(rng)
    a, b = blob(rng), blob(rng)  # a union of two overlapping blobs: not convex
    b.apply_scale(rng.uniform(0.4, 0.9))
    b.apply_translation(rng.normal(size=3) * 0.6)
    return "pair", trimesh.util.concatenate([a, b])


def main() -> None:
    out = Path(sys.argv[1])
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 12
    rng = np.random.default_rng(int(sys.argv[3]) if len(sys.argv) > 3 else 0)
    lo_cm = float(sys.argv[4]) if len(sys.argv) > 4 else 2.0
    hi_cm = float(sys.argv[5]) if len(sys.argv) > 5 else 25.0
    out.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        kind, m = shape(rng)
        size = float(np.exp(rng.uniform(np.log(lo_cm), np.log(hi_cm)))) / 100.0
        m.apply_scale(size / float(m.extents.max()))
        T = np.eye(4)
        T[:3, :3] = Rotation.random(random_state=int(rng.integers(2**31))).as_matrix()
        m.apply_transform(T)
        if i % 3 == 2:  # holes: drop a few faces
            keep = np.ones(len(m.faces), bool)
            keep[rng.choice(len(m.faces), size=max(1, len(m.faces) // 15), replace=False)] = False
            m = trimesh.Trimesh(m.vertices, m.faces[keep], process=False)
        ext = ("obj", "stl", "ply")[i % 3]
        f = out / f"{kind}_{i:02d}.{ext}"
        m.export(f)
        print(f, f"{100 * size:.1f} cm", "watertight" if m.is_watertight else "open")


if __name__ == "__main__":
    main()

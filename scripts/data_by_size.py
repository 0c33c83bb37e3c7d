"""Attempts and positive rate of a mesh-directory data set by the meshes' largest extent.

Usage: python scripts/data_by_size.py DATA MESH_DIR [EDGES_CM, default 2,5,10,15,26]
(the extent of each mesh as `load_mesh_object` stands it; the job's own --scale-range, if any,
is not applied)"""

from __future__ import annotations

import sys
import warnings

from fpte.data.dataset import open_dataset
from fpte.scene.objects import load_mesh_directory


def main() -> None:
    per_object = open_dataset(sys.argv[1]).info().per_object
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        size = {n: 100 * float(s.extents().max()) for n, s in load_mesh_directory(sys.argv[2]).items()}
    edges = [float(e) for e in (sys.argv[3] if len(sys.argv) > 3 else "2,5,10,15,26").split(",")]
    print("| largest extent | attempts | positive rate |")
    print("|---|---|---|")
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        rows = [st for name, st in per_object.items() if lo <= size[name] < hi]
        n, pos = sum(st.attempts for st in rows), sum(st.positives for st in rows)
        print(f"| {lo:g}-{hi:g} cm | {n:,} | {pos / n if n else float('nan'):.3f} |")


if __name__ == "__main__":
    main()

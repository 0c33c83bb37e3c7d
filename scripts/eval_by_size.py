"""Successes of an `fpte eval --json` run on a mesh directory, by the meshes' largest extent.

Usage: python scripts/eval_by_size.py EVAL.json MESH_DIR [EDGES_CM, default 2,5,10,15,26]
The extent is the bounding box of the mesh as `load_mesh_object` stands it on the table (rest_pose auto)."""

from __future__ import annotations

import json
import sys
import warnings
from collections import defaultdict

from fpte.scene.objects import load_mesh_directory


def main() -> None:
    rows = json.loads(open(sys.argv[1]).read())["rows"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        size = {n: 100 * float(s.extents().max()) for n, s in load_mesh_directory(sys.argv[2]).items()}
    edges = [float(e) for e in (sys.argv[3] if len(sys.argv) > 3 else "2,5,10,15,26").split(",")]
    strategies = list(dict.fromkeys(r["strategy"] for r in rows))
    table: dict[tuple[float, float], dict[str, list[int]]] = defaultdict(lambda: defaultdict(lambda: [0, 0]))
    for r in rows:
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            if lo <= size[r["object"]] < hi:
                table[(lo, hi)][r["strategy"]][0] += int(r["success"])
                table[(lo, hi)][r["strategy"]][1] += 1
    print("| largest extent | " + " | ".join(strategies) + " |")
    print("|---" * (len(strategies) + 1) + "|")
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        cells = [f"{table[(lo, hi)][s][0]}/{table[(lo, hi)][s][1]}" for s in strategies]
        print(f"| {lo:g}-{hi:g} cm | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

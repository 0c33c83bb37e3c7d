"""`fpte eval --objects DIR --json EVAL` success by how each mesh was made solid (the listing of
`fpte scene --list --mesh-dir DIR --json LISTING`) and by mesh kind (the file name's prefix).

Usage: python benchmarks/eval_by_solid_method.py LISTING.json EVAL.json [EVAL2.json ...] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("listing")
    ap.add_argument("evals", nargs="+")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    method = {
        r["name"]: str(r["solid_method"] or "refused")
        for r in json.loads(Path(a.listing).read_text())["meshes"]
    }
    out = {}
    for path in a.evals:
        rows = json.loads(Path(path).read_text())["rows"]
        table: dict[str, dict[str, list[int]]] = defaultdict(lambda: defaultdict(lambda: [0, 0, 0]))
        for r in rows:
            for group in (
                f"method:{method.get(r['object'], '?')}",
                f"kind:{r['object'].rsplit('_', 1)[0]}",
                "all",
            ):
                cell = table[group][r["strategy"]]
                cell[0] += bool(r["success"])
                cell[1] += 1
                cell[2] += bool(r["error"])
        out[path] = {
            g: {s: {"success": c[0], "episodes": c[1], "errors": c[2]} for s, c in d.items()}
            for g, d in table.items()
        }
        print(path)
        for g in sorted(table):
            print(
                f"  {g:28s} "
                + "  ".join(f"{s} {c[0]}/{c[1]} (err {c[2]})" for s, c in sorted(table[g].items()))
            )
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()

"""The dev-set table of docs/meshes.md: each mesh's solid (from `fpte scene --list --mesh-dir DIR
--json LISTING`) against the winding-number reference of `benchmarks/mesh_solid_candidates.py`
(``--candidates``) and the generator's intended volume (DIR/manifest.json).

Usage: python benchmarks/mesh_import_devset.py DIR LISTING.json CANDIDATES.json [--json OUT]
       [--timing "cold 123 s, warm 4 s, load 11"]
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path
from typing import Any


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir")
    ap.add_argument("listing")
    ap.add_argument("candidates")
    ap.add_argument("--json", default=None)
    ap.add_argument("--timing", default="")
    a = ap.parse_args()
    manifest = json.loads((Path(a.dir) / "manifest.json").read_text())
    reference = {
        r["file"]: r.get("reference_m3") for r in json.loads(Path(a.candidates).read_text())["meshes"]
    }
    rows: list[dict[str, Any]] = []
    for r in json.loads(Path(a.listing).read_text())["meshes"]:
        file = Path(r["file"]).name
        ref, intended = reference.get(file), manifest[file]["volume_m3"]
        vol = r["solid_volume_m3"]
        row = {
            "file": file,
            "note": manifest[file]["note"],
            "solid_method": r["solid_method"],
            "collision": r["collision"],
            "pieces": r["pieces"],
            "solid_cm3": None if vol is None else 1e6 * vol,
            "reference_cm3": None if ref is None else 1e6 * ref,
            "intended_cm3": 1e6 * intended,
            "ratio_to_reference": None if vol is None or not ref else vol / ref,
            "ratio_to_intended": None if vol is None else vol / intended,
            "seconds": r["seconds"],
            "warnings": len(r["warnings"]),
            "error": r["error"],
        }
        rows.append(row)
        ratio = "-" if row["ratio_to_reference"] is None else f"{row['ratio_to_reference']:.3f}"
        print(
            f"{file:20s} {str(r['solid_method']):15s} {ratio:>6s} "
            f"{'-' if vol is None else f'{vol / intended:.3f}':>6s} {r['collision']} {r['pieces']} "
            f"{r['error'] or ''}"
        )
    within = [
        x for x in rows if x["ratio_to_reference"] is not None and 0.75 <= x["ratio_to_reference"] <= 1.25
    ]
    summary = {
        "meshes": len(rows),
        "within_0.75_1.25_of_reference": len(within),
        "within_0.75_1.25_of_intended": sum(
            x["ratio_to_intended"] is not None and 0.75 <= x["ratio_to_intended"] <= 1.25 for x in rows
        ),
        "refused": [x["file"] for x in rows if x["error"]],
        "by_solid_method": dict(Counter(str(x["solid_method"]) for x in rows)),
        "by_collision": dict(Counter(str(x["collision"]) for x in rows)),
        "timing": a.timing,
    }
    print(json.dumps(summary, indent=1))
    if a.json:
        Path(a.json).write_text(json.dumps({"summary": summary, "meshes": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()

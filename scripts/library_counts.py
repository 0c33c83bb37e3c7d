"""Counts of the built-in object library by split, family and size bucket, and mass ranges.

Usage: python scripts/library_counts.py [VERSION] [--json FILE]
Size = the object's largest extent; buckets in cm: 2-5, 5-10, 10-15, 15-20, 20-30 (edges
included in the bucket above, 30 in the last)."""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

from fpte.data.dataset import object_family
from fpte.scene.objects.library import LIBRARY_VERSION, object_library

EDGES_CM = (2.0, 5.0, 10.0, 15.0, 20.0, 30.0)


def _bucket(size_cm: float) -> str:
    for lo, hi in zip(EDGES_CM[:-1], EDGES_CM[1:], strict=True):
        if lo <= size_cm < hi or (hi == EDGES_CM[-1] and size_cm <= hi + 1e-9 and size_cm >= lo):
            return f"{lo:g}-{hi:g}"
    return "under_2" if size_cm < EDGES_CM[0] else "over_30"


def library_counts(version: int) -> dict[str, object]:
    out: dict[str, object] = {
        "library_version": version,
        "size_buckets_cm": [f"{a:g}-{b:g}" for a, b in zip(EDGES_CM[:-1], EDGES_CM[1:], strict=True)],
    }
    for split in ("train", "val", "test"):
        lib = object_library(split, version)
        fam: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
        size_totals: dict[str, int] = defaultdict(int)
        mass: dict[str, list[float]] = {}
        for name, obj in lib.items():
            f = object_family(name)
            b = _bucket(100.0 * float(max(obj.extents())))
            fam[f][b] += 1
            fam[f]["total"] += 1
            size_totals[b] += 1
            m = obj.mass()
            lo, hi = mass.get(f, [m, m])
            mass[f] = [round(min(lo, m), 4), round(max(hi, m), 4)]
        out[split] = {
            "objects": len(lib),
            "distinct": len(set(lib.values())),
            "families": len(fam),
            "by_size": dict(sorted(size_totals.items())),
            "by_family": {k: dict(sorted(v.items())) for k, v in sorted(fam.items())},
            "mass_kg_by_family": dict(sorted(mass.items())),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("version", nargs="?", type=int, default=LIBRARY_VERSION)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    res = library_counts(args.version)
    text = json.dumps(res, indent=1)
    if args.json is not None:
        args.json.write_text(text + "\n")
    for split in ("train", "val", "test"):
        s = res[split]
        assert isinstance(s, dict)
        print(
            f"{split}: {s['objects']} objects ({s['distinct']} distinct), {s['families']} families, "
            f"by size {s['by_size']}"
        )


if __name__ == "__main__":
    main()

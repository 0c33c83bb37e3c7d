"""Attempts and positive rate of a data set by object scale (the data job's --scale-range).

Usage: python scripts/data_by_scale.py DATA [EDGES, default 0.3,0.5,0.7,0.9,1.1,1.3]"""

from __future__ import annotations

import sys

from fpte.data.dataset import open_dataset


def main() -> None:
    ds = open_dataset(sys.argv[1])
    scale = ds.scenes(["object_scale"])["object_scale"]
    at = ds.attempts(["scene_row", "label"])
    s, y = scale[at["scene_row"]], at["label"].astype(bool)
    edges = [float(e) for e in (sys.argv[2] if len(sys.argv) > 2 else "0.3,0.5,0.7,0.9,1.1,1.3").split(",")]
    print("| object scale | attempts | positive rate |")
    print("|---|---|---|")
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        m = (s >= lo) & (s < hi) if hi < edges[-1] else (s >= lo) & (s <= hi)
        print(f"| {lo:g}-{hi:g} | {int(m.sum()):,} | {y[m].mean() if m.any() else float('nan'):.3f} |")


if __name__ == "__main__":
    main()

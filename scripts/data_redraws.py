"""Scenes of data sets whose placement was redrawn (the object was not at rest where placed).

Usage: python scripts/data_redraws.py DATA [DATA ...]"""

from __future__ import annotations

import sys

from fpte.data.dataset import open_dataset


def main() -> None:
    total = redrawn = 0
    for path in sys.argv[1:]:
        r = open_dataset(path).scenes(["placement_redraws"])["placement_redraws"]
        total, redrawn = total + len(r), redrawn + int((r > 0).sum())
        print(f"{path}: {len(r)} scenes, {int((r > 0).sum())} redrawn")
    print(f"all: {total} scenes, {redrawn} redrawn")


if __name__ == "__main__":
    main()

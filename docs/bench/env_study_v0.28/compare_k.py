"""The env study at K = 512 (0.27.0/0.28.0, the same plans) against 0.25.0's at K = 64, scene by
scene (the same cells and scene seeds): FPTE's discordant pairs and McNemar's exact p.

    python docs/bench/env_study_v0.28/compare_k.py NEW_EPISODES.jsonl[.gz] OLD_EPISODES.jsonl[.gz]
"""

from __future__ import annotations

import gzip
import json
import sys
from collections import defaultdict
from math import comb


def rows(path: str) -> dict[tuple[str, int, str], dict]:
    op = gzip.open if path.endswith(".gz") else open
    out = {}
    with op(path, "rt") as f:
        for line in f:
            r = json.loads(line)
            out[(r["cell"], r["scene_seed"], r["strategy"])] = r
    return out


def mcnemar(b: int, c: int) -> float:
    n = b + c
    return 1.0 if n == 0 else min(1.0, 2 * sum(comb(n, i) for i in range(min(b, c) + 1)) / 2**n)


def main() -> None:
    new, old = rows(sys.argv[1]), rows(sys.argv[2])
    cells: dict[str, list] = defaultdict(list)
    for (cell, seed, strategy), r in new.items():
        if (cell, seed, strategy) in old:
            cells[(cell, strategy)].append((r["success"], old[(cell, seed, strategy)]["success"]))
    print("| environment | scenes | FPTE K = 512 / K = 64 | only 512 / only 64 (p) | traditional 512 / 64 | plan-all-reached 512 / 64 |")
    print("|---|---|---|---|---|---|")
    for cell in dict.fromkeys(c for c, _ in cells):
        f = cells[(cell, "fpte")]
        t, p = cells.get((cell, "traditional"), []), cells.get((cell, "plan-all-reached"), [])
        b = sum(1 for a, o in f if a and not o)
        c = sum(1 for a, o in f if o and not a)
        line = (
            f"| {cell.removeprefix('env/')} | {len(f)} | {sum(a for a, _ in f)} / {sum(o for _, o in f)} | "
            f"{b} / {c} ({mcnemar(b, c):.2g}) | {sum(a for a, _ in t)} / {sum(o for _, o in t)} | "
            f"{sum(a for a, _ in p)} / {sum(o for _, o in p)} |"
        )
        print(line)


if __name__ == "__main__":
    main()

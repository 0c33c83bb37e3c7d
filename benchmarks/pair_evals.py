"""Two or more `fpte eval --json` files on the same scenes, paired: each file's successes per
strategy against the first file's, the scenes only one of them lifted, and McNemar's exact p.

    python benchmarks/pair_evals.py BASE.json[.gz] OTHER.json[.gz] [...]
"""

from __future__ import annotations

import argparse
import gzip
import json
from math import comb
from typing import Any


def rows(path: str) -> dict[tuple[int, str], dict[str, Any]]:
    with gzip.open(path, "rt") if path.endswith(".gz") else open(path) as f:
        doc = json.load(f)
    return {(int(r["scene"]), str(r["strategy"])): r for r in doc["rows"]}


def mcnemar_p(gains: int, losses: int) -> float:
    m, k = gains + losses, min(gains, losses)
    return min(1.0, 2 * sum(comb(m, i) for i in range(k + 1)) / 2**m) if m else 1.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base")
    ap.add_argument("others", nargs="+")
    a = ap.parse_args()
    base = rows(a.base)
    for path in a.others:
        new = rows(path)
        for st in sorted({k[1] for k in new}):
            keys = [k for k in new if k[1] == st and k in base]
            b = sum(bool(base[k]["success"]) for k in keys)
            n = sum(bool(new[k]["success"]) for k in keys)
            gain = sum(bool(new[k]["success"]) and not base[k]["success"] for k in keys)
            loss = sum(bool(base[k]["success"]) and not new[k]["success"] for k in keys)
            print(f"{path}: {st} {n}/{len(keys)} against {b}/{len(keys)}, +{gain} / -{loss}, "
                  f"McNemar p = {mcnemar_p(gain, loss):.2f}")  # fmt: skip


if __name__ == "__main__":
    main()

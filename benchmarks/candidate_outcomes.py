"""How FPTE's executed candidates fail (`benchmarks/ranking_headroom.py` output): of the candidates
scored above a threshold that did not lift, how many diverged, touched the object on the way in,
ended with no finger on it, or held it until the disturbance shook it loose; and the scenes where
FPTE's choice failed while others of its top N lifted.

    python benchmarks/candidate_outcomes.py DIR [DIR ...] [--above 0.5]
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def outcomes(path: str, above: float) -> dict[str, object]:
    c = np.load(f"{path}/candidates.npz")
    s, p = c["success"], c["score"]
    fail = (p > above) & ~s
    fingers = np.array([bin(int(x)).count("1") for x in c["fingers"]])
    chosen = c["chosen"]
    scenes = np.unique(c["scene"])
    lucky = [int(i) for i in scenes if not s[chosen & (c["scene"] == i)].any() and s[c["scene"] == i].any()]
    return {
        "dir": path,
        "candidates": int(len(s)),
        "candidate_success": round(float(s.mean()), 3),
        "chosen_success": int(s[chosen].sum()),
        "scenes": int(len(scenes)),
        f"failed_above_{above:g}": int(fail.sum()),
        "of_them": {
            "diverged": int((fail & c["diverged"]).sum()),
            "touched_the_object_before_closing": int((fail & c["unintended"]).sum()),
            "no_finger_on_it_at_the_end": int((fail & (fingers == 0)).sum()),
            "held_until_the_disturbance": int((fail & c["held"]).sum()),
            "rose_under_1_cm": int((fail & (c["object_rise"] < 0.01)).sum()),
        },
        "chosen_touched_the_object_before_closing": int((chosen & c["unintended"]).sum()),
        "scenes_chosen_failed_another_lifted": len(lucky),
        "scenes_none_lifted": int(sum(not s[c["scene"] == i].any() for i in scenes)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+")
    ap.add_argument("--above", type=float, default=0.5)
    a = ap.parse_args()
    print(json.dumps([outcomes(d, a.above) for d in a.dirs], indent=1))


if __name__ == "__main__":
    main()

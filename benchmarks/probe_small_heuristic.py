"""Probe: does the data engine's heuristic, with shallower contacts and less table clearance,
find grasps on small objects that lift in physics? `fpte eval` with the heuristic proposer on a
mesh directory, the variant's `HeuristicConfig` defaults patched in this process (one worker).

    python benchmarks/probe_small_heuristic.py MESH_DIR N_SCENES --variant default|pinch [--json FILE]

pinch: table_clearance 2 mm (default 8), contact_depth_range 0.5-5 cm below the top (1.2-5),
pre_clearance 1.5 cm (2.5). An experiment, not a proposer: nothing in fpte uses the variant.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import fpte.grasp.heuristic as heuristic

PINCH = {"table_clearance": 0.002, "contact_depth_range": (0.005, 0.05), "pre_clearance": 0.015}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mesh_dir")
    ap.add_argument("n_scenes", type=int)
    ap.add_argument("--variant", choices=("default", "pinch"), default="default")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    if a.variant == "pinch":
        init = heuristic.HeuristicConfig.__init__

        def patched(self, *args, **kw):  # type: ignore[no-untyped-def]
            for k, v in PINCH.items():
                kw.setdefault(k, v)
            init(self, *args, **kw)

        heuristic.HeuristicConfig.__init__ = patched  # type: ignore[method-assign]
    from fpte.experiments.evaluate import EvalConfig, run_eval

    cfg = EvalConfig(
        objects=a.mesh_dir,
        n_scenes=a.n_scenes,
        generator="heuristic",
        strategies=("fpte", "plan-all-reached"),
    )
    rep = run_eval(cfg, workers=1)
    rows = [dataclasses.asdict(r) for r in rep.rows]
    summary = {
        s: {
            "episodes": sum(r["strategy"] == s for r in rows),
            "successes": sum(r["success"] for r in rows if r["strategy"] == s),
            "executed": sum(r["executed"] for r in rows if r["strategy"] == s),
        }
        for s in cfg.strategies
    }
    print(a.variant, json.dumps(summary))
    if a.json:
        out = {"variant": a.variant, "overrides": PINCH if a.variant == "pinch" else {}, "summary": summary}
        Path(a.json).write_text(json.dumps({**out, "rows": rows}, indent=1, default=str))


if __name__ == "__main__":
    main()

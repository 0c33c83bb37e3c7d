"""Where fabrics ends datagen's pinch targets: per scene of a family, how many pinches are
reached, the terminal palm position error and its height above the target.

    python scripts/proposer_reach.py FAMILY SCENES [HEURISTIC_OVERRIDES_JSON] [--label]

The scenes are `scripts/proposer_by_family.py`'s (job seed 0, K = 16, the table pinch on,
library v4 train objects of the family): `SceneGenerator.prepare` (scene, heuristic, fabrics),
and with ``--label`` the physics and labels of each attempt as well.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import proposer_by_family as pbf  # noqa: E402

from fpte.data.generate import GenerationConfig, SceneGenerator  # noqa: E402
from fpte.scene.objects import list_objects  # noqa: E402


def main() -> None:
    args = [a for a in sys.argv[1:] if a != "--label"]
    fam, scenes = args[0], int(args[1])
    pbf._patch_heuristic(json.loads(args[2]) if len(args) > 2 else {})
    cfg = GenerationConfig(
        objects="new", library_version=4, grasps_per_scene=16, pinch_grasps=True, seed=0, n_scenes=scenes
    )
    gen = SceneGenerator(cfg)
    gen.object_names = [n for n in list_objects("new", 4) if pbf._family(n) == fam]
    for i in range(scenes):
        t0 = time.time()
        p = gen.prepare(i)
        pl = p.plan
        q = np.asarray(p.proposals.is_pinch, bool)
        dz = pl.Ts_world_palm_terminal[:, 2, 3] - p.grasps.to_world(p.T_wo)[:, 2, 3]
        print(
            f"scene {i} {p.name} pinch {q.sum()}/{len(q)} reached {int(pl.reached[q].sum())} "
            f"pos_err_mm {np.round(1000 * pl.position_error[q], 1).tolist()} "
            f"dz_mm {np.round(1000 * dz[q], 1).tolist()} ({time.time() - t0:.0f} s)",
            flush=True,
        )
        if "--label" in sys.argv:
            _, atts, _ = gen.label(p)
            for a, qq in zip(atts, q, strict=True):
                print(
                    f"   pinch={int(qq)} reached={int(a.reached)} err={1000 * a.position_error:.1f}mm "
                    f"fingers={a.finger_contacts:04b} slip={a.slip:.3f} rise={a.object_rise:.3f} "
                    f"held={int(a.held_before_disturbance)} label={int(a.label)}",
                    flush=True,
                )


if __name__ == "__main__":
    main()

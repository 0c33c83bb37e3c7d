"""Does the data engine's heuristic proposer find grasps on an object set, per family?

Usage: python scripts/heuristic_coverage.py [--objects new] [--per-family 4] [--pinch on|off]
       [--camera real|perfect] [--json FILE]
For each family, ``--per-family`` objects spread over its sizes: the object alone on the table
(seeded placement), its cloud from the camera (``real``: a camera drawn as data generation draws
it; ``perfect``: exact depth and segmentation), and the heuristic with data generation's settings
(16 grasps, part grasps and the hand self-check on). Reports per family the share of objects on
which the proposer found at least one grasp and the mean number of distinct proposals; no
planning and no physics (`fpte datagen` measures those)."""

from __future__ import annotations

import argparse
import json
import re
from collections import defaultdict
from pathlib import Path

import numpy as np

from fpte.errors import FpteError
from fpte.grasp.heuristic import HeuristicConfig, propose_grasps_detailed
from fpte.robot import RobotModel
from fpte.scene.camera import DepthCamera
from fpte.scene.objects import object_library
from fpte.scene.pointcloud import object_frame_from_cloud
from fpte.scene.randomization import NO_NOISE, RandomizationConfig, draw_randomization
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig


def _family(name: str) -> str:
    return re.sub(r"_v?\d+$", "", name)


def coverage(objects: str, per_family: int, pinch: bool, real_camera: bool) -> dict[str, object]:
    robot = RobotModel.lbr4_allegro()
    fams: dict[str, list[str]] = defaultdict(list)
    lib = object_library(objects)
    for name in lib:
        fams[_family(name)].append(name)
    out: dict[str, object] = {}
    for fam, names in sorted(fams.items()):
        names.sort(key=lambda n: float(max(lib[n].extents())))
        pick = [
            names[i] for i in np.linspace(0, len(names) - 1, min(per_family, len(names))).round().astype(int)
        ]
        found, n_prop, sizes, why = 0, [], [], []
        for k, name in enumerate(pick):
            rng = np.random.default_rng([11, k])
            cam_noise = draw_randomization(RandomizationConfig(), rng).camera if real_camera else NO_NOISE
            scene = build_scene(SceneConfig(objects=(ObjectPlacement(name),), seed=k), robot=robot)
            sizes.append(round(100 * float(max(lib[name].extents())), 1))
            try:
                obs = DepthCamera(scene).observe(scene.new_data(), n_points=1024, rng=rng, noise=cam_noise)
                T_wo = object_frame_from_cloud(obs.points_world)
                cam = [float(v) for v in obs.T_world_camera[:3, 3]]
                res = propose_grasps_detailed(
                    obs.points_world,
                    T_wo,
                    robot,
                    HeuristicConfig(
                        n_grasps=16,
                        seed=k,
                        view_point=(cam[0], cam[1], cam[2]),
                        part_grasps=True,
                        pinch_grasps=pinch,
                        hand_self_check=True,
                    ),
                    table_z=scene.table_top_z,
                )
                found += int(res.n_distinct > 0)
                n_prop.append(res.n_distinct)
            except FpteError as exc:
                n_prop.append(0)
                why.append(type(exc).__name__)
        out[fam] = {
            "objects": len(pick),
            "sizes_cm": sizes,
            "with_proposals": found,
            "mean_distinct_proposals": round(float(np.mean(n_prop)), 2),
            "errors": sorted(set(why)),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", default="new")
    ap.add_argument("--per-family", type=int, default=4)
    ap.add_argument("--pinch", choices=("on", "off"), default="off")
    ap.add_argument("--camera", choices=("real", "perfect"), default="real")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    res = coverage(a.objects, a.per_family, a.pinch == "on", a.camera == "real")
    res = {"objects": a.objects, "pinch": a.pinch, "camera": a.camera, "per_family": res}
    if a.json is not None:
        a.json.write_text(json.dumps(res, indent=1) + "\n")
    for fam, r in res["per_family"].items():  # type: ignore[union-attr]
        n, m = r["with_proposals"], r["objects"]
        print(f"{fam:14s} {n}/{m} with proposals, mean {r['mean_distinct_proposals']}, sizes {r['sizes_cm']}")


if __name__ == "__main__":
    main()

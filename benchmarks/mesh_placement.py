"""How many placements of a mesh directory's objects come to rest (`build_scene` over seeds).

Usage: python benchmarks/mesh_placement.py DIR [--mesh-pose auto|as_given|stable] [--seeds 3]
Prints, per mesh, the redraws each seed needed (X: refused after them), then the total."""

from __future__ import annotations

import argparse
import warnings

from fpte.errors import SceneError
from fpte.scene.objects import load_mesh_directory
from fpte.scene.objects.rest_pose import REST_POSES
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("dir")
    ap.add_argument("--mesh-pose", default="auto", choices=REST_POSES)
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # not-watertight notices
        specs = load_mesh_directory(args.dir, rest_pose=args.mesh_pose)
    placed = 0
    for name in sorted(specs):
        got: list[str] = []
        for seed in range(args.seeds):
            try:
                cfg = SceneConfig(objects=(ObjectPlacement(name),), seed=seed)
                got.append(str(build_scene(cfg, user_objects=specs).placement_redraws))
                placed += 1
            except SceneError:
                got.append("X")
        print(f"{name:24s} {' '.join(got)}")
    print(f"placed {placed} of {args.seeds * len(specs)} ({args.mesh_pose})")


if __name__ == "__main__":
    main()

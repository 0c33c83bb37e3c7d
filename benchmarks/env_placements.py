"""How many of the env study's clutter scenes build (`build_scene` of each `Environment.scene_config`).

Usage: python benchmarks/env_placements.py [--objects test] [--clutter 2,3,4,5,6] [--scenes 12]
       [--seed 0]
Prints each scene that ends in a `SceneError` (its objects and the error), then per clutter level
the scenes built and refused; the scenes are the ones `fpte experiment report --studies env`
(and `fpte eval --clutter N --boxes 2`) draws."""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from fpte.data.generate import scene_seed
from fpte.errors import SceneError
from fpte.experiments.evaluate import Environment, resolve_objects
from fpte.robot import RobotModel
from fpte.scene.scene import build_scene


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--objects", default="test")
    ap.add_argument("--clutter", default="2,3,4,5,6")
    ap.add_argument("--scenes", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    robot = RobotModel.lbr4_allegro()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a mesh directory's not-watertight notices
        names, user = resolve_objects(args.objects)
    for n in (int(c) for c in args.clutter.split(",")):
        env = Environment(f"clutter {n}", clutter=n, boxes=2)
        refused = 0
        for i in range(args.scenes):
            seed = int(np.random.default_rng(scene_seed(args.seed, i)).integers(2**31))
            cfg = env.scene_config(names, names[i % len(names)], seed)
            try:
                build_scene(cfg, robot=robot, user_objects=user)
            except SceneError as exc:
                refused += 1
                print(f"clutter {n} scene {i} {[o.name for o in cfg.objects]}: {exc}", flush=True)
        print(f"clutter {n}: {args.scenes - refused} built, {refused} refused", flush=True)


if __name__ == "__main__":
    main()

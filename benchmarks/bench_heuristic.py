"""The heuristic proposer stage by stage.

The scene of ``fpte bench decision`` (its seed picks a train object; 1024 cloud points) and
any objects named after it; per object, ``propose_grasps_detailed`` at K grasps, after a
warm-up (numba compiles or loads its cache on the first call). Every row is the minimum over
the repeats (other work on the machine only adds time).

    python benchmarks/bench_heuristic.py [--k 128] [--repeat 5] [--seed 0] [--objects bowl_03,...]

Stages are timed by wrapping the functions below (inclusive times; nested ones overlap).
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import numpy as np

from fpte.grasp import geometry, heuristic, kernels, parts, pinch, rim, shape, surface
from fpte.grasp.heuristic import HeuristicConfig, HeuristicProposals, propose_grasps_detailed
from fpte.robot.hand import HandKinematics
from fpte.robot.hand_kernels import HandKernels
from fpte.scene.camera import DepthCamera
from fpte.scene.objects import list_objects
from fpte.scene.pointcloud import object_frame_from_cloud
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig

STAGES: list[tuple[Any, str]] = [
    (heuristic, "estimate_shape"),
    (heuristic, "_distinct"),
    (surface, "candidates"),
    (surface, "_palm_poses"),
    (surface, "_contact_lines"),
    (kernels, "cloud_contacts"),
    (surface, "evaluate"),
    (rim, "evaluate"),
    (pinch, "evaluate"),
    (shape, "_touch"),
    (shape, "_pre_grasp"),
    (shape, "_grasp"),
    (HandKernels, "ik"),
    (HandKernels, "self_clearance"),
    (HandKinematics, "forward"),
    (geometry.ConvexRegion, "clip_lines"),
    (geometry.ConvexRegion, "clear_of"),
    (geometry.ConvexRegion, "all_clear"),
    (rim.ConcaveOccupancy, "all_clear"),
    (parts.Parts, "all_clear"),
    (rim, "detect_open_top"),
    (rim, "rim_candidates"),
    (kernels, "wall_contacts"),
    (parts, "split_parts"),
    (parts, "part_candidates"),
]

_times: dict[str, float] = defaultdict(float)


def _instrument() -> None:
    for owner, name in STAGES:
        f = getattr(owner, name)
        label = f"{getattr(owner, '__name__', '?').split('.')[-1]}.{name}"

        def timed(*a: Any, _f: Callable[..., Any] = f, _label: str = label, **k: Any) -> Any:
            t = time.perf_counter()
            try:
                return _f(*a, **k)
            finally:
                _times[_label] += time.perf_counter() - t

        setattr(owner, name, timed)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--k", type=int, default=128)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0, help="scene seed, as fpte bench decision's")
    ap.add_argument("--objects", default="", help="more objects (comma-separated)")
    args = ap.parse_args()
    names = list_objects("train")
    first = names[int(np.random.default_rng(args.seed).integers(len(names)))]
    objects = [first, *(o for o in args.objects.split(",") if o)]
    _instrument()
    hand: HandKinematics | None = None
    for name in objects:
        scene = build_scene(SceneConfig(objects=(ObjectPlacement(name),), seed=args.seed))
        robot = scene.robot
        hand = hand if hand is not None and hand.robot is robot else HandKinematics(robot)
        cloud = DepthCamera(scene).observe(
            scene.new_data(), n_points=1024, rng=np.random.default_rng(args.seed)
        )
        pts = cloud.points_world
        T_wo, table_z = object_frame_from_cloud(pts), float(scene.table_top_z)
        best: dict[str, float] = {}
        out: HeuristicProposals | None = None
        cfg = HeuristicConfig(n_grasps=args.k, seed=args.seed)
        for r in range(args.repeat + 1):
            _times.clear()
            t = time.perf_counter()
            out = propose_grasps_detailed(pts, T_wo, robot, cfg, table_z, hand=hand)
            total = time.perf_counter() - t
            if r and (not best or total < best["total"]):
                best = {"total": total, **_times}
        assert out is not None
        print(
            f"\n{name}: K={args.k}, {out.n_candidates} candidates, {out.n_valid} valid; {best['total']:.3f} s"
        )
        for label in sorted(best, key=lambda k: -best[k]):
            if label != "total" and best[label] >= 0.002:
                print(f"  {label:34s} {best[label]:7.3f}")


if __name__ == "__main__":
    main()

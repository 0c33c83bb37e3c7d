"""The heuristic proposer with ``HeuristicConfig.compiled_stages2`` on and off, in one process
on the same clouds, stage by stage.

The scene of ``fpte bench decision`` (its seed picks a train object; 1024 cloud points) and
any objects named after it; per object, ``propose_grasps_detailed`` at K grasps with the
second compiled round off ("old": the first round of `fpte.grasp.fused` only) and on ("new"),
alternating, after a warm-up of each (numba compiles or loads its cache on the first call).
Every row is the minimum over the repeats (other work on the machine only adds time), and the
two paths' proposals are compared.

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

from fpte.grasp import fused_hand, fused_stages, geometry, heuristic, parts, rim, stages
from fpte.grasp.heuristic import HeuristicConfig, HeuristicProposals, propose_grasps_detailed
from fpte.robot.hand import HandKinematics
from fpte.scene.camera import DepthCamera
from fpte.scene.objects import list_objects
from fpte.scene.pointcloud import object_frame_from_cloud
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig

STAGES: list[tuple[Any, str]] = [
    (heuristic, "_estimate_shape"),
    (heuristic, "_candidates"),
    (heuristic, "_distinct"),
    (stages, "_estimate_shape"),
    (stages, "_palm_poses"),
    (stages, "_contact_lines"),
    (stages, "cloud_contacts"),
    (fused_stages, "cloud_contacts"),
    (stages, "_evaluate"),
    (stages, "fingertip_ik"),
    (fused_hand.HandKernels, "ik"),
    (stages, "hand_self_clearance"),
    (fused_hand.HandKernels, "self_clearance"),
    (HandKinematics, "forward"),
    (geometry.ConvexRegion, "clip_lines"),
    (geometry.ConvexRegion, "clear_of"),
    (geometry.ConvexRegion, "all_clear"),
    (rim.ConcaveOccupancy, "clear_of"),
    (rim.ConcaveOccupancy, "all_clear"),
    (parts.Parts, "clear_of"),
    (parts.Parts, "all_clear"),
    (rim, "detect_open_top"),
    (rim, "rim_candidates"),
    (rim, "_wall_contacts"),
    (fused_stages, "wall_contacts"),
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


def _same(a: HeuristicProposals, b: HeuristicProposals) -> bool:
    if (a.n_candidates, a.n_valid, a.n_distinct, a.rejected) != (
        b.n_candidates,
        b.n_valid,
        b.n_distinct,
        b.rejected,
    ):
        return False
    pairs = [
        (a.Ts_world_hand, b.Ts_world_hand),
        (a.contacts_world, b.contacts_world),
        (a.grasps.thetas_pre, b.grasps.thetas_pre),
        (a.grasps.thetas_grasp, b.grasps.thetas_grasp),
    ]
    return all(np.allclose(x, y, rtol=0.0, atol=1e-12) for x, y in pairs)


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
        best: dict[bool, dict[str, float]] = {}
        out: dict[bool, HeuristicProposals] = {}
        for r in range(args.repeat + 1):
            for new in (False, True):
                cfg = HeuristicConfig(n_grasps=args.k, seed=args.seed, compiled_stages2=new)
                _times.clear()
                t = time.perf_counter()
                out[new] = propose_grasps_detailed(pts, T_wo, robot, cfg, table_z, hand=hand)
                total = time.perf_counter() - t
                if r and (new not in best or total < best[new]["total"]):
                    best[new] = {"total": total, **_times}
        old, new = best[False], best[True]
        print(
            f"\n{name}: K={args.k}, {out[True].n_candidates} candidates, {out[True].n_valid} valid; "
            f"old {old['total']:.3f} s, new {new['total']:.3f} s, ratio {old['total'] / new['total']:.2f}; "
            f"same proposals: {_same(out[False], out[True])}"
        )
        for label in sorted(set(old) | set(new), key=lambda k: -max(old.get(k, 0.0), new.get(k, 0.0))):
            if label != "total" and max(old.get(label, 0.0), new.get(label, 0.0)) >= 0.002:
                print(f"  {label:34s} old {old.get(label, 0.0):7.3f}  new {new.get(label, 0.0):7.3f}")


if __name__ == "__main__":
    main()

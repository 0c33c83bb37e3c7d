"""Can the hand lift the small random shapes at all? A physics probe, no planner, no model.

For each mesh of DIR under ``--max-cm`` (largest extent), stand it on the table at (0.62, 0) as
`load_mesh_object` rests it, and execute the scripted top-down pinch (`fpte.grasp.scripted`:
palm down, fingers on the far side, thumb on the near side, closing THETA_PRE_TOPDOWN ->
THETA_GRASP_TOPDOWN) over a grid of yaws and palm heights, every variant in one batched
execution with the data engine's physics and success test. Prints, per object and per height,
how many variants lifted it.

Usage: python benchmarks/probe_small_scripted.py DIR [--max-cm 5] [--density 500] [--json F]
"""

from __future__ import annotations

import argparse
import json
import warnings

import numpy as np

from fpte.errors import PlanningError
from fpte.grasp.scripted import scripted_top_down
from fpte.robot import BatchKinematics
from fpte.scene.objects import load_mesh_directory
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig
from fpte.sim.execution import GraspExecutor


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("--max-cm", type=float, default=5.0)
    ap.add_argument("--density", type=float, default=500.0)
    ap.add_argument("--yaws", type=int, default=6, help="yaws over 180 degrees")
    ap.add_argument("--heights", default="-0.04,-0.03,-0.02,-0.01,0.0", help="palm height offsets (m)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        objs = load_mesh_directory(a.dir, density=a.density)
    heights = [float(h) for h in a.heights.split(",")]
    yaws = np.linspace(0.0, np.pi, a.yaws, endpoint=False)
    out: dict[str, object] = {}
    for name, spec in sorted(objs.items()):
        ext = spec.extents()
        if 100 * float(ext.max()) >= a.max_cm:
            continue
        cfg = SceneConfig(objects=(ObjectPlacement(name, xy=(0.62, 0.0), yaw=0.0),))
        scene = build_scene(cfg, user_objects={name: spec})
        kin = BatchKinematics(scene.robot, scene.T_world_base)
        c = scene.new_data().xpos[scene.object_body_ids[0]].copy()
        trajs, thetas, tags = [], [], []
        for h in heights:
            for y in yaws:
                try:
                    g = scripted_top_down(kin, scene.robot.q_home, c, yaw=float(y), height_offset=h)
                except PlanningError:
                    continue
                trajs.append(g.trajectory)
                thetas.append(g.theta_grasp)
                tags.append((h, float(y)))
        if not trajs:
            continue
        res = GraspExecutor(scene).execute(np.stack(trajs), 1.0 / 19, np.stack(thetas))
        per_h = {h: int(sum(bool(s) for s, t in zip(res.success, tags) if t[0] == h)) for h in heights}
        out[name] = {
            "extent_cm": [round(100 * float(e), 2) for e in ext],
            "mass_kg": spec.mass(),
            "variants": len(tags),
            "successes": int(res.success.sum()),
            "by_height": per_h,
            "diverged": int(res.diverged.sum()),
            "max_rise_cm": float(np.nanmax(res.object_rise) * 100),
        }
        print(
            f"{name:10s} {100 * ext[0]:4.1f} x {100 * ext[1]:4.1f} x {100 * ext[2]:4.1f} cm "
            f"{1000 * spec.mass():6.1f} g: {int(res.success.sum())}/{len(tags)} lifted; by palm height "
            + ", ".join(f"{h:+.2f}: {n}" for h, n in per_h.items())
        )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()

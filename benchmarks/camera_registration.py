"""How far the drawn hand-eye calibration error moves the target's cloud, and what the refinements leave.

    python benchmarks/camera_registration.py [--objects val] [--scenes 100] [--seed 0] [--json FILE]

The scenes and cameras of `fpte eval --objects OBJECTS --seed SEED` (scene i's object, placement
and drawn camera). For each, the target's cloud is put in the world with the true camera pose,
with the believed one (the calibration error), refined against the table
(`fpte.scene.table_registration`) and against the table and then the robot's pixels
(`fpte.scene.robot_registration`); the error is the mean displacement of the cloud's
points from where the true pose puts them: 3-D, horizontal and vertical. A measurement of
perception, not of grasping: no plan, no physics. Each observation is timed too (the camera's
ray cast, its errors, the cleanup and the refinement).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

REFINES = ("none", "table", "robot")  # the pose as believed, refined by the table, then by the robot


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", default="val")
    ap.add_argument("--scenes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()

    from fpte.data.generate import scene_seed
    from fpte.errors import FpteError
    from fpte.experiments.evaluate import EvalConfig, episode_camera
    from fpte.robot import RobotModel
    from fpte.scene.camera import DepthCamera, refinement
    from fpte.scene.objects import list_objects
    from fpte.scene.scene import build_scene

    cfg = EvalConfig(objects=a.objects, n_scenes=a.scenes, seed=a.seed)
    robot = RobotModel.lbr4_allegro()
    names = list_objects(a.objects)
    rows = []
    for i in range(a.scenes):
        name = names[i % len(names)]
        seed = int(np.random.default_rng(scene_seed(a.seed, i)).integers(2**31))
        scene = build_scene(cfg.environment.scene_config(names, name, seed), robot=robot)
        d, cam, noise = scene.new_data(), DepthCamera(scene), episode_camera(seed, "drawn")
        try:
            obs, secs = {}, {}
            for reg in REFINES:
                t0 = time.perf_counter()
                obs[reg] = cam.observe(
                    d,
                    n_points=1024,
                    rng=np.random.default_rng(seed),
                    noise=noise,
                    **refinement(reg),  # type: ignore[arg-type]
                )
                secs[reg] = time.perf_counter() - t0
        except FpteError as exc:
            print(f"{i:4d} {name}: {exc}")
            continue
        row: dict[str, object] = {"scene": i, "object": name}
        for reg, o in obs.items():
            T, Tt, p = o.T_world_camera, o.T_world_camera_true, o.points_camera
            e = ((p @ T[:3, :3].T + T[:3, 3]) - (p @ Tt[:3, :3].T + Tt[:3, 3])).mean(axis=0)
            row[reg] = {
                "error_mm": 1000 * float(np.linalg.norm(e)),
                "horizontal_mm": 1000 * float(np.linalg.norm(e[:2])),
                "vertical_mm": 1000 * float(e[2]),
                "observe_s": secs[reg],
            }
        fit, rfit = obs["table"].table_fit, obs["robot"].robot_fit
        assert fit is not None and rfit is not None
        row["fit"] = {"applied": fit.applied, "tilt_deg": fit.tilt_deg, "n_points": fit.n_points,
                      "residual_rms_mm": 1000 * fit.residual_rms_m, "reason": fit.reason}  # fmt: skip
        row["robot_fit"] = {"applied": rfit.applied, "n_points": rfit.n_points, "rms_mm": 1000 * rfit.rms_m,
                            "turn_deg": rfit.turn_deg, "reason": rfit.reason}  # fmt: skip
        rows.append(row)
        print(
            f"{i:4d} {name:16s} " + " -> ".join(f"{row[r]['error_mm']:5.1f}" for r in REFINES) + " mm"  # type: ignore[index]
            f" {rfit.reason}",
            flush=True,
        )

    def q(reg: str, key: str, f: float) -> float:
        return float(np.percentile([abs(r[reg][key]) for r in rows], f))  # type: ignore[index]

    keys = ("error_mm", "horizontal_mm", "vertical_mm")
    summary = {reg: {k: {"median": q(reg, k, 50), "p90": q(reg, k, 90)} for k in keys} for reg in REFINES}
    for reg in REFINES:
        times = [r[reg]["observe_s"] for r in rows]  # type: ignore[index]
        summary[reg]["observe_s_median"] = float(np.median(times))  # type: ignore[index]
    summary["fits_applied"] = sum(bool(r["fit"]["applied"]) for r in rows)  # type: ignore[index]
    summary["robot_fits_applied"] = sum(bool(r["robot_fit"]["applied"]) for r in rows)  # type: ignore[index]
    for reg in REFINES:
        s = summary[reg]
        print(
            f"{reg:9s} error median {s['error_mm']['median']:.1f} mm (p90 {s['error_mm']['p90']:.1f}), "  # type: ignore[index]
            f"horizontal {s['horizontal_mm']['median']:.1f} ({s['horizontal_mm']['p90']:.1f}), "  # type: ignore[index]
            f"|vertical| {s['vertical_mm']['median']:.1f} ({s['vertical_mm']['p90']:.1f}); "  # type: ignore[index]
            f"observe {1000 * s['observe_s_median']:.0f} ms"  # type: ignore[index]
        )
    print(
        f"the table fit applied in {summary['fits_applied']} of {len(rows)} scenes, the robot's in "
        f"{summary['robot_fits_applied']}"
    )
    if a.json is not None:
        from fpte.experiments.machine import with_machine

        doc = {"command": "python benchmarks/camera_registration.py " + " ".join(
            f"--{k.replace('_', '-')} {v}" for k, v in vars(a).items() if k != "json"),
            "summary": summary, "rows": rows}  # fmt: skip
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(with_machine(doc), indent=1) + "\n")


if __name__ == "__main__":
    main()

"""What the real-camera model does to an object's cloud, against the true visible surface.

Usage: python scripts/camera_cloud_error.py [--draws 10] [--json FILE]
For each object (placed at the table's centre with a box behind it), over ``--draws`` cameras
drawn as data generation draws them (`draw_randomization`, default ranges) and the nominal one
(`CameraNoise()`, no calibration error): the cloud's one-sided Chamfer distance to the perfect
camera's cloud (median, 95th percentile; before and after the calibration error), the share of
cloud points that are not the object's (leaked), with a mixed depth (flying), and the object
pixels lost (holes)."""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from fpte.scene.camera import DepthCamera
from fpte.scene.randomization import NO_NOISE, CameraNoise, RandomizationConfig, draw_randomization
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig

OBJECTS = ("mug_01", "domino_01", "coin_01", "pebble_01", "screwdriver_01", "jug_01")


def _stats(cam: DepthCamera, d: object, truth: cKDTree, noise: CameraNoise, seed: int) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    obs = cam.observe(d, n_points=None, rng=rng, noise=noise)  # type: ignore[arg-type]
    exact = replace(noise, calibration_translation=(0.0, 0.0, 0.0), calibration_rotation=(0.0, 0.0, 0.0))
    obs0 = cam.observe(d, n_points=None, rng=np.random.default_rng(seed), noise=exact)  # type: ignore[arg-type]
    d0, _ = truth.query(obs0.points_world)
    d1, _ = truth.query(obs.points_world)
    n = len(obs0.points_world)
    kept = int((obs0.mask & np.isin(obs0.geom_ids, cam.scene.object_geoms[0])).sum())  # type: ignore[operator]
    return {
        "chamfer_median_mm": 1e3 * float(np.median(d0)),
        "chamfer_p95_mm": 1e3 * float(np.percentile(d0, 95)),
        "chamfer_median_with_calibration_mm": 1e3 * float(np.median(d1)),
        "leaked": obs0.n_leaked / n,
        "flying": obs0.n_flying / n,
        "holes": 1.0 - kept / obs0.n_visible,
        "points": float(n),
    }


def measure(draws: int) -> dict[str, object]:
    out: dict[str, object] = {}
    for name in OBJECTS:
        objs = (ObjectPlacement(name, xy=(0.62, 0.0), yaw=0.3), ObjectPlacement("box_02", xy=(0.45, 0.0)))
        scene = build_scene(SceneConfig(objects=objs, seed=1))
        cam, d = DepthCamera(scene), scene.new_data()
        truth_obs = cam.observe(d, n_points=None, noise=NO_NOISE)
        truth = cKDTree(truth_obs.points_world)
        rows = [
            _stats(
                cam,
                d,
                truth,
                draw_randomization(RandomizationConfig(), np.random.default_rng([7, i])).camera,
                i,
            )
            for i in range(draws)
        ]
        drawn = {k: round(float(np.mean([r[k] for r in rows])), 4) for k in rows[0]}
        out[name] = {
            "visible_pixels": truth_obs.n_visible,
            "nominal": {k: round(v, 4) for k, v in _stats(cam, d, truth, CameraNoise(), 0).items()},
            f"drawn_mean_of_{draws}": drawn,
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=10)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    res = measure(args.draws)
    text = json.dumps(res, indent=1)
    if args.json is not None:
        args.json.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()

"""What the real-camera model does to an object's cloud, against the true visible surface.

Usage: python scripts/camera_cloud_error.py [--draws 10] [--json FILE]
       python scripts/camera_cloud_error.py --eval-scenes 100 [--objects test] [--json FILE]
For each object (placed at the table's centre with a box behind it), over ``--draws`` cameras
drawn as data generation draws them (`draw_randomization`, default ranges) and the nominal one
(`CameraNoise()`, no calibration error): the cloud's one-sided Chamfer distance to the perfect
camera's cloud (median, 95th percentile; before and after the calibration error), the share of
cloud points that are not the object's (leaked), with a mixed depth (flying), and the object
pixels lost (holes).

``--eval-scenes N``: the first N scenes of `fpte eval --objects OBJECTS` (seed 0, the default
table), each observed as the evaluation observes it (1024 points, the observation seed) with
the nominal camera and with the episode's drawn camera (`episode_camera`), with the robot's
cleanup with and without its Euclidean clustering: how many clouds are wider (largest distance
between two points) than the object's bounding-box diagonal + 2 cm, and the widest."""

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


def _eval_scene(i: int, names: list[str]) -> dict[str, float]:
    """One eval scene's cloud widths minus the object's bounding-box diagonal (m), per camera
    and cleanup."""
    from scipy.spatial.distance import pdist

    from fpte.data.generate import scene_seed
    from fpte.experiments.evaluate import Environment, episode_camera

    name = names[i % len(names)]
    seed = int(np.random.default_rng(scene_seed(0, i)).integers(2**31))
    scene = build_scene(Environment().scene_config(names, name, seed))
    cam, d = DepthCamera(scene), scene.new_data()
    diag = float(np.linalg.norm(scene.objects[0].extents()))
    out = {"object": name, "diagonal": diag}  # type: dict[str, object]
    for cam_name in ("nominal", "drawn"):
        noise = episode_camera(seed, cam_name)
        for clusters in (False, True):
            obs = cam.observe(
                d, n_points=1024, rng=np.random.default_rng(seed), noise=noise, clusters=clusters
            )
            width = float(pdist(np.unique(obs.points_world, axis=0)).max())
            key = f"{cam_name}_{'clusters' if clusters else 'outliers_only'}"
            out[key] = width - diag
            assert obs.mask is not None
            out[key + "_object_px"] = float((obs.mask & np.isin(obs.geom_ids, scene.object_geoms[0])).sum())
        out[f"{cam_name}_object_px_lost_to_clusters"] = 1.0 - float(out[key + "_object_px"]) / max(
            1.0,
            float(out[f"{cam_name}_outliers_only_object_px"]),  # type: ignore[arg-type]
        )
    return out  # type: ignore[return-value]


def measure_eval_scenes(n: int, objects: str) -> dict[str, object]:
    from fpte.experiments.evaluate import resolve_objects

    names, _ = resolve_objects(objects)
    rows = [_eval_scene(i, names) for i in range(n)]
    keys = [k for k in rows[0] if k not in ("object", "diagonal") and "object_px" not in k]
    summary: dict[str, object] = {}
    for cam_name in ("nominal", "drawn"):
        lost = np.array([float(r[f"{cam_name}_object_px_lost_to_clusters"]) for r in rows])  # type: ignore[arg-type]
        summary[f"{cam_name}_object_pixels_lost_to_clusters"] = {
            "mean": round(float(lost.mean()), 4),
            "max": round(float(lost.max()), 4),
            "scenes_over_5_percent": int((lost > 0.05).sum()),
        }
    for k in keys:
        excess = np.array([float(r[k]) for r in rows])  # type: ignore[arg-type]
        over = [
            f"{r['object']} (scene {i}, +{100 * float(r[k]):.0f} cm)"
            for i, r in enumerate(rows)
            if float(r[k]) > 0.02
        ]  # type: ignore[arg-type]
        summary[k] = {
            "scenes_over_extent_plus_2cm": int((excess > 0.02).sum()),
            "max_excess_cm": round(100 * float(excess.max()), 2),
            "p95_excess_cm": round(100 * float(np.percentile(excess, 95)), 2),
            "over": over,
        }
    return {"scenes": n, "objects": objects, "by_camera_and_cleanup": summary}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=10)
    ap.add_argument("--eval-scenes", type=int, default=0, metavar="N")
    ap.add_argument("--objects", default="test")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    res = measure_eval_scenes(args.eval_scenes, args.objects) if args.eval_scenes else measure(args.draws)
    text = json.dumps(res, indent=1)
    if args.json is not None:
        args.json.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()

"""A valid real-robot request without a simulator (a box's cloud on a table in front of the
arm), and the bad inputs of the gate's issue, for the gate and `fpte grasp` tests."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

TABLE_Z = 0.6
T_WORLD_BASE = np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, TABLE_Z], [0, 0, 0, 1]])
OBSTACLES = {
    "table": {"height": TABLE_Z, "center_xy": [0.65, 0.0], "size_xy": [0.8, 1.0], "thickness": 0.04},
    "boxes": [{"center": [0.9, 0.3, 0.8], "size": [0.1, 0.2, 0.3]}],
    "T_world_base": T_WORLD_BASE.tolist(),
}


def box_cloud(n: int = 300, seed: int = 0) -> np.ndarray:
    """Points on the camera-facing faces (+x, top) of a 6 x 6 x 8 cm box standing on the table
    at (0.62, 0), 1 mm of noise: what a depth camera at +x sees."""
    rng = np.random.default_rng(seed)
    half = np.array([0.03, 0.03, 0.04])
    centre = np.array([0.62, 0.0, TABLE_Z + half[2]])
    u = rng.uniform(-1, 1, (n, 3)) * half
    top = rng.random(n) < 0.4
    u[top, 2] = half[2]
    u[~top, 0] = half[0]
    return centre + u + rng.normal(0, 0.001, (n, 3))


def bad_clouds(cloud: np.ndarray) -> dict[str, tuple[np.ndarray, str]]:
    """The issue's impossible clouds -> (cloud, the gate check that must refuse it)."""
    c = cloud.mean(axis=0)
    line = c + np.linspace(0, 0.1, 1000)[:, None] * np.array([1.0, 0.0, 0.0])
    return {
        "millimetres": (cloud * 1000.0, "cloud-extent"),
        "ten_metres_away": (cloud + np.array([10.0, 0, 0]), "cloud-reach"),
        "int64_centimetres": (np.round(cloud * 100).astype(np.int64), "cloud-dtype"),
        "bool": (cloud > 0.3, "cloud-dtype"),
        "identical_points": (np.repeat(c[None], 1000, axis=0), "cloud-points"),
        "collinear_points": (line, "cloud-shape"),
        "half_a_metre_below_the_table": (cloud - np.array([0, 0, 0.5]), "cloud-table"),
    }


def write_request(
    d: Path, cloud: np.ndarray, obstacles: dict | None = None, q: np.ndarray | None = None
) -> dict:
    """cloud.npy, obstacles.json, joints.json in ``d``; their paths by flag name."""
    from fpte.robot import RobotModel

    d.mkdir(parents=True, exist_ok=True)
    np.save(d / "cloud.npy", cloud)
    (d / "obstacles.json").write_text(json.dumps(OBSTACLES if obstacles is None else obstacles))
    q = RobotModel.lbr4_allegro().q_home if q is None else q
    (d / "joints.json").write_text(json.dumps({"q": np.asarray(q).tolist()}))
    return {
        "cloud": str(d / "cloud.npy"),
        "obstacles": str(d / "obstacles.json"),
        "joints": str(d / "joints.json"),
    }


def grasp_argv(paths: dict, out: str, **over: str) -> list[str]:
    a = {**paths, "out": out, "generator": "heuristic", "k": "4", **over}
    argv = ["grasp"]
    for k, v in a.items():
        for one in v if isinstance(v, list) else [v]:
            argv += [f"--{k}", one]
    return argv

"""Synthetic decisions for the viewer tests: valid shapes and frames, arbitrary numbers."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fpte.grasp import Grasps
from fpte.grasp.frames import make_transform, quat_wxyz_to_matrix
from fpte.pipeline import Decision, Observation
from fpte.pipeline.decision_file import save_decision_file
from fpte.robot import RobotModel

SCENE = {
    "table": {"center": [0.65, 0.0, 0.58], "half_size": [0.4, 0.5, 0.02]},
    "obstacles": [{"name": "wall", "center": [0.65, 0.35, 0.75], "half_size": [0.2, 0.02, 0.15], "yaw": 0.2}],
    "object_name": "box_synthetic",
    "object_mesh": {
        "vertices": np.array([[x, y, z] for x in (0.58, 0.66) for y in (-0.03, 0.03) for z in (0.6, 0.7)]),
        "faces": np.array(
            [
                [0, 1, 3],
                [0, 3, 2],
                [4, 6, 7],
                [4, 7, 5],
                [0, 4, 5],
                [0, 5, 1],
                [2, 3, 7],
                [2, 7, 6],
                [0, 2, 6],
                [0, 6, 4],
                [1, 5, 7],
                [1, 7, 3],
            ]
        ),
    },
}


def _grasps(rng: np.random.Generator, k: int, robot: RobotModel, jitter: float = 0.0) -> Grasps:
    Ts = []
    for _ in range(k):
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        Ts.append(make_transform(rng.normal(0.0, 0.08, 3) + jitter, quat_wxyz_to_matrix(q)))
    th = np.tile(robot.theta_open, (k, 1))
    return Grasps.create(np.stack(Ts), th, th + 0.3)


def synthetic_decisions(robot: RobotModel, k: int, seed: int = 0) -> tuple[dict[str, Decision], Observation]:
    rng = np.random.default_rng(seed)
    T_wo = make_transform([0.62, 0.0, 0.65], np.eye(3))
    cloud = rng.uniform(-0.03, 0.03, (200, 3))
    obs = Observation(cloud + T_wo[:3, 3], T_wo, cloud, np.zeros(64, np.float32), 0.6)
    props = _grasps(rng, k, robot)
    terminal = _grasps(np.random.default_rng(seed), k, robot, jitter=0.01)
    traj = np.linspace(robot.q_home, robot.q_home + 0.2 * (np.arange(robot.n_joints) < 7), 20)
    reached = rng.random(k) < 0.6
    free = rng.random(k) < 0.8
    free[0] = True
    base = dict(dt=0.05, abstained=False, proposals=props, plan_calls=1, timings={"total_s": 1.0})
    fpte = Decision(
        strategy="fpte",
        index=0,
        trajectory=traj,
        theta_grasp=props.thetas_grasp[0],
        score=0.9,
        reason="",
        evaluated=terminal,
        scores=rng.random(k),
        planned=np.ones(k, bool),
        reached=reached,
        collision_free=free,
        **base,  # type: ignore[arg-type]
    )
    trad_planned = np.zeros(k, bool)
    trad_planned[:3] = True
    trad = Decision(
        strategy="traditional",
        index=None,
        trajectory=None,
        theta_grasp=None,
        score=float("nan"),
        reason="none of the 3 best-ranked targets was reached collision-free",
        evaluated=props,
        scores=rng.random(k),
        planned=trad_planned,
        reached=np.zeros(k, bool),
        collision_free=trad_planned,
        **{**base, "plan_calls": 3},  # type: ignore[arg-type]
    )
    return {"fpte": fpte, "traditional": trad}, obs


def write_synthetic(path: Path, robot: RobotModel, k: int) -> Path:
    decisions, obs = synthetic_decisions(robot, k)
    return save_decision_file(
        path,
        decisions,
        obs,
        SCENE,
        T_world_base=np.eye(4) @ make_transform([0, 0, 0.6], np.eye(3)),
        q_start=robot.q_home,
        outcomes={"fpte": True, "traditional": None},
        meta={"synthetic": True},
    )

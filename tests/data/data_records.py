"""Synthetic scene / attempt records for the data tests and benchmarks (deterministic, random)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fpte.bps import BpsConfig
from fpte.data import AttemptRecord, DatasetMeta, SceneRecord, ShardWriter
from fpte.grasp.frames import make_transform, quat_wxyz_to_matrix
from fpte.scene.randomization import CAMERA_NOISE_SIZE

META = DatasetMeta(
    robot_name="lbr4_allegro",
    bps=BpsConfig(n_points=64, radius=0.15, seed=0),
    n_cloud_points=32,
    n_hand_joints=16,
    n_joints=23,
)
OBJECTS = ("box", "cylinder", "mug")
PLANNERS = ("fabrics", "teleport")


def _transform(rng: np.random.Generator) -> np.ndarray:
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    return make_transform(rng.uniform(-0.5, 0.5, 3), quat_wxyz_to_matrix(q))


def make_scene(
    scene_id: int, n_attempts: int, meta: DatasetMeta = META, *, p_label: float = 0.4
) -> tuple[SceneRecord, list[AttemptRecord]]:
    """A deterministic random scene with ``n_attempts`` attempts (object by ``scene_id % 3``)."""
    rng = np.random.default_rng(1000 + scene_id)
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    h = meta.n_hand_joints
    scene = SceneRecord(
        scene_id=scene_id,
        seed=7 * scene_id + 1,
        object_name=OBJECTS[scene_id % len(OBJECTS)],
        object_scale=float(rng.uniform(0.8, 1.2)),
        T_world_object=_transform(rng),
        object_pose_world=np.concatenate([rng.uniform(-0.5, 0.5, 3), q]),
        T_world_camera=_transform(rng),
        cloud=rng.uniform(-0.1, 0.1, (meta.n_cloud_points, 3)),
        bps=rng.uniform(0.0, 0.2, meta.bps.n_points),
        object_mass=float(rng.uniform(0.03, 0.5)),
        object_friction=float(rng.uniform(0.4, 1.0)),
        table_friction=float(rng.uniform(0.3, 0.8)),
        depth_noise_std=float(rng.uniform(0.0, 0.003)),
        point_dropout=float(rng.uniform(0.0, 0.15)),
        camera_noise=rng.uniform(0.0, 0.01, CAMERA_NOISE_SIZE),
        placement_redraws=int(rng.integers(0, 3)),
        n_distinct_proposals=n_attempts,
    )
    attempts = [
        AttemptRecord(
            scene_id=scene_id,
            attempt_index=i,
            seed=100 * scene_id + i,
            target_T_object_hand=_transform(rng),
            target_theta_pre=rng.uniform(-0.5, 1.5, h),
            target_theta_grasp=rng.uniform(-0.5, 1.5, h),
            result_T_object_hand=_transform(rng),
            result_theta_pre=rng.uniform(-0.5, 1.5, h),
            planner=PLANNERS[i % 2],
            position_error=float(rng.uniform(0, 0.05)) if i != 1 else float("inf"),
            rotation_error_deg=rng.uniform(0, 10, 3),
            reached=bool(rng.random() < 0.8),
            collision_free=bool(rng.random() < 0.9),
            unintended_contact=bool(rng.random() < 0.1),
            hand_table_contact=bool(rng.random() < 0.1),
            robot_obstacle_contact=bool(rng.random() < 0.1),
            max_penetration=float(rng.uniform(0, 0.002)),
            object_rise=float(rng.uniform(-0.01, 0.2)),
            diverged=bool(rng.random() < 0.02),
            finger_contacts=int(rng.integers(0, 16)),
            palm_only_contact=bool(rng.random() < 0.1),
            object_table_contact_end=bool(rng.random() < 0.3),
            end_penetration=float(rng.uniform(0, 0.005)),
            slip=float(rng.uniform(0, 0.05)) if i != 2 else float("inf"),
            held_before_disturbance=bool(rng.random() < 0.5),
            label=bool(rng.random() < p_label),
            proposal_source=int(i % 2),
            target_score=float(rng.uniform(0, 1)) if i % 3 else -1.0,
            result_score=float(rng.uniform(0, 1)) if i % 3 else -1.0,
        )
        for i in range(n_attempts)
    ]
    return scene, attempts


def write_dataset(root: Path, n_scenes: int, n_attempts: int, *, p_label: float = 0.4) -> Path:
    """A one-shard synthetic dataset of scenes 0..n_scenes-1 under ``root``."""
    with ShardWriter(root, 0, META) as w:
        for s in range(n_scenes):
            w.append_scene(*make_scene(s, n_attempts, p_label=p_label))
    return root

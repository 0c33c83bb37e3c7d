"""Seeded planning problems: a table scene, its planning world, and K palm targets around the
object. Used by the planner tests and `fpte bench planners`, so both measure the same thing."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpte.planning.planner import PlanTargets
from fpte.planning.world_model import WorldModel
from fpte.scene.camera import DepthCamera
from fpte.scene.objects import list_objects
from fpte.scene.scene import Scene, build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig


def palm_targets_around(
    center_world: np.ndarray,
    K: int,
    rng: np.random.Generator,
    distance: tuple[float, float] = (0.08, 0.15),
    min_elevation_deg: float = 25.0,
    facing_robot_limit_deg: float = 120.0,
    roll_spread_deg: float = 45.0,
    robot_base_xy: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """K palm poses [K, 4, 4] on a shell around ``center_world``, palm normal (x) pointing at it.

    Directions come from the upper hemisphere (elevation >= ``min_elevation_deg``) on the side
    that faces the robot (azimuth within ``facing_robot_limit_deg`` of the direction to the
    robot base). The fingers (z) point away from the robot, as level as the approach allows,
    rolled by up to ``roll_spread_deg`` about the approach axis, so the wrist comes from the
    robot's side instead of from under the table.
    """
    c = np.asarray(center_world, dtype=float)
    to_robot = np.array([robot_base_xy[0] - c[0], robot_base_xy[1] - c[1]])
    az0 = np.arctan2(to_robot[1], to_robot[0])
    el = np.deg2rad(rng.uniform(min_elevation_deg, 89.0, K))
    az = az0 + np.deg2rad(rng.uniform(-facing_robot_limit_deg, facing_robot_limit_deg, K))
    d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    r = rng.uniform(*distance, K)
    x = -d  # palm normal toward the object
    away = np.array([-np.cos(az0), -np.sin(az0), 0.0])  # horizontal, away from the robot
    z = away[None, :] - (x @ away)[:, None] * x
    bad = np.linalg.norm(z, axis=1) < 1e-3  # approach along `away`: any level direction
    z[bad] = np.cross(x[bad], [0.0, 0.0, 1.0])
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    y = np.cross(z, x)
    roll = np.deg2rad(rng.uniform(-roll_spread_deg, roll_spread_deg, K))[:, None]
    y, z = np.cos(roll) * y - np.sin(roll) * z, np.sin(roll) * y + np.cos(roll) * z
    T = np.tile(np.eye(4), (K, 1, 1))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = x, y, z
    T[:, :3, 3] = c + d * r[:, None]
    return T


@dataclass(frozen=True, eq=False)
class PlanningProblem:
    scene: Scene
    world: WorldModel
    q_start: np.ndarray
    targets: PlanTargets
    object_center: np.ndarray


def make_problem(seed: int, K: int, objects: str = "train", use_cloud: bool = True) -> PlanningProblem:
    """Scene ``seed``: a random object of the set at a random pose, the planning world (table,
    obstacles, and the object as spheres on its observed cloud) and K targets around it."""
    rng = np.random.default_rng(seed)
    names = list_objects(objects, 3)  # library v3's sets: the benchmark problems stay the same
    name = names[int(rng.integers(len(names)))]
    scene = build_scene(SceneConfig(objects=(ObjectPlacement(name),), seed=seed))
    d = scene.new_data()
    center = d.xpos[scene.object_body_ids[0]].copy()
    world = WorldModel.from_scene(scene, include_objects=not use_cloud)
    if use_cloud:
        obs = DepthCamera(scene).observe(d, rng=rng)
        world = world.with_object_cloud(obs.points_world)
    Ts = palm_targets_around(center, K, rng)
    th = np.tile(scene.robot.theta_open, (K, 1))
    targets = PlanTargets.create(Ts, th, scene.robot.n_hand)
    return PlanningProblem(scene, world, scene.robot.q_home.copy(), targets, center)

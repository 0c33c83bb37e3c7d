"""The room over a grasp: how far the robot can rise before it meets an obstacle above it.

A shelf's top board stands over the hand that grasps inside it, so the script's straight lift
(`ExecutionConfig.lift_height`, 15 cm) would drive the wrist into the board. `overhead_room`
measures, for robot configurations, the vertical gap between the robot's collision spheres and
the lowest obstacle above any of them (the obstacles' MuJoCo bounding boxes, world frame); the
execution script shortens its lift to that room and then withdraws the object through the
open side (`fpte.sim.execution`). Where no obstacle is above the robot the room is infinite
and the script is unchanged.
"""

from __future__ import annotations

import mujoco
import numpy as np

from fpte.errors import ShapeError
from fpte.robot.kinematics import BatchKinematics
from fpte.scene.scene import Scene


def _world_boxes(
    model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World axis-aligned bounds (lo [G, 3], hi [G, 3]) of ``geoms`` at ``data``'s kinematics."""
    aabb = model.geom_aabb[geoms]  # [G, 6]: centre and half sizes in the geom frame
    R = data.geom_xmat[geoms].reshape(-1, 3, 3)
    centre = data.geom_xpos[geoms] + np.einsum("gij,gj->gi", R, aabb[:, :3])
    half = np.einsum("gij,gj->gi", np.abs(R), aabb[:, 3:])
    return centre - half, centre + half


def overhead_room(scene: Scene, q_robot: np.ndarray, kin: BatchKinematics | None = None) -> np.ndarray:
    """[K] metres the robot at each configuration q_robot [K, J] can rise straight up before
    one of its collision spheres (`RobotModel.collision_spheres`, the planner's model) meets
    the bounds of an obstacle above it (one whose x-y bounds the sphere overlaps and whose
    bottom is above the sphere's centre); 0 where they already overlap; inf where no obstacle
    is above the robot (a scene without obstacles). ``kin``: the scene's `BatchKinematics`."""
    q = np.asarray(q_robot, dtype=float)
    if q.ndim != 2 or q.shape[1] != scene.robot.n_joints:
        raise ShapeError(f"q_robot must be [K, J={scene.robot.n_joints}], got {q.shape}")
    room = np.full(len(q), np.inf)
    if len(scene.obstacle_geoms) == 0 or len(q) == 0:
        return room
    m = scene.model
    d = mujoco.MjData(m)
    d.qpos[:] = scene.qpos_init
    mujoco.mj_kinematics(m, d)
    o_lo, o_hi = _world_boxes(m, d, np.asarray(scene.obstacle_geoms))  # [O, 3]
    kin = kin or BatchKinematics(scene.robot, scene.T_world_base)
    c = kin.forward(q).spheres_world  # [K, S, 3]
    r = np.asarray(scene.robot.collision_spheres.radii)[None, :, None]  # [1, S, 1]
    x, y, z = c[..., 0:1], c[..., 1:2], c[..., 2:3]  # [K, S, 1] against [O]
    over = (
        (x + r > o_lo[:, 0])
        & (x - r < o_hi[:, 0])
        & (y + r > o_lo[:, 1])
        & (y - r < o_hi[:, 1])
        & (o_lo[:, 2] > z)
    )  # [K, S, O]
    gap = np.where(over, o_lo[:, 2] - (z + r), np.inf)
    room = gap.reshape(len(q), -1).min(axis=1)
    return np.maximum(room, 0.0)

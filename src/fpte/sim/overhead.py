"""The room over a grasp: how far the script's lift can raise the palm before the robot, or the
object it holds, meets an obstacle above (a shelf's top board).

The execution script lifts the palm straight up by `ExecutionConfig.lift_height` (15 cm) with
damped least squares on the arm (`lift_joint_step`). Under a shelf's top board that drives the
wrist, the forearm or the object into the board. `lift_room` replays the same lift
kinematically, tick by tick, before any physics: the robot's collision spheres (the planner's
model, `RobotModel.collision_spheres`) against the obstacles' bounding boxes, and the object's
bounding box carried up with the palm, and returns the height at which the first of them would
come within ``clearance`` of an obstacle. The script then lifts that far (`fpte.sim.execution`),
and so does the command `fpte grasp` writes for a real robot (from its obstacle boxes and the
object's cloud). Where nothing is overhead the room is the whole lift and the script is unchanged.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from fpte.errors import ShapeError
from fpte.robot.kinematics import BatchKinematics
from fpte.robot.robot_model import RobotModel
from fpte.scene.scene import Scene


def lift_joint_step(jac: np.ndarray, step: np.ndarray, damping: float) -> np.ndarray:
    """Damped least squares: the arm joint step [n, A] that moves the palm by step [n, 6]
    (translation, rotation) through its arm Jacobian jac [n, 6, A]."""
    JJt = jac @ np.swapaxes(jac, 1, 2) + damping**2 * np.eye(6)
    y = np.linalg.solve(JJt, step[..., None])[..., 0]
    return np.einsum("kij,kj->ki", np.swapaxes(jac, 1, 2), y)


def world_boxes(scene: Scene, geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World axis-aligned bounds (lo [G, 3], hi [G, 3]) of ``geoms`` in the scene's settled
    initial state (MuJoCo's geom bounding boxes)."""
    m = scene.model
    d = mujoco.MjData(m)
    d.qpos[:] = scene.qpos_init
    mujoco.mj_kinematics(m, d)
    geoms = np.asarray(geoms, dtype=int)
    aabb = m.geom_aabb[geoms]  # [G, 6]: centre and half sizes in the geom frame
    R = d.geom_xmat[geoms].reshape(-1, 3, 3)
    centre = d.geom_xpos[geoms] + np.einsum("gij,gj->gi", R, aabb[:, :3])
    half = np.einsum("gij,gj->gi", np.abs(R), aabb[:, 3:])
    return centre - half, centre + half


def _sphere_box_clearance(c: np.ndarray, r: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """[K, O] the least distance of spheres c [K, S, 3] (radii r [S]) to each box [O, 3];
    negative inside (a lower bound of the depth)."""
    gap = np.maximum(lo[None, None] - c[:, :, None], c[:, :, None] - hi[None, None])  # [K, S, O, 3]
    out = np.linalg.norm(np.maximum(gap, 0.0), axis=-1)
    inside = np.minimum(gap.max(axis=-1), 0.0)
    return (out + inside - r[None, :, None]).min(axis=1)


def _box_box_clearance(lo: np.ndarray, hi: np.ndarray, o_lo: np.ndarray, o_hi: np.ndarray) -> np.ndarray:
    """[O] the least distance of the box (lo, hi) [3] to each box [O, 3] (0 where they overlap)."""
    gap = np.maximum(o_lo - hi, lo - o_hi)  # [O, 3]
    return np.linalg.norm(np.maximum(gap, 0.0), axis=-1)


def lift_room(
    robot: RobotModel,
    q_robot: np.ndarray,
    obstacles: tuple[np.ndarray, np.ndarray],
    object_bounds: tuple[np.ndarray, np.ndarray] | None,
    lift_height: float,
    n_ticks: int,
    damping: float,
    clearance: float,
    palm_jacobian: Callable[[np.ndarray], np.ndarray],
    kin: BatchKinematics,
) -> np.ndarray:
    """[K] how far (m, at most ``lift_height``) the script's straight lift in ``n_ticks`` equal
    steps raises the palm of the robot at q_robot [K, J] (the grasp, hand closed) before one of
    its collision spheres, or the held object's bounds (lo [3], hi [3], carried with the palm),
    comes within ``clearance`` of an obstacle box (lo [O, 3], hi [O, 3], world axis-aligned
    bounds), closer than the grasp itself is to that box; ``inf`` without obstacles; 0
    where the first step already comes closer. ``palm_jacobian``: q [n, J] -> [n, 6, J] and
    ``kin`` the robot's kinematics, both in the world frame of the boxes."""
    q = np.array(q_robot, dtype=float)
    if q.ndim != 2 or q.shape[1] != robot.n_joints:
        raise ShapeError(f"q_robot must be [K, J={robot.n_joints}], got {q.shape}")
    o_lo, o_hi = (np.asarray(b, dtype=float).reshape(-1, 3) for b in obstacles)
    K = len(q)
    if len(o_lo) == 0 or K == 0:
        return np.full(K, np.inf)
    r = np.asarray(robot.collision_spheres.radii, dtype=float)
    A = robot.n_arm
    lo, hi = robot.joint_limits
    n = max(int(n_ticks), 1)
    step = np.zeros((K, 6))
    step[:, 2] = lift_height / n
    room = np.full(K, lift_height)
    open_ = np.ones(K, bool)  # still rising clear of everything
    clear0 = np.zeros((K, len(o_lo)))
    for t in range(n + 1):
        rise = lift_height * t / n
        clear = _sphere_box_clearance(kin.forward(q).spheres_world, r, o_lo, o_hi)
        if object_bounds is not None:  # the object, carried up with the palm
            up = np.array([0.0, 0.0, rise])
            clear = np.minimum(
                clear, _box_box_clearance(object_bounds[0] + up, object_bounds[1] + up, o_lo, o_hi)
            )
        if t == 0:  # an obstacle already this close beside the grasp (a side wall, the table)
            clear0 = clear  # shortens the lift only by coming closer still
        blocked = open_ & ((clear < clearance) & (clear < clear0 - 1e-6)).any(axis=1)
        room[blocked] = max(rise - lift_height / n, 0.0)
        open_ &= ~blocked
        if not open_.any() or t == n:
            break
        dq = lift_joint_step(palm_jacobian(q)[:, :, :A], step, damping)
        q[:, :A] = np.clip(q[:, :A] + dq, lo[:A], hi[:A])
    return room


def boxes_bounds(
    centers: np.ndarray, half_sizes: np.ndarray, rotations: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """World axis-aligned bounds (lo [O, 3], hi [O, 3]) of boxes given by centres [O, 3], half
    sizes [O, 3] and rotations [O, 3, 3] (None: axis-aligned)."""
    c = np.asarray(centers, dtype=float).reshape(-1, 3)
    h = np.asarray(half_sizes, dtype=float).reshape(-1, 3)
    if rotations is not None:
        h = np.einsum("oij,oj->oi", np.abs(np.asarray(rotations, dtype=float).reshape(-1, 3, 3)), h)
    return c - h, c + h

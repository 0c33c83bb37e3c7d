"""The robot's start posture for an environment.

``q_home`` holds the open hand, fingers down, about 0.2 m above a 0.6 m table. A higher table, or
a shelf in front of the hand, puts the fingers into the table or the boards. `choose_start`
keeps ``q_home`` where it clears the environment and otherwise moves the same hand pose (the
palm's orientation at ``q_home``) up and back until it does: the smallest lift first, then the
smallest forward lean of the fingers (a high hand pointing straight down folds the wrist onto
the forearm), then the smallest step back. Each candidate is solved by inverse kinematics of
the arm on the compiled scene model (damped least squares on MuJoCo's site Jacobian, within
the joint limits) and judged by MuJoCo's exact geom distances (the robot's geoms against the
table and the obstacles) and the planner's self-collision spheres.

"Clears" means: ``headroom`` (m) between the robot and the table top, room for the objects
standing under the hand, ``clearance`` (m) between the robot and every obstacle, and the
robot's collision spheres apart by `SELF_CLEARANCE` (the planner's self-collision check).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from fpte.robot import BatchKinematics
from fpte.robot.robot_model import RobotModel

if TYPE_CHECKING:
    from fpte.scene.scene import Scene

HEADROOM = 0.15  # m from the robot to the table top
CLEARANCE = 0.04  # m from the robot to every obstacle
SELF_CLEARANCE = 0.002  # m between the robot's collision spheres (the planner's self check)
LIFTS = tuple(np.round(np.arange(0.0, 0.51, 0.025), 3))  # m, palm raised above its q_home height
BACKS = (0.0, 0.05, 0.10, 0.15, 0.20)  # m, palm moved towards the robot (-x)
TILTS_DEG = (0.0, 20.0, 40.0)  # the fingers tilted forward (+x) from pointing down, when lifted


@dataclass(frozen=True)
class StartChoice:
    """The chosen posture [J] and what it clears: the smallest distances (m) from the robot's
    geoms to the table and to the obstacles (inf without obstacles), and the palm's offset
    (m, world x and z) from its position at q_home."""

    q: np.ndarray
    table_distance: float
    obstacle_distance: float
    back: float
    lift: float
    cleared: bool = True  # False: no candidate clears the environment, and this is q_home
    tilt_deg: float = 0.0  # the fingers leaning forward from q_home's direction


@dataclass(frozen=True, eq=False)
class _SceneGeoms:
    model: mujoco.MjModel
    robot: RobotModel
    qadr: np.ndarray  # [J] qpos address of each robot joint
    dofadr: np.ndarray  # [J] dof address of each robot joint
    robot_geoms: np.ndarray
    table_geoms: np.ndarray
    obstacle_geoms: np.ndarray


def _distances(g: _SceneGeoms, d: mujoco.MjData, q: np.ndarray, reach: float) -> tuple[float, float]:
    d.qpos[g.qadr] = q
    mujoco.mj_kinematics(g.model, d)

    def nearest(others: np.ndarray) -> float:
        best = float("inf")
        for a in g.robot_geoms:
            for b in others:
                best = min(best, float(mujoco.mj_geomDistance(g.model, d, int(a), int(b), reach, None)))
        return best

    return nearest(g.table_geoms), nearest(g.obstacle_geoms)


def self_clearance(robot: RobotModel, q: np.ndarray, kin: BatchKinematics | None = None) -> float:
    """The smallest gap (m) between the robot's collision spheres over the pairs the planner
    checks (`allowed_self_pairs`) at ``q`` [J]; negative: they overlap. ``kin``: the robot's
    `BatchKinematics`, when the caller has one."""
    from fpte.robot.self_collision import allowed_self_pairs

    kin = kin if kin is not None else BatchKinematics(robot)
    x = kin.forward(np.asarray(q, dtype=float)[None]).spheres_world[0]
    pairs = allowed_self_pairs(robot)
    r = robot.collision_spheres.radii
    gap = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1) - r[pairs[:, 0]] - r[pairs[:, 1]]
    return float(gap.min()) if len(gap) else float("inf")


def _tilted(R: np.ndarray, deg: float) -> np.ndarray:
    """R rotated about the world y axis so that a downward axis leans ``deg`` towards +x."""
    a = -np.deg2rad(deg)
    Ry = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
    return Ry @ R


def _palm_pose(g: _SceneGeoms, d: mujoco.MjData, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d.qpos[g.qadr] = q
    mujoco.mj_kinematics(g.model, d)
    s = g.model.site(g.robot.palm_site).id
    return d.site_xpos[s].copy(), d.site_xmat[s].reshape(3, 3).copy()


def _solve_arm(
    g: _SceneGeoms, d: mujoco.MjData, q_seed: np.ndarray, p_target: np.ndarray, R_target: np.ndarray
) -> np.ndarray | None:
    """The arm joints putting the palm site at (p_target, R_target), the hand as in q_seed, by
    damped least squares on MuJoCo's site Jacobian within the joint limits; None when it ends
    more than 2 mm or 0.03 rad away."""
    n_arm = g.robot.n_arm
    lo, hi = (b[:n_arm] for b in g.robot.joint_limits)
    s = g.model.site(g.robot.palm_site).id
    cols = g.dofadr[:n_arm]
    jp, jr = np.zeros((3, g.model.nv)), np.zeros((3, g.model.nv))
    q = q_seed.copy()
    for _ in range(200):
        d.qpos[g.qadr] = q
        mujoco.mj_kinematics(g.model, d)
        mujoco.mj_comPos(g.model, d)
        R = d.site_xmat[s].reshape(3, 3)
        e_pos = p_target - d.site_xpos[s]
        e_rot = 0.5 * np.cross(R, R_target, axis=0).sum(axis=1)  # world frame, small angles
        if np.linalg.norm(e_pos) < 2e-4 and np.linalg.norm(e_rot) < 2e-3:
            break
        mujoco.mj_jacSite(g.model, d, jp, jr, s)
        J = np.vstack([jp[:, cols], jr[:, cols]])
        e = np.concatenate([e_pos, e_rot])
        dq = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), e)
        q[:n_arm] = np.clip(q[:n_arm] + np.clip(dq, -0.2, 0.2), lo, hi)
    p, R = _palm_pose(g, d, q)
    e_rot = 0.5 * np.cross(R, R_target, axis=0).sum(axis=1)
    if np.linalg.norm(p - p_target) > 2e-3 or np.linalg.norm(e_rot) > 0.03:
        return None
    return q


def solve_palm_pose(
    scene: Scene, q_seed: np.ndarray, p_world_palm: np.ndarray, R_world_palm: np.ndarray
) -> np.ndarray | None:
    """The robot joints [J] putting the palm site of ``scene`` at (p_world_palm [3],
    R_world_palm [3, 3]), the hand joints as in ``q_seed``; None when out of reach."""
    g = _SceneGeoms(
        scene.model,
        scene.robot,
        scene.robot_qadr,
        scene.robot_dofadr,
        scene.robot_geoms,
        scene.table_geoms,
        scene.obstacle_geoms,
    )
    return _solve_arm(g, mujoco.MjData(scene.model), np.asarray(q_seed, float), p_world_palm, R_world_palm)


def choose_start(
    model: mujoco.MjModel,
    robot: RobotModel,
    qadr: np.ndarray,
    dofadr: np.ndarray,
    robot_geoms: np.ndarray,
    table_geoms: np.ndarray,
    obstacle_geoms: np.ndarray,
    headroom: float = HEADROOM,
    clearance: float = CLEARANCE,
) -> StartChoice:
    """The start posture of a compiled scene (see the module doc); q_home, with ``cleared``
    False, when no candidate clears the environment (the planner then refuses a start that
    touches it, with a `StartStateError`)."""
    g = _SceneGeoms(
        model, robot, np.asarray(qadr), np.asarray(dofadr), robot_geoms, table_geoms, obstacle_geoms
    )
    d = mujoco.MjData(model)
    reach = max(headroom, clearance) + 0.05
    q_home = np.asarray(robot.q_home, dtype=float)
    p_home, R_home = _palm_pose(g, d, q_home)
    kin = BatchKinematics(robot)
    dt0, _ = _distances(g, d, q_home, reach)
    # the hand is the robot's lowest part over the table and rises rigidly with the palm: no
    # lift below the headroom q_home lacks can clear the table
    need = max(0.0, headroom - dt0)
    seed = q_home
    for lift in (x for x in LIFTS if x >= need - 1e-9 or x == 0.0):
        for tilt in TILTS_DEG if lift > 0 else (0.0,):
            R = _tilted(R_home, tilt)
            for back in BACKS:
                if lift == 0.0 and back == 0.0:
                    q: np.ndarray | None = q_home
                else:
                    q = _solve_arm(g, d, seed, p_home + np.array([-back, 0.0, lift]), R)
                if q is None:
                    continue
                if back == 0.0 and tilt == 0.0:
                    seed = q  # the next lift starts from this one's solution
                dt, do = _distances(g, d, q, reach)
                if dt >= headroom and do >= clearance and self_clearance(robot, q, kin) >= SELF_CLEARANCE:
                    return StartChoice(q, dt, do, float(back), float(lift), tilt_deg=float(tilt))
    dt, do = _distances(g, d, q_home, reach)
    return StartChoice(q_home, dt, do, 0.0, 0.0, cleared=False)

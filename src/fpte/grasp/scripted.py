"""A scripted top-down pinch grasp: palm above the object, fingers on the far side, thumb on
the near side. Used by the demo and by the physics tests of grasp execution."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpte.errors import PlanningError
from fpte.grasp.config import ALLEGRO_PRE_GRASP
from fpte.robot.ik import IkConfig, solve_palm_ik
from fpte.robot.kinematics import BatchKinematics

# Allegro joint values (index, middle, ring: j0..j3; thumb: j0..j3)
THETA_PRE_TOPDOWN = np.array(ALLEGRO_PRE_GRASP)
THETA_GRASP_TOPDOWN = np.array([0.0, 1.3, 0.7, 0.5] * 3 + [1.396, 0.3, 0.3, 0.6])
# grasp centre in the palm frame for those joint values: depth below the palm, along fingers
_GRASP_CENTER_PALM = np.array([0.10, 0.0, 0.05])


@dataclass(frozen=True)
class ScriptedGrasp:
    trajectory: np.ndarray  # [T, J] joint waypoints from the start configuration
    traj_dt: float
    theta_grasp: np.ndarray  # [H]
    T_world_palm: np.ndarray  # [4, 4] the pre-grasp palm pose


def top_down_palm_pose(center_world: np.ndarray, yaw: float = 0.0, lift: float = 0.0) -> np.ndarray:
    """Palm pose whose pinch centre is at ``center_world``; fingers point along world
    (cos yaw, sin yaw, 0), palm normal down. ``lift`` raises the palm by that much."""
    fx = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    x_h = np.array([0.0, 0.0, -1.0])
    z_h = fx
    y_h = np.cross(z_h, x_h)
    R = np.stack([x_h, y_h, z_h], axis=1)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(center_world, dtype=float) - R @ _GRASP_CENTER_PALM + [0, 0, lift]
    return T


def scripted_top_down(
    kin: BatchKinematics,
    q_start: np.ndarray,
    center_world: np.ndarray,
    yaw: float = 0.0,
    hover: float = 0.12,
    height_offset: float = 0.0,
    segment_time: float = 1.0,
    waypoints_per_segment: int = 20,
) -> ScriptedGrasp:
    """start -> hover above the object -> pre-grasp, in joint space (no collision checking).

    ``height_offset`` shifts the pre-grasp up (e.g. 0.05 closes the hand 5 cm above the object).
    """
    robot = kin.robot
    A = robot.n_arm
    T_pre = top_down_palm_pose(center_world, yaw, lift=height_offset)
    T_hover = T_pre.copy()
    T_hover[2, 3] += hover
    th = np.tile(THETA_PRE_TOPDOWN, (2, 1))
    cfg = IkConfig(seeds=16, iterations=100)
    ik_h = solve_palm_ik(kin, T_hover[None], th[:1], cfg, q_seed=q_start)
    ik_p = solve_palm_ik(kin, T_pre[None], th[:1], cfg, q_seed=ik_h.qs[0])
    if not (ik_h.converged[0] and ik_p.converged[0]):
        raise PlanningError(
            f"scripted grasp at {np.round(center_world, 3)} is out of reach "
            f"(IK errors {ik_h.position_error[0]:.3f} m, {ik_p.position_error[0]:.3f} m)"
        )
    q_hover, q_pre = ik_h.qs[0], ik_p.qs[0]
    n = waypoints_per_segment
    s = np.linspace(0.0, 1.0, n)[:, None]
    q0 = np.asarray(q_start, dtype=float).copy()
    seg1 = q0 + s * (q_hover - q0)
    seg2 = q_hover + s[1:] * (q_pre - q_hover)
    traj = np.concatenate([seg1, seg2])
    traj[:, A:] = np.clip(traj[:, A:], *[lim[A:] for lim in robot.joint_limits])
    return ScriptedGrasp(
        trajectory=traj,
        traj_dt=segment_time / (n - 1),
        theta_grasp=THETA_GRASP_TOPDOWN.copy(),
        T_world_palm=T_pre,
    )

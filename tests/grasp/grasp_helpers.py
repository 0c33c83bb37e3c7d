"""Helpers shared by the grasp tests: observed clouds, approach trajectories into the
pre-grasps, the physics check of a family's grasps, and proposals that repeat a grasp."""

from __future__ import annotations

import numpy as np

from fpte.grasp import Grasps
from fpte.grasp.heuristic import DISTINCT_TOL, HeuristicProposals
from fpte.robot import BatchKinematics, RobotModel
from fpte.robot.ik import IkConfig, solve_palm_ik
from fpte.scene.camera import DepthCamera
from fpte.scene.pointcloud import object_frame_from_cloud
from fpte.scene.scene import Scene, build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig
from fpte.sim.execution import GraspExecutor


def scene_cloud(name: str, robot: RobotModel, yaw: float = 0.3) -> tuple[np.ndarray, np.ndarray, float]:
    """Object ``name`` of the library at (0.62, 0) and ``yaw``, as the camera sees it: (cloud
    [N, 3] world, T_world_object [4, 4], table_z)."""
    scene = build_scene(SceneConfig(objects=(ObjectPlacement(name, xy=(0.62, 0.0), yaw=yaw),)), robot=robot)
    pts = DepthCamera(scene).observe(scene.new_data()).points_world
    return pts, object_frame_from_cloud(pts), float(scene.table_top_z)


def approach_trajectories(
    scene: Scene, Ts_world_hand: np.ndarray, thetas_pre: np.ndarray, hover: float = 0.12, n: int = 15
) -> tuple[np.ndarray, float, np.ndarray]:
    """Start at a hover pose ``hover`` back along the approach axis, then straight joint
    interpolation to the pre-grasp. Returns (trajectories [K, n, J], dt, IK converged [K])."""
    kin = BatchKinematics(scene.robot, scene.T_world_base)
    K = len(Ts_world_hand)
    T_hover = Ts_world_hand.copy()
    T_hover[:, :3, 3] -= hover * T_hover[:, :3, 0]
    ik_h = solve_palm_ik(
        kin, T_hover, thetas_pre, IkConfig(seeds=8, iterations=80), q_seed=scene.robot.q_home
    )
    q_pre = np.empty_like(ik_h.qs)
    ok = ik_h.converged.copy()
    for k in range(K):  # seeded from its own hover solution: a short, straight motion
        r = solve_palm_ik(
            kin,
            Ts_world_hand[k : k + 1],
            thetas_pre[k : k + 1],
            IkConfig(seeds=1, iterations=60),
            q_seed=ik_h.qs[k],
        )
        q_pre[k] = r.qs[0]
        ok[k] &= r.converged[0]
    s = np.linspace(0.0, 1.0, n)[None, :, None]
    traj = ik_h.qs[:, None] + s * (q_pre - ik_h.qs)[:, None]
    return traj, 0.8 / (n - 1), ok


def assert_family_lifts(
    scene: Scene, T_world_object: np.ndarray, p: HeuristicProposals, family: np.ndarray, what: str
) -> None:
    """Straight in to each pre-grasp of proposals ``p``, then close and lift: no copy diverges,
    and at least one reachable grasp of ``family`` [K] lifts the object 10 cm or more."""
    g = p.grasps
    traj, dt, reachable = approach_trajectories(scene, g.to_world(T_world_object), g.thetas_pre)
    res = GraspExecutor(scene).execute(traj, dt, g.thetas_grasp)
    ok = res.success & reachable & family
    print(f"{what}: {ok.sum()}/{(reachable & family).sum()} reachable grasps lifted")
    assert not res.diverged.any()
    assert ok.sum() >= 1
    assert np.nanmin(res.object_rise[ok]) >= 0.10


def pairwise_same(g: Grasps) -> int:
    """How many pairs of proposals are the same grasp within DISTINCT_TOL."""
    Ts, th = g.Ts_object_hand, g.thetas_grasp
    same = 0
    for i in range(len(g)):
        for j in range(i):
            dp = np.linalg.norm(Ts[i, :3, 3] - Ts[j, :3, 3])
            cos = (np.trace(Ts[i, :3, :3].T @ Ts[j, :3, :3]) - 1) / 2
            dr = np.arccos(np.clip(cos, -1, 1))
            same += bool(
                dp <= DISTINCT_TOL[0]
                and dr <= DISTINCT_TOL[1]
                and np.abs(th[i] - th[j]).max() <= DISTINCT_TOL[2]
            )
    return same

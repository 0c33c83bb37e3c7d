"""The robot's drawable geometry, read from its compiled MJCF: one triangle mesh per geom and the
geoms' poses from `mj_kinematics` (whole robot at a configuration, or the hand alone at K palm
poses and hand joints)."""

from __future__ import annotations

import mujoco
import numpy as np

from fpte.errors import ShapeError
from fpte.grasp.frames import invert_transform
from fpte.robot.robot_model import RobotModel
from fpte.scene.geom_mesh import TriangleMesh, geom_mesh, geom_poses


def _subtree(model: mujoco.MjModel, root: int) -> np.ndarray:
    out = []
    for b in range(model.nbody):
        p = b
        while p > 0 and p != root:
            p = int(model.body_parentid[p])
        if p == root:
            out.append(b)
    return np.array(out, dtype=int)


class RobotGeometry:
    """Geom meshes and kinematics of ``robot`` for drawing. Geom g's mesh is in its own frame;
    ``hand_meshes`` are coarser ones (``hand_sections`` around) for drawing hundreds of hands."""

    def __init__(self, robot: RobotModel, hand_sections: int = 8) -> None:
        self.robot = robot
        self.model = robot.mj_model
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.geoms = np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] != 0], dtype=int)
        hand_root = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.hand_root_body)
        hand_bodies = _subtree(m, hand_root)
        self.hand_geoms = self.geoms[np.isin(m.geom_bodyid[self.geoms], hand_bodies)]
        self.meshes: dict[int, TriangleMesh] = {int(g): geom_mesh(m, int(g)) for g in self.geoms}
        self.hand_meshes = {int(g): geom_mesh(m, int(g), hand_sections) for g in self.hand_geoms}
        self.rgb = {int(g): tuple(int(255 * c) for c in m.geom_rgba[g, :3]) for g in self.geoms}
        self._palm = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.palm_site)
        self._qadr = robot.qpos_indices

    def _kinematics(self, q: np.ndarray) -> None:
        self.data.qpos[self._qadr] = q
        mujoco.mj_kinematics(self.model, self.data)

    def geom_poses(self, q: np.ndarray, T_world_base: np.ndarray) -> np.ndarray:
        """World poses [G, 4, 4] of ``self.geoms`` at joint vector q [J]."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.robot.n_joints,):
            raise ShapeError(f"q: expected ({self.robot.n_joints},), got {q.shape}")
        self._kinematics(q)
        return np.asarray(T_world_base) @ geom_poses(self.data, self.geoms)

    def body_poses(self, q: np.ndarray, T_world_base: np.ndarray) -> dict[str, np.ndarray]:
        """World pose [4, 4] of every body, by name, at q [J]."""
        self._kinematics(np.asarray(q, dtype=float))
        out = {}
        for b in range(self.model.nbody):
            T = np.eye(4)
            T[:3, :3] = self.data.xmat[b].reshape(3, 3)
            T[:3, 3] = self.data.xpos[b]
            out[mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, b)] = np.asarray(T_world_base) @ T
        return out

    def hand_geom_poses(self, Ts_world_palm: np.ndarray, thetas_hand: np.ndarray) -> np.ndarray:
        """World poses [K, Gh, 4, 4] of ``self.hand_geoms`` for K hands with palm-site poses
        ``Ts_world_palm`` [K, 4, 4] and hand joints ``thetas_hand`` [K, H]."""
        Ts = np.asarray(Ts_world_palm, dtype=float)
        th = np.asarray(thetas_hand, dtype=float)
        k, h = len(Ts), self.robot.n_hand
        if Ts.shape != (k, 4, 4) or th.shape != (k, h):
            raise ShapeError(
                f"expected Ts_world_palm [K, 4, 4] and thetas_hand [K, {h}], got {Ts.shape}, {th.shape}"
            )
        q = self.robot.q_home.copy()
        out = np.empty((k, len(self.hand_geoms), 4, 4))
        for i in range(k):
            q[self.robot.n_arm :] = th[i]
            self._kinematics(q)
            T_bp = np.eye(4)
            T_bp[:3, :3] = self.data.site_xmat[self._palm].reshape(3, 3)
            T_bp[:3, 3] = self.data.site_xpos[self._palm]
            out[i] = Ts[i] @ invert_transform(T_bp) @ geom_poses(self.data, self.hand_geoms)
        return out

    def sphere_centers(self, q: np.ndarray, T_world_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The robot's collision spheres at q: (centres [S, 3] world, radii [S])."""
        spheres = self.robot.collision_spheres
        poses = self.body_poses(q, T_world_base)
        Ts = np.stack([poses[b] for b in spheres.bodies])
        c = np.einsum("sij,sj->si", Ts[:, :3, :3], spheres.centers_body) + Ts[:, :3, 3]
        return c, spheres.radii.copy()

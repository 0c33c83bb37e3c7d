"""Batched forward kinematics and Jacobians of a `RobotModel` through `mujoco.batch`.

All poses are in the world frame: the robot base sits at ``T_world_base``. Jacobians are
stacked ``[translational; rotational]`` (6 x J) per frame, with respect to the robot's joint
vector (arm joints then hand joints), and agree with ``mj_jacSite`` on the same model.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from mujoco.batch import Batch

from fpte._validate import as_array
from fpte.robot.chain import KinematicTree
from fpte.robot.robot_model import RobotModel
from fpte.robot.rotations import mj_matrix_quat

if TYPE_CHECKING:
    from fpte.robot.numba_ik import CompiledPalmIk


@dataclass(frozen=True)
class KinematicsResult:
    """Frames for B configurations. F = number of fingertips."""

    Ts_world_palm: np.ndarray  # [B, 4, 4]
    Ts_world_tip: np.ndarray  # [B, F, 4, 4]
    spheres_world: np.ndarray  # [B, S, 3] centers of RobotModel.collision_spheres


@dataclass(frozen=True)
class JacobianResult:
    Ts_world_palm: np.ndarray  # [B, 4, 4]
    Ts_world_tip: np.ndarray  # [B, F, 4, 4]
    jac_palm: np.ndarray  # [B, 6, J]
    jac_tips: np.ndarray  # [B, F, 6, J]  (fingertip orientation rows are included for completeness)


def _homogeneous(pos: np.ndarray, mat9: np.ndarray) -> np.ndarray:
    T = np.zeros(pos.shape[:-1] + (4, 4))
    T[..., :3, :3] = mat9.reshape(pos.shape[:-1] + (3, 3))
    T[..., :3, 3] = pos
    T[..., 3, 3] = 1.0
    return T


class BatchKinematics:
    """FK / Jacobians for up to any B configurations at once.

    The underlying `mujoco.batch.Batch` grows on demand; calls are not thread-safe.
    """

    def __init__(
        self,
        robot: RobotModel,
        T_world_base: np.ndarray | None = None,
        nthread: int = 0,
    ) -> None:
        self.robot = robot
        self.T_world_base = (
            np.eye(4) if T_world_base is None else as_array(T_world_base, (4, 4), "T_world_base")
        )
        spec = robot.spec()
        base = spec.body(robot.base_body)
        base.pos = self.T_world_base[:3, 3]
        base.quat = mj_matrix_quat(self.T_world_base[:3, :3])
        self.model = spec.compile()
        m = self.model
        self._nthread = nthread
        self._batch: Batch | None = None
        self._capacity = 0
        self._qadr = np.array(
            [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in robot.joint_names]
        )
        self._dofadr = np.array(
            [m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in robot.joint_names]
        )
        self._palm = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.palm_site)
        self._tips = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in robot.fingertip_sites]
        )
        cs = robot.collision_spheres
        self._sphere_body = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in cs.bodies], dtype=int
        )
        self._sphere_local = cs.centers_body
        self.sphere_radii = cs.radii

    @property
    def n_joints(self) -> int:
        return self.robot.n_joints

    @cached_property
    def chain(self) -> KinematicTree:
        """The numpy kinematic tree of this model (base placed): palm-only, hand-only and other
        restrictions of it are its views (`KinematicTree.palm`, `.hand`, `.view`)."""
        return KinematicTree(self.robot, model=self.model)

    @property
    def palm_ik(self) -> CompiledPalmIk:
        """The compiled palm IK of this robot and base (`RobotCore.palm_ik`)."""
        from fpte.robot.core import robot_core

        return robot_core(self.robot, self.T_world_base).palm_ik

    def _ensure(self, B: int) -> Batch:
        if self._batch is None or B > self._capacity:
            self._capacity = max(B, 2 * self._capacity, 16)
            self._batch = Batch(self.model, nsim=self._capacity, nthread=self._nthread)
            for f in ("qpos", "site_xpos", "site_xmat", "xpos", "xmat"):
                self._batch.bind(f)
        return self._batch

    def _run(self, qs: np.ndarray) -> tuple[Batch, np.ndarray]:
        qs = as_array(qs, (None, self.n_joints), "qs")
        B = qs.shape[0]
        batch = self._ensure(B)
        qpos = batch.bind("qpos")
        qpos[:B, self._qadr] = qs
        ids = np.arange(B)
        batch.forward(ids=ids, stage=int(mujoco.mjtStage.mjSTAGE_POS))
        return batch, ids

    def forward(self, qs: np.ndarray) -> KinematicsResult:
        """qs [B, J] -> palm, fingertip and collision-sphere poses in the world frame."""
        batch, ids = self._run(qs)
        B = len(ids)
        sx, sm = batch.bind("site_xpos")[:B], batch.bind("site_xmat")[:B]
        xpos, xmat = batch.bind("xpos")[:B], batch.bind("xmat")[:B]
        Rs = xmat[:, self._sphere_body].reshape(B, -1, 3, 3)
        spheres = xpos[:, self._sphere_body] + np.einsum("bsij,sj->bsi", Rs, self._sphere_local)
        return KinematicsResult(
            Ts_world_palm=_homogeneous(sx[:, self._palm], sm[:, self._palm]),
            Ts_world_tip=_homogeneous(sx[:, self._tips], sm[:, self._tips]),
            spheres_world=spheres,
        )

    def _site_jacobians(self, batch: Batch, ids: np.ndarray, sx: np.ndarray, sites: np.ndarray) -> np.ndarray:
        """[B, len(sites), 6, J] Jacobians of the given sites (positions sx [B, nsite, 3])."""
        m = self.model
        jac = np.empty((len(ids), len(sites), 6, self.n_joints))
        for k, s in enumerate(sites):
            jp, jr = batch.jac(int(m.site_bodyid[s]), sx[:, s], ids=ids)
            jac[:, k, :3] = jp[:, :, self._dofadr]
            jac[:, k, 3:] = jr[:, :, self._dofadr]
        return jac

    def palm_jacobian(self, qs: np.ndarray) -> np.ndarray:
        """qs [B, J] -> the palm site's 6 x J Jacobian [B, 6, J] only: `jacobians` restricted
        to the palm (the same numbers), for callers that need nothing else (the lift)."""
        batch, ids = self._run(qs)
        sx = batch.bind("site_xpos")[: len(ids)]
        return self._site_jacobians(batch, ids, sx, np.array([self._palm]))[:, 0]

    def jacobians(self, qs: np.ndarray) -> JacobianResult:
        """qs [B, J] -> frames and 6 x J site Jacobians of the palm and fingertips."""
        batch, ids = self._run(qs)
        B = len(ids)
        sx, sm = batch.bind("site_xpos")[:B].copy(), batch.bind("site_xmat")[:B].copy()
        jac = self._site_jacobians(batch, ids, sx, np.concatenate([[self._palm], self._tips]))
        return JacobianResult(
            Ts_world_palm=_homogeneous(sx[:, self._palm], sm[:, self._palm]),
            Ts_world_tip=_homogeneous(sx[:, self._tips], sm[:, self._tips]),
            jac_palm=jac[:, 0],
            jac_tips=jac[:, 1:],
        )

"""Differentiable forward kinematics of a `RobotModel` in PyTorch: the tensor backend of the
robot's one kinematic tree.

Why this exists: the planners that optimise trajectories (trajopt, geometric fabrics) need
poses and collision-sphere centres as torch tensors with gradients through ``q``, batched and
on the GPU when there is one. `BatchKinematics` (mujoco.batch) and the numpy views of
`fpte.robot.chain` are numpy-only, and pytorch-kinematics' MJCF loader breaks on mujoco 4
(``KeyError: np.int32(3)`` in its joint map). So `TorchKinematics` takes the tree that
`fpte.robot.chain.KinematicTree` reads from the compiled MuJoCo model (parents, body offsets,
hinge axes and anchors, ``qpos0``) and replays MuJoCo's own recursion on tensors, hinge
joints only:

    T_world_body = T_world_parent @ [R(body_quat), body_pos]
    for each hinge of the body:  T = T @ Trans(anchor) @ Rot(axis, q - qpos0) @ Trans(-anchor)

The base body is placed at ``T_world_base`` (its own ``pos``/``quat`` replaced, as
`BatchKinematics` does), so both agree to float64 round-off. `HingeJacobians` gives the
analytic Jacobians on these frames (the fabrics planner's), from the same tree.

Speed: every joint's rotation (Rodrigues) and anchor offset is computed for all joints in one
batched op, and the recursion runs over the tree's *levels* (all bodies at the same depth at
once: the four fingers advance together), so the Python loop has one iteration per depth
instead of one per body and joint. A tree with a body of several hinges falls back to the
per-body recursion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from fpte._validate import as_array
from fpte.errors import NonFiniteError, ShapeError
from fpte.robot.chain import KinematicTree
from fpte.robot.robot_model import RobotModel
from fpte.robot.rotations import skew


@dataclass(frozen=True)
class TorchFK:
    """Frames for B configurations; every tensor is differentiable w.r.t. the input q."""

    Ts_world_body: torch.Tensor  # [B, nbody, 4, 4], index = robot.mj_model body id (0 = world)
    palm: torch.Tensor  # [B, 4, 4] T_world_palm (site robot.palm_site)
    tips: torch.Tensor  # [B, F, 4, 4] T_world_tip (sites robot.fingertip_sites)
    spheres: torch.Tensor  # [B, S, 3] centres of robot.collision_spheres


class TorchKinematics:
    """Batched, differentiable FK: ``forward(q [B, J]) -> TorchFK`` on ``device`` in ``dtype``."""

    def __init__(
        self,
        robot: RobotModel,
        T_world_base: np.ndarray | None = None,
        dtype: torch.dtype = torch.float32,
        device: str | torch.device = "cpu",
        tree: KinematicTree | None = None,
    ) -> None:
        """``tree``: the robot's tree with the base already at ``T_world_base`` (a
        `RobotCore`'s); default: read here."""
        self.robot = robot
        self.dtype, self.device = dtype, torch.device(device)
        self.T_world_base = (
            np.eye(4) if T_world_base is None else as_array(T_world_base, (4, 4), "T_world_base")
        )
        tree = KinematicTree(robot, T_world_base=self.T_world_base) if tree is None else tree
        self.tree = tree
        local: list[np.ndarray] = []
        for b in range(tree.n_bodies):
            T = np.eye(4)
            if b > 0:  # the world body stays the identity
                T[:3, :3], T[:3, 3] = tree.body_R[b], tree.body_p[b]
            local.append(T)
        parents: list[int] = [0] + [int(p) for p in tree.parents[1:]]
        hinges: list[list[tuple[int, float, np.ndarray, np.ndarray, np.ndarray]]] = []
        for hs in tree.hinges:
            js = []
            for h in hs:
                K = skew(h.axis)
                js.append((h.col, h.q0, K, K @ K, h.anchor))
            hinges.append(js)
        self._parents, self._hinges = parents, hinges
        t = self._t
        self._local = t(np.stack(local))
        self._hinge_t = [
            [(c, q0, t(K), t(K2), None if not p.any() else t(p)) for c, q0, K, K2, p in js] for js in hinges
        ]
        self._identity_rot = [bool(np.array_equal(T[:3, :3], np.eye(3))) for T in local]
        sites = [tree.site(s) for s in (robot.palm_site, *robot.fingertip_sites)]
        self._site_body = torch.as_tensor(np.array([b for b, _, _ in sites]), device=self.device)
        site_T = np.tile(np.eye(4), (len(sites), 1, 1))
        for k, (_, p, R) in enumerate(sites):
            site_T[k, :3, :3], site_T[k, :3, 3] = R, p
        self._site_T = t(site_T)
        cs = robot.collision_spheres
        ids = [tree.body_id(b) for b in cs.bodies]
        self._sphere_body = torch.as_tensor(np.array(ids, dtype=np.int64), device=self.device)
        self._sphere_local = t(cs.centers_body)
        self.sphere_radii = t(cs.radii)
        self.n_bodies = tree.n_bodies
        self._levels = (
            self._build_levels(parents, hinges, local) if all(len(h) <= 1 for h in hinges) else None
        )

    def _build_levels(
        self,
        parents: list[int],
        hinges: list[list[tuple[int, float, np.ndarray, np.ndarray, np.ndarray]]],
        local: list[np.ndarray],
    ) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]]:
        """Per depth d >= 1: (bodies [n_d], their parents' slots in level d - 1 [n_d], local
        rotations [n_d, 3, 3], local positions [n_d, 3], joint columns [n_d] (J: none))."""
        J = self.robot.n_joints
        depth = [0] * len(parents)
        for b in range(1, len(parents)):
            depth[b] = depth[parents[b]] + 1
        slot: dict[int, int] = {0: 0}
        levels = []
        for d in range(1, max(depth) + 1):
            bodies = [b for b in range(len(parents)) if depth[b] == d]
            for i, b in enumerate(bodies):
                slot[b] = i
            L = np.stack([local[b] for b in bodies])
            cols = [hinges[b][0][0] if hinges[b] else J for b in bodies]
            levels.append(
                (
                    torch.as_tensor(bodies, device=self.device),
                    torch.as_tensor([slot[parents[b]] for b in bodies], device=self.device),
                    self._t(L[:, :3, :3]),
                    self._t(L[:, :3, 3]),
                    torch.as_tensor(cols, device=self.device),
                )
            )
        # every joint's constants, one row per joint column (+ a zero row for "no joint")
        K = np.zeros((J + 1, 3, 3))
        K2 = np.zeros((J + 1, 3, 3))
        anchor = np.zeros((J + 1, 3))
        q0 = np.zeros(J + 1)
        for js in hinges:
            for c, q0c, Kc, K2c, pc in js:
                K[c], K2[c], anchor[c], q0[c] = Kc, K2c, pc, q0c
        self._jK, self._jK2, self._janchor, self._jq0 = self._t(K), self._t(K2), self._t(anchor), self._t(q0)
        order = np.argsort(np.concatenate([lv[0].cpu().numpy() for lv in levels]))
        self._level_order = torch.as_tensor(order, device=self.device)  # cat(levels)[order] = bodies 1..
        return levels

    def as_tensor(self, x: np.ndarray) -> torch.Tensor:
        """A constant array as a tensor of this kinematics' dtype and device (copied)."""
        return torch.as_tensor(np.array(x, dtype=np.float64), device=self.device).to(self.dtype)

    _t = as_tensor  # short internal alias, also used by fabrics.py

    def forward(self, q: torch.Tensor) -> TorchFK:
        """q [B, J] (any float tensor; moved to this device/dtype) -> world frames."""
        J = self.robot.n_joints
        if not isinstance(q, torch.Tensor) or q.ndim != 2 or q.shape[1] != J:
            shape = tuple(q.shape) if isinstance(q, torch.Tensor) else type(q).__name__
            raise ShapeError(f"q: expected a torch tensor of shape (B, {J}), got {shape}")
        q = q.to(device=self.device, dtype=self.dtype)
        if not bool(torch.isfinite(q).all()):
            raise NonFiniteError("q: holds NaN or infinite values")
        B = q.shape[0]
        if self._levels is not None:
            R_all, p_all = self._forward_levels(q)
        else:
            R_all, p_all = self._forward_bodies(q)
        bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=self.dtype, device=self.device)
        Tb = torch.cat(
            [torch.cat([R_all, p_all[..., None]], 3), bottom.expand(B, self.n_bodies, 1, 4)],
            2,
        )
        sites = Tb.index_select(1, self._site_body) @ self._site_T
        Rsph = R_all.index_select(1, self._sphere_body)
        spheres = (Rsph @ self._sphere_local[..., None])[..., 0] + p_all.index_select(1, self._sphere_body)
        return TorchFK(Ts_world_body=Tb, palm=sites[:, 0], tips=sites[:, 1:], spheres=spheres)

    def _forward_levels(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """[B, nbody, 3, 3] rotations and [B, nbody, 3] positions, level by level."""
        assert self._levels is not None
        B = q.shape[0]
        th = torch.cat([q, q.new_zeros(B, 1)], 1) - self._jq0  # [B, J + 1]
        s, c = torch.sin(th)[..., None, None], torch.cos(th)[..., None, None]
        eye3 = torch.eye(3, dtype=self.dtype, device=self.device)
        Rj = eye3 + s * self._jK + (1.0 - c) * self._jK2  # [B, J + 1, 3, 3], Rodrigues
        uj = self._janchor - (Rj @ self._janchor[..., None])[..., 0]  # anchor kept fixed
        R = eye3.expand(B, 1, 3, 3)
        p = q.new_zeros(B, 1, 3)
        Rs, ps = [R], [p]
        for _bodies, parent, Rl, pl, cols in self._levels:
            Rp, pp = R.index_select(1, parent), p.index_select(1, parent)
            p = pp + (Rp @ pl[..., None])[..., 0]
            R = Rp @ Rl
            p = p + (R @ uj.index_select(1, cols)[..., None])[..., 0]
            R = R @ Rj.index_select(1, cols)
            Rs.append(R)
            ps.append(p)
        R_all = torch.cat([Rs[0], torch.cat(Rs[1:], 1).index_select(1, self._level_order)], 1)
        p_all = torch.cat([ps[0], torch.cat(ps[1:], 1).index_select(1, self._level_order)], 1)
        return R_all, p_all

    def _forward_bodies(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The same, body by body and joint by joint (any number of hinges per body)."""
        B = q.shape[0]
        eye3 = torch.eye(3, dtype=self.dtype, device=self.device)
        Rs: list[torch.Tensor] = [eye3.expand(B, 3, 3)]
        ps: list[torch.Tensor] = [torch.zeros(B, 3, dtype=self.dtype, device=self.device)]
        for b in range(1, self.n_bodies):
            Rp, pp = Rs[self._parents[b]], ps[self._parents[b]]
            Rl, pl = self._local[b, :3, :3], self._local[b, :3, 3]
            p = pp + Rp @ pl
            R = Rp if self._identity_rot[b] else Rp @ Rl
            for c, q0, K, K2, a in self._hinge_t[b]:
                th = (q[:, c] - q0)[:, None, None]
                Rj = eye3 + torch.sin(th) * K + (1.0 - torch.cos(th)) * K2  # Rodrigues, [B,3,3]
                if a is not None:  # off-centre anchor: keep the anchor point fixed
                    p = p + (R @ (a - (Rj @ a[:, None])[..., 0])[..., None])[..., 0]
                R = R @ Rj
            Rs.append(R)
            ps.append(p)
        return torch.stack(Rs, 1), torch.stack(ps, 1)


class HingeJacobians:
    """Analytic world-frame Jacobians of a hinge-jointed robot from `TorchKinematics` frames.

    For hinge j with world axis a_j and anchor p_j, a point c on a body it moves has velocity
    ``a_j x (c - p_j)`` per unit joint speed, and the body rotates with ``a_j``. Along a unit
    direction n that is ``a_j . (c x n) - n . (a_j x p_j)``: two batched matrix products.
    The joints' bodies, axes and anchors and which joints move which body come from the same
    `KinematicTree` as the forward kinematics (``kin.tree``)."""

    def __init__(self, robot: RobotModel, kin: TorchKinematics) -> None:
        tree = kin.tree
        J = robot.n_joints
        jb = np.zeros(J, dtype=np.int64)
        axes = np.zeros((J, 3))
        anchors = np.zeros((J, 3))
        for b, hs in enumerate(tree.hinges):
            for h in hs:
                jb[h.col], axes[h.col], anchors[h.col] = b, h.axis, h.anchor
        t = kin.as_tensor
        self.joint_body = torch.as_tensor(jb, device=kin.device)
        self.axis_local = t(axes)
        self.anchor_local = t(anchors)
        palm_body = tree.site(robot.palm_site)[0]
        sbodies = [tree.body_id(b) for b in robot.collision_spheres.bodies]
        self.palm_mask = t(tree.moved_by(palm_body).astype(float))  # [J]
        self.sphere_mask = t(np.stack([tree.moved_by(b) for b in sbodies]).astype(float))  # [S, J]

    def joint_frames(self, Ts_world_body: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """World axes a [B, J, 3] and a x p [B, J, 3] (p the anchors) of every joint."""
        T = Ts_world_body.index_select(1, self.joint_body)  # [B, J, 4, 4]
        R, p = T[..., :3, :3], T[..., :3, 3]
        axes = (R @ self.axis_local[..., None])[..., 0]
        anchors = p + (R @ self.anchor_local[..., None])[..., 0]
        return axes, torch.linalg.cross(axes, anchors)

    def palm(self, axes: torch.Tensor, a_x_p: torch.Tensor, p_palm: torch.Tensor) -> torch.Tensor:
        """[B, 6, J]: rows 0-2 linear, 3-5 angular velocity of the palm."""
        lin = (torch.linalg.cross(axes, p_palm[:, None].expand_as(axes)) - a_x_p) * self.palm_mask[:, None]
        ang = axes * self.palm_mask[:, None]
        return torch.cat([lin, ang], -1).transpose(1, 2)

    def along(
        self,
        axes: torch.Tensor,
        a_x_p: torch.Tensor,
        centers: torch.Tensor,
        normals: torch.Tensor,
        mask: torch.Tensor,
    ) -> torch.Tensor:
        """[B, n, J]: d(n . c)/dq for points c [B, n, 3] along unit directions n [B, n, 3];
        ``mask`` [n, J] or [B, n, J] says which joints move each point."""
        c_x_n = torch.linalg.cross(centers, normals)
        rows = c_x_n @ axes.transpose(1, 2) - normals @ a_x_p.transpose(1, 2)
        return rows * mask

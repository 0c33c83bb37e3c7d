"""The robot's kinematic tree in numpy, and its views: the one numpy forward kinematics.

`KinematicTree` reads a `RobotModel`'s tree from a *compiled* MuJoCo model once: per body its
parent, its offset from the parent (``body_pos``, ``body_quat`` (wxyz)) and its hinge joints
(``jnt_axis``, ``jnt_pos`` (anchor), ``qpos0``, and the joint's column in the robot's joint
vector). It replays MuJoCo's own recursion, hinge joints only::

    T_world_body = T_world_parent @ [R(body_quat), body_pos]
    for each hinge of the body:  T = T @ Trans(anchor) @ Rot(axis, q - qpos0) @ Trans(-anchor)

A `ChainView` is a restriction of the tree to what one user needs, built by
`KinematicTree.view`: some sites (frames) to evaluate, the joints whose Jacobian columns it
returns (the others on the way are held at their values), the bodies from a ``root`` down
(the whole robot from the world, or the hand from its root), optionally the robot's
collision spheres on those bodies, everything expressed in the world or in a site's frame.
Only the bodies on the way from the root to the requested sites and spheres are evaluated,
so a palm-only or hand-only view costs a fraction of the full tree. The views fpte uses:

* ``tree.palm()``: the palm site w.r.t. the arm joints, world frame (goal IK, the lift);
* ``tree.hand()``: the fingertips and hand spheres w.r.t. the hand joints, in the palm frame
  (the grasp heuristic's fingertip IK; no arm needed);
* ``tree.view(sites=(palm, *fingertips))``: the full 6 x J site Jacobians of
  `BatchKinematics.jacobians`.

Jacobians are stacked ``[translational; rotational]`` (6 rows) in the view's frame: for a
hinge with axis ``a`` and anchor ``p`` moving a site at ``c``, the column is
``[a x (c - p); a]``. They agree with ``mj_jacSite`` and with finite differences (tested);
the torch backend of the same tree is `fpte.robot.torch_kinematics.TorchKinematics`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
import numpy.typing as npt

from fpte._validate import as_array
from fpte.errors import RobotModelError, ShapeError
from fpte.robot.robot_model import RobotModel
from fpte.robot.rotations import mj_quat_matrix, skew


@dataclass(frozen=True)
class Hinge:
    """One hinge joint: its column in the robot's joint vector, ``qpos0``, and its unit axis
    and anchor in its body's frame."""

    col: int
    q0: float
    axis: np.ndarray  # [3]
    anchor: np.ndarray  # [3]


@dataclass(frozen=True)
class ChainFrames:
    """What a `ChainView` evaluates for B configurations, in the view's frame."""

    Ts: np.ndarray  # [B, n_sites, 4, 4] site frames
    jac: np.ndarray | None  # [B, n_sites, 6, n_vars] site Jacobians (translation; rotation)
    spheres: np.ndarray | None  # [B, S_view, 3] centres of the view's collision spheres


class KinematicTree:
    """A `RobotModel`'s kinematic tree, read from a compiled MuJoCo model (see module doc).

    ``model``: a compiled model of the robot, e.g. `BatchKinematics.model` (base already
    placed); default ``robot.mj_model`` with the base body's own pose replaced by
    ``T_world_base`` (identity when None).
    """

    def __init__(
        self,
        robot: RobotModel,
        model: mujoco.MjModel | None = None,
        T_world_base: np.ndarray | None = None,
    ) -> None:
        self.robot = robot
        m = robot.mj_model if model is None else model
        self.model = m
        self.n_bodies = int(m.nbody)
        self.parents = np.asarray(m.body_parentid, dtype=int).copy()
        self.body_R = np.stack([mj_quat_matrix(m.body_quat[b]) for b in range(m.nbody)])
        self.body_p = m.body_pos.copy()
        if model is None:
            base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.base_body)
            T = np.eye(4) if T_world_base is None else as_array(T_world_base, (4, 4), "T_world_base")
            self.body_R[base], self.body_p[base] = T[:3, :3], T[:3, 3]
        col = {
            int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]): k
            for k, j in enumerate(robot.joint_names)
        }
        hinges: list[tuple[Hinge, ...]] = []
        for b in range(m.nbody):
            hs = []
            for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b] + m.body_jntnum[b])):
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
                if int(m.jnt_type[j]) != int(mujoco.mjtJoint.mjJNT_HINGE):
                    raise RobotModelError(
                        f"robot {robot.name!r}: joint {name!r} is not a hinge; fpte's kinematics "
                        "supports hinge joints only"
                    )
                adr = int(m.jnt_qposadr[j])
                if adr not in col:
                    raise RobotModelError(f"robot {robot.name!r}: joint {name!r} is not in joint_names")
                a = m.jnt_axis[j] / np.linalg.norm(m.jnt_axis[j])
                hs.append(Hinge(col[adr], float(m.qpos0[adr]), a, m.jnt_pos[j].copy()))
            hinges.append(tuple(hs))
        self.hinges: tuple[tuple[Hinge, ...], ...] = tuple(hinges)
        self.q0 = np.zeros(robot.n_joints)  # the joint vector at qpos0
        for body_hinges in self.hinges:
            for h in body_hinges:
                self.q0[h.col] = h.q0
        self._views: dict[str, ChainView] = {}

    # ---------------------------------------------------------------- structure
    def body_id(self, name: str) -> int:
        b = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        if b < 0:
            raise RobotModelError(f"robot {self.robot.name!r}: no body {name!r}")
        return int(b)

    def site(self, name: str) -> tuple[int, np.ndarray, np.ndarray]:
        """(body id, position [3], rotation [3, 3]) of a site in its body's frame."""
        m = self.model
        s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
        if s < 0:
            raise RobotModelError(f"robot {self.robot.name!r}: no site {name!r}")
        return int(m.site_bodyid[s]), m.site_pos[s].copy(), mj_quat_matrix(m.site_quat[s])

    def path(self, body: int, root: int = 0) -> list[int]:
        """Bodies from below ``root`` down to ``body`` (parents first); raises if ``body`` is
        not in ``root``'s subtree."""
        out = []
        b = body
        while b != root:
            if b == 0:
                raise RobotModelError(f"robot {self.robot.name!r}: body {body} is not below body {root}")
            out.append(b)
            b = int(self.parents[b])
        return out[::-1]

    def moved_by(self, body: int) -> np.ndarray:
        """[J] bool: the joints between the world and ``body``."""
        out = np.zeros(self.robot.n_joints, bool)
        b = body
        while b > 0:
            for h in self.hinges[b]:
                out[h.col] = True
            b = int(self.parents[b])
        return out

    # ---------------------------------------------------------------- views
    def view(
        self,
        sites: Sequence[str],
        joints: Sequence[int] | None = None,
        root: str | None = None,
        frame: str | None = None,
        spheres: bool = False,
    ) -> ChainView:
        """A restriction of the tree (see `ChainView`)."""
        return ChainView(self, sites, joints, root, frame, spheres)

    def palm(self) -> ChainView:
        """The palm site w.r.t. the arm joints, world frame (built once per tree)."""
        r = self.robot
        if "palm" not in self._views:
            self._views["palm"] = self.view([r.palm_site], joints=range(r.n_arm))
        return self._views["palm"]

    def hand(self) -> ChainView:
        """The fingertip sites and the hand's collision spheres w.r.t. the hand joints, in the
        palm-site frame, from the hand's root body (no arm; built once per tree)."""
        r = self.robot
        if "hand" not in self._views:
            self._views["hand"] = self.view(
                r.fingertip_sites,
                joints=range(r.n_arm, r.n_joints),
                root=r.hand_root_body,
                frame=r.palm_site,
                spheres=True,
            )
        return self._views["hand"]


class ChainView:
    """Forward kinematics and Jacobians of a restriction of a `KinematicTree`.

    Args:
        tree: the tree.
        sites: the sites whose frames (and Jacobians) the view evaluates.
        joints: the view's variables, as columns of the robot's joint vector (default: every
            joint on the evaluated bodies); Jacobian columns follow this order.
        root: the body the view starts from (its own offset included; the pose of its parent
            is taken as the identity); None: the world, i.e. the whole robot in the world frame.
        frame: express everything in this site's frame (a site not moved by the view's
            joints, e.g. the palm for a hand view); None: the root's parent frame.
        spheres: also return the centres of the robot's collision spheres on bodies below
            ``root`` (``sphere_index`` says which).

    ``forward(q)`` takes ``q [B, J]`` (the robot's joint vector) or ``q [B, n_vars]`` (the
    view's variables only; joints on the way that are not variables then sit at ``qpos0``).
    """

    def __init__(
        self,
        tree: KinematicTree,
        sites: Sequence[str],
        joints: Sequence[int] | None,
        root: str | None,
        frame: str | None,
        spheres: bool,
    ) -> None:
        self.tree = tree
        robot = tree.robot
        self.sites = tuple(sites)
        root_id = 0 if root is None else tree.body_id(root)
        site_info = [tree.site(s) for s in self.sites]
        targets = [b for b, _, _ in site_info]
        frame_info = None if frame is None else tree.site(frame)
        if frame_info is not None:
            targets.append(frame_info[0])
        sphere_index = np.zeros(0, int)
        if spheres:
            cs = robot.collision_spheres
            sb = np.array([tree.body_id(b) for b in cs.bodies], dtype=int)
            below = np.array([_below(tree, int(b), root_id) for b in sb], bool)
            sphere_index = np.flatnonzero(below)
            targets.extend(int(b) for b in sb[sphere_index])
        bodies: set[int] = set()
        for b in targets:
            if not _below(tree, b, root_id):
                raise RobotModelError(f"robot {robot.name!r}: body {b} is not below the view's root {root!r}")
            bodies.update(tree.path(b, root=int(tree.parents[root_id]) if root_id else 0))
        self.bodies = np.array(sorted(bodies), dtype=int)  # MuJoCo numbers parents first
        slot = {int(b): i for i, b in enumerate(self.bodies)}
        self._parent_slot = np.array([slot.get(int(tree.parents[b]), -1) for b in self.bodies])
        self._R = tree.body_R[self.bodies]
        self._p = tree.body_p[self.bodies]
        on_way = [h for b in self.bodies for h in tree.hinges[b]]
        cols = sorted(h.col for h in on_way) if joints is None else [int(c) for c in joints]
        self.joints = np.array(cols, dtype=int)
        self.n_vars = len(cols)
        var = {c: k for k, c in enumerate(cols)}
        # per body and hinge: (robot column, variable index or -1, skew K, K @ K, axis, anchor)
        self._hinges = [
            [
                (h.col, var.get(h.col, -1), skew(h.axis), skew(h.axis) @ skew(h.axis), h.axis, h.anchor)
                for h in tree.hinges[b]
            ]
            for b in self.bodies
        ]
        moves = np.zeros((len(self.bodies), self.n_vars), bool)
        for i in range(len(self.bodies)):
            if self._parent_slot[i] >= 0:
                moves[i] = moves[self._parent_slot[i]]
            for _, v, *_ in self._hinges[i]:
                if v >= 0:
                    moves[i, v] = True
        self.site_slot = np.array([slot[b] for b, _, _ in site_info], dtype=int)
        self.site_pos = np.array([p for _, p, _ in site_info]).reshape(-1, 3)
        self._site_R = np.array([R for _, _, R in site_info]).reshape(-1, 3, 3)
        self.joint_mask = moves[self.site_slot]  # [n_sites, n_vars] the variables moving each site
        self._frame = None
        if frame_info is not None:
            fb, fp, fR = frame_info
            if moves[slot[fb]].any():
                raise RobotModelError(
                    f"robot {robot.name!r}: frame site {frame!r} moves with the view's joints"
                )
            self._frame = (slot[fb], fp, fR)
        cs = robot.collision_spheres
        self.sphere_index = sphere_index  # [S_view] into robot.collision_spheres (empty: none)
        self.sphere_slot = np.array([slot[tree.body_id(cs.bodies[i])] for i in sphere_index], dtype=int)
        self.sphere_local = cs.centers_body[sphere_index].copy()
        self.sphere_radii = cs.radii[sphere_index].copy()
        self._spheres = spheres

    @property
    def n_sites(self) -> int:
        return len(self.sites)

    def _full_q(self, q: npt.ArrayLike) -> np.ndarray:
        J = self.tree.robot.n_joints
        arr = np.asarray(q, dtype=np.float64)
        if arr.ndim == 2 and arr.shape[1] == J:
            return as_array(arr, (None, J), "q")
        arr = as_array(arr, (None, self.n_vars), "q")
        full = np.broadcast_to(self.tree.q0, (arr.shape[0], J)).copy()
        full[:, self.joints] = arr
        return full

    def frames(self, q: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Body rotations [B, nb, 3, 3] and positions [B, nb, 3] of the view's bodies, and the
        world axes / anchors [B, n_vars, 3] of its variables, in the view's frame."""
        qf = self._full_q(q)
        B, nb = qf.shape[0], len(self.bodies)
        R = np.empty((B, nb, 3, 3))
        p = np.empty((B, nb, 3))
        axes = np.zeros((B, self.n_vars, 3))
        anchors = np.zeros((B, self.n_vars, 3))
        eye = np.eye(3)
        for i in range(nb):
            ps = self._parent_slot[i]
            if ps < 0:
                Ri = np.broadcast_to(self._R[i], (B, 3, 3))
                pi = np.broadcast_to(self._p[i], (B, 3))
            else:
                Ri = R[:, ps] @ self._R[i]
                pi = p[:, ps] + R[:, ps] @ self._p[i]
            for c, v, K, K2, axis, anchor in self._hinges[i]:
                th = qf[:, c] - self.tree.q0[c]
                s, co = np.sin(th)[:, None, None], np.cos(th)[:, None, None]
                Rj = eye + s * K + (1.0 - co) * K2  # Rodrigues about the body-frame axis
                anchor_w = pi + Ri @ anchor
                if v >= 0:
                    axes[:, v] = Ri @ axis
                    anchors[:, v] = anchor_w
                if np.any(anchor):  # off-centre anchor: keep the anchor point fixed
                    pi = anchor_w - (Ri @ Rj) @ anchor
                Ri = Ri @ Rj
            R[:, i], p[:, i] = Ri, pi
        if self._frame is not None:  # re-express in the frame site's frame
            fs, fp, fR = self._frame
            R_f = R[:, fs] @ fR
            p_f = p[:, fs] + R[:, fs] @ fp
            Rt = np.swapaxes(R_f, 1, 2)
            R = Rt[:, None] @ R
            p = np.einsum("bij,bnj->bni", Rt, p - p_f[:, None])
            axes = np.einsum("bij,bhj->bhi", Rt, axes)
            anchors = np.einsum("bij,bhj->bhi", Rt, anchors - p_f[:, None])
        return R, p, axes, anchors

    def site_positions(self, R: np.ndarray, p: np.ndarray) -> np.ndarray:
        """[B, n_sites, 3] from the body frames of `frames`."""
        if self.n_sites == 1:  # one matrix-vector product (the palm view, in every IK step)
            s = int(self.site_slot[0])
            return (p[:, s] + R[:, s] @ self.site_pos[0])[:, None]
        return p[:, self.site_slot] + np.einsum("bfij,fj->bfi", R[:, self.site_slot], self.site_pos)

    def sphere_centres(self, R: np.ndarray, p: np.ndarray) -> np.ndarray:
        """[B, S_view, 3] from the body frames of `frames` (a view built with spheres=True)."""
        if not self._spheres:
            raise ShapeError("this view was built without spheres")
        return p[:, self.sphere_slot] + np.einsum("bsij,sj->bsi", R[:, self.sphere_slot], self.sphere_local)

    def jacobian_of(
        self, points: np.ndarray, axes: np.ndarray, anchors: np.ndarray, rotation: bool = True
    ) -> np.ndarray:
        """[B, n_sites, 6, n_vars] site Jacobians at the site positions ``points`` [B, F, 3]
        and the variables' axes / anchors of `frames` ([B, n_sites, 3, n_vars], translation
        rows only, when ``rotation`` is False)."""
        mask = self.joint_mask[None, :, :, None]
        jac = np.cross(axes[:, None], points[:, :, None] - anchors[:, None])  # [B, F, V, 3]
        jac *= mask
        if rotation:  # C-contiguous [B, F, 6, V], like MuJoCo's
            jac = np.concatenate([jac, np.broadcast_to(axes[:, None], jac.shape) * mask], axis=3)
            return np.ascontiguousarray(np.swapaxes(jac, 2, 3))
        return np.swapaxes(jac, 2, 3)

    def forward(self, q: npt.ArrayLike, jacobian: bool = False) -> ChainFrames:
        """q [B, J] or [B, n_vars] -> the view's site frames (and Jacobians, spheres)."""
        R, p, axes, anchors = self.frames(q)
        pos = self.site_positions(R, p)
        B = pos.shape[0]
        Ts = np.zeros((B, self.n_sites, 4, 4))
        Ts[..., :3, :3] = R[:, self.site_slot] @ self._site_R
        Ts[..., :3, 3] = pos
        Ts[..., 3, 3] = 1.0
        return ChainFrames(
            Ts=Ts,
            jac=self.jacobian_of(pos, axes, anchors) if jacobian else None,
            spheres=self.sphere_centres(R, p) if self._spheres else None,
        )


def _below(tree: KinematicTree, body: int, root: int) -> bool:
    """Whether ``body`` is ``root`` or in its subtree (every body is below the world, 0)."""
    if root == 0:
        return True
    b = body
    while b > 0:
        if b == root:
            return True
        b = int(tree.parents[b])
    return False

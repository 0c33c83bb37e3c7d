"""The robot's kinematic tree as flat arrays, and its forward kinematics compiled with numba:
the compiled (per-configuration, loop-level) backend of the one tree.

Why this exists: the reactive planner integrates ~100 copies of the robot for ~170 steps. In
PyTorch every step is some 200 small tensor ops, and on a CPU their dispatch costs more than
their arithmetic (`docs/planning.md`). Compiled loops over one configuration
at a time pay no dispatch, skip whatever is far (only the joints that move a body enter its
Jacobian row), and run the copies on all cores. `PackedTree` holds what
`fpte.robot.chain.KinematicTree` reads from the compiled MuJoCo model (parents, body offsets,
hinge axes and anchors, ``qpos0``) and the same recursion as `TorchKinematics`, hinge joints
only, at most one hinge per body (every fpte robot; `PackedTree.supported` says so):

    T_world_body = T_world_parent @ [R(body_quat), body_pos]
    for the body's hinge:  T = T @ Trans(anchor) @ Rot(axis, q - qpos0) @ Trans(-anchor)

Everything is float64. The kernels take the arrays of a `PackedTree` as arguments (numba
compiles functions, not objects) and are compiled once per machine (``cache=True``: the
first call in a fresh install compiles for a few seconds, later processes load the cache).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpte.robot.chain import KinematicTree
from fpte.robot.robot_model import RobotModel

try:  # numba is a dependency; the torch backends keep working without it
    import numba
    from numba import njit

    from fpte._kernel_cache import install

    HAVE_NUMBA = True
    install()  # fpte's cache locator, before any kernel is defined
except ImportError:  # pragma: no cover - exercised only where numba is missing
    numba = None  # type: ignore[assignment]
    HAVE_NUMBA = False

    def njit(*args, **kwargs):  # type: ignore[no-untyped-def,no-redef]
        def wrap(f):  # type: ignore[no-untyped-def]
            return f

        return wrap(args[0]) if args and callable(args[0]) else wrap


def set_kernel_threads(n: int) -> None:
    """Threads the compiled kernels spread their copies over (as ``torch.set_num_threads``;
    one per worker process where several run)."""
    if HAVE_NUMBA:
        numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))  # type: ignore[attr-defined]


@dataclass(frozen=True)
class PackedTree:
    """A `KinematicTree` as arrays (bodies in MuJoCo order, parents first; body 0 = world).

    ``joint_col[b]`` is the column in the joint vector of body b's hinge (-1: none);
    ``moves[b]`` lists the joint columns that move body b (``n_moves[b]`` of them, ascending);
    the palm site and the collision spheres are given by body and offset."""

    parent: np.ndarray  # [nb] int64
    R_local: np.ndarray  # [nb, 3, 3]
    p_local: np.ndarray  # [nb, 3]
    joint_col: np.ndarray  # [nb] int64
    q0: np.ndarray  # [nb] qpos0 of the body's hinge
    axis: np.ndarray  # [nb, 3] hinge axis (body frame)
    anchor: np.ndarray  # [nb, 3] hinge anchor (body frame)
    moves: np.ndarray  # [nb, J] int64, padded with -1
    n_moves: np.ndarray  # [nb] int64
    palm_body: int
    palm_R: np.ndarray  # [3, 3] palm site in its body
    palm_p: np.ndarray  # [3]
    sphere_body: np.ndarray  # [S] int64
    sphere_local: np.ndarray  # [S, 3]
    sphere_radius: np.ndarray  # [S]

    @property
    def kernel_args(self) -> tuple:  # type: ignore[type-arg]
        """The arrays in the order the planners' kernels take them (parent .. sphere_radius)."""
        return (
            self.parent, self.R_local, self.p_local, self.joint_col, self.q0, self.axis, self.anchor,
            self.moves, self.n_moves, self.palm_body, self.palm_R, self.palm_p,
            self.sphere_body, self.sphere_local, self.sphere_radius,
        )  # fmt: skip

    @staticmethod
    def supported(tree: KinematicTree) -> bool:
        """Whether every body has at most one hinge (what the compiled recursion handles)."""
        return all(len(h) <= 1 for h in tree.hinges)

    @classmethod
    def from_robot(cls, robot: RobotModel, T_world_base: np.ndarray | None = None) -> PackedTree:
        return cls.from_tree(KinematicTree(robot, T_world_base=T_world_base))

    @classmethod
    def from_tree(cls, tree: KinematicTree) -> PackedTree:
        if not cls.supported(tree):
            raise ValueError("PackedTree: a body has more than one hinge")
        robot = tree.robot
        nb, J = tree.n_bodies, robot.n_joints
        R_local = tree.body_R.copy()
        p_local = tree.body_p.copy()
        R_local[0], p_local[0] = np.eye(3), 0.0  # the world body stays the identity
        joint_col = np.full(nb, -1, dtype=np.int64)
        q0 = np.zeros(nb)
        axis = np.zeros((nb, 3))
        anchor = np.zeros((nb, 3))
        for b, hs in enumerate(tree.hinges):
            for h in hs:
                joint_col[b], q0[b], axis[b], anchor[b] = h.col, h.q0, h.axis, h.anchor
        moves = np.full((nb, J), -1, dtype=np.int64)
        n_moves = np.zeros(nb, dtype=np.int64)
        for b in range(nb):
            cols = np.flatnonzero(tree.moved_by(b)) if b > 0 else np.zeros(0, dtype=np.int64)
            moves[b, : len(cols)] = cols
            n_moves[b] = len(cols)
        palm_body, palm_p, palm_R = tree.site(robot.palm_site)
        cs = robot.collision_spheres
        return cls(
            parent=np.asarray(tree.parents, dtype=np.int64).copy(),
            R_local=R_local,
            p_local=p_local,
            joint_col=joint_col,
            q0=q0,
            axis=axis,
            anchor=anchor,
            moves=moves,
            n_moves=n_moves,
            palm_body=int(palm_body),
            palm_R=np.asarray(palm_R, dtype=np.float64),
            palm_p=np.asarray(palm_p, dtype=np.float64),
            sphere_body=np.array([tree.body_id(b) for b in cs.bodies], dtype=np.int64),
            sphere_local=np.asarray(cs.centers_body, dtype=np.float64).copy(),
            sphere_radius=np.asarray(cs.radii, dtype=np.float64).copy(),
        )

    def palm_jacobian(self, q: np.ndarray) -> np.ndarray:
        """q [B, J] -> the palm site's 6 x J Jacobian [B, 6, J], world frame, stacked
        ``[translational; rotational]`` (`fpte.robot.kinematics.BatchKinematics.palm_jacobian`'s
        numbers, compiled: one call costs microseconds, not a MuJoCo forward pass)."""
        q = np.ascontiguousarray(q, dtype=np.float64)
        jac = np.empty((q.shape[0], 6, q.shape[1]))
        palm_jacobians(q, self.parent, self.R_local, self.p_local, self.joint_col, self.q0, self.axis,
                       self.anchor, self.moves, self.n_moves, self.palm_body, self.palm_p, jac)  # fmt: skip
        return jac

    def palm_poses(self, q: np.ndarray) -> np.ndarray:
        """q [B, J] -> T_world_palm [B, 4, 4] (float64)."""
        q = np.ascontiguousarray(q, dtype=np.float64)
        out = np.empty((q.shape[0], 4, 4))
        palm_poses(q, self.parent, self.R_local, self.p_local, self.joint_col, self.q0, self.axis,
                   self.anchor, self.palm_body, self.palm_R, self.palm_p, out)  # fmt: skip
        return out

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q [B, J] -> (body rotations [B, nb, 3, 3], positions [B, nb, 3], sphere centres
        [B, S, 3]), world frame (for tests and callers outside the kernels)."""
        q = np.ascontiguousarray(q, dtype=np.float64)
        B, nb, S = q.shape[0], len(self.parent), len(self.sphere_body)
        R = np.empty((B, nb, 3, 3))
        p = np.empty((B, nb, 3))
        x = np.empty((B, S, 3))
        for i in range(B):
            body_frames(q[i], self.parent, self.R_local, self.p_local, self.joint_col, self.q0, self.axis,
                        self.anchor, R[i], p[i])  # fmt: skip
            sphere_centers(R[i], p[i], self.sphere_body, self.sphere_local, x[i])
        return R, p, x


@njit(cache=True, inline="always")  # a call with a dozen arrays costs more than the step
def body_frame(b, q, parent, R_local, p_local, joint_col, q0, axis, anchor, R, p):  # type: ignore[no-untyped-def]
    """Fill R[b], p[b], body b's world frame, from its parent's (already filled) and its hinge
    at q: one step of `body_frames`. Inlined into the callers' loops, with the parent's frame,
    the products with the body's local rotation and the joint's held in scalars: no call, no
    allocation, and no reload of the parent's frame after each store into the same array (the
    sums of a 3 x 3 matrix product, in its order)."""
    a = parent[b]
    l0, l1, l2 = p_local[b, 0], p_local[b, 1], p_local[b, 2]
    a00, a01, a02 = R[a, 0, 0], R[a, 0, 1], R[a, 0, 2]
    a10, a11, a12 = R[a, 1, 0], R[a, 1, 1], R[a, 1, 2]
    a20, a21, a22 = R[a, 2, 0], R[a, 2, 1], R[a, 2, 2]
    p0 = p[a, 0] + a00 * l0 + a01 * l1 + a02 * l2
    p1 = p[a, 1] + a10 * l0 + a11 * l1 + a12 * l2
    p2 = p[a, 2] + a20 * l0 + a21 * l1 + a22 * l2
    # Rb = R[a] @ R_local[b]
    L00, L01, L02 = R_local[b, 0, 0], R_local[b, 0, 1], R_local[b, 0, 2]
    L10, L11, L12 = R_local[b, 1, 0], R_local[b, 1, 1], R_local[b, 1, 2]
    L20, L21, L22 = R_local[b, 2, 0], R_local[b, 2, 1], R_local[b, 2, 2]
    b00, b01, b02 = (
        a00 * L00 + a01 * L10 + a02 * L20,
        a00 * L01 + a01 * L11 + a02 * L21,
        a00 * L02 + a01 * L12 + a02 * L22,
    )
    b10, b11, b12 = (
        a10 * L00 + a11 * L10 + a12 * L20,
        a10 * L01 + a11 * L11 + a12 * L21,
        a10 * L02 + a11 * L12 + a12 * L22,
    )
    b20, b21, b22 = (
        a20 * L00 + a21 * L10 + a22 * L20,
        a20 * L01 + a21 * L11 + a22 * L21,
        a20 * L02 + a21 * L12 + a22 * L22,
    )
    c = joint_col[b]
    if c < 0:
        p[b, 0], p[b, 1], p[b, 2] = p0, p1, p2
        R[b, 0, 0], R[b, 0, 1], R[b, 0, 2] = b00, b01, b02
        R[b, 1, 0], R[b, 1, 1], R[b, 1, 2] = b10, b11, b12
        R[b, 2, 0], R[b, 2, 1], R[b, 2, 2] = b20, b21, b22
        return
    th = q[c] - q0[b]
    s, co = np.sin(th), np.cos(th)
    kx, ky, kz = axis[b, 0], axis[b, 1], axis[b, 2]
    v = 1.0 - co
    # Rodrigues: I + s K + (1 - c) K^2, K = [axis]x
    j00 = 1.0 + v * (-ky * ky - kz * kz)
    j01 = -s * kz + v * kx * ky
    j02 = s * ky + v * kx * kz
    j10 = s * kz + v * kx * ky
    j11 = 1.0 + v * (-kx * kx - kz * kz)
    j12 = -s * kx + v * ky * kz
    j20 = -s * ky + v * kx * kz
    j21 = s * kx + v * ky * kz
    j22 = 1.0 + v * (-kx * kx - ky * ky)
    # the anchor stays fixed: p += Rb (anchor - Rj anchor)
    ax, ay, az = anchor[b, 0], anchor[b, 1], anchor[b, 2]
    if ax != 0.0 or ay != 0.0 or az != 0.0:
        u0 = ax - (j00 * ax + j01 * ay + j02 * az)
        u1 = ay - (j10 * ax + j11 * ay + j12 * az)
        u2 = az - (j20 * ax + j21 * ay + j22 * az)
        p0 += b00 * u0 + b01 * u1 + b02 * u2
        p1 += b10 * u0 + b11 * u1 + b12 * u2
        p2 += b20 * u0 + b21 * u1 + b22 * u2
    p[b, 0], p[b, 1], p[b, 2] = p0, p1, p2
    R[b, 0, 0] = b00 * j00 + b01 * j10 + b02 * j20
    R[b, 0, 1] = b00 * j01 + b01 * j11 + b02 * j21
    R[b, 0, 2] = b00 * j02 + b01 * j12 + b02 * j22
    R[b, 1, 0] = b10 * j00 + b11 * j10 + b12 * j20
    R[b, 1, 1] = b10 * j01 + b11 * j11 + b12 * j21
    R[b, 1, 2] = b10 * j02 + b11 * j12 + b12 * j22
    R[b, 2, 0] = b20 * j00 + b21 * j10 + b22 * j20
    R[b, 2, 1] = b20 * j01 + b21 * j11 + b22 * j21
    R[b, 2, 2] = b20 * j02 + b21 * j12 + b22 * j22


@njit(cache=True)
def _world_frame(R, p):  # type: ignore[no-untyped-def]
    for i in range(3):
        p[0, i] = 0.0
        for j in range(3):
            R[0, i, j] = 1.0 if i == j else 0.0


@njit(cache=True)
def body_frames(q, parent, R_local, p_local, joint_col, q0, axis, anchor, R, p):  # type: ignore[no-untyped-def]
    """Fill R [nb, 3, 3] and p [nb, 3] with the world frames of every body at q [J]."""
    _world_frame(R, p)
    for b in range(1, parent.shape[0]):
        body_frame(b, q, parent, R_local, p_local, joint_col, q0, axis, anchor, R, p)


@njit(cache=True)
def chain_frames(q, chain, parent, R_local, p_local, joint_col, q0, axis, anchor, R, p):  # type: ignore[no-untyped-def]
    """`body_frames` for the bodies of ``chain`` only (parents first; the world body 0 set)."""
    _world_frame(R, p)
    for n in range(chain.shape[0]):
        body_frame(chain[n], q, parent, R_local, p_local, joint_col, q0, axis, anchor, R, p)


@njit(cache=True)
def rotvec(R):  # type: ignore[no-untyped-def]
    """Rotation vector of R [3, 3] through the quaternion (Shepperd), angle in [0, pi]: the
    compiled `fpte.robot.rotations.rotation_vector` (and `rotation_vector_torch`)."""
    m00, m11, m22 = R[0, 0], R[1, 1], R[2, 2]
    tr = m00 + m11 + m22
    r21, r12, r02, r20, r10, r01 = R[2, 1], R[1, 2], R[0, 2], R[2, 0], R[1, 0], R[0, 1]
    best, choice = tr, 0
    if m00 > best:
        best, choice = m00, 1
    if m11 > best:
        best, choice = m11, 2
    if m22 > best:
        choice = 3
    if choice == 0:
        w, x, y, z = 1 + tr, r21 - r12, r02 - r20, r10 - r01
    elif choice == 1:
        w, x, y, z = r21 - r12, 1 + m00 - m11 - m22, r01 + r10, r02 + r20
    elif choice == 2:
        w, x, y, z = r02 - r20, r01 + r10, 1 - m00 + m11 - m22, r12 + r21
    else:
        w, x, y, z = r10 - r01, r02 + r20, r12 + r21, 1 - m00 - m11 + m22
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    s = np.sqrt(x * x + y * y + z * z)
    angle = 2.0 * np.arctan2(s, w)
    scale = angle / max(s, 1e-7) if s > 1e-7 else 2.0 / max(w, 1e-7)
    return x * scale, y * scale, z * scale


@njit(cache=True)
def cholesky_solve(M, f, L, out):  # type: ignore[no-untyped-def]
    """out = M^-1 f for a symmetric positive definite M (L: scratch)."""
    n = M.shape[0]
    for i in range(n):
        for j in range(i + 1):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = np.sqrt(max(s, 1e-300))
            else:
                L[i, j] = s / L[j, j]
    for i in range(n):
        s = f[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, n):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]


@njit(cache=True)
def sphere_centers(R, p, sphere_body, sphere_local, x):  # type: ignore[no-untyped-def]
    """Fill x [S, 3] with the world centres of the collision spheres."""
    for s in range(sphere_body.shape[0]):
        b = sphere_body[s]
        l0, l1, l2 = sphere_local[s, 0], sphere_local[s, 1], sphere_local[s, 2]  # loaded once
        x0 = p[b, 0] + R[b, 0, 0] * l0 + R[b, 0, 1] * l1 + R[b, 0, 2] * l2
        x1 = p[b, 1] + R[b, 1, 0] * l0 + R[b, 1, 1] * l1 + R[b, 1, 2] * l2
        x2 = p[b, 2] + R[b, 2, 0] * l0 + R[b, 2, 1] * l1 + R[b, 2, 2] * l2
        x[s, 0], x[s, 1], x[s, 2] = x0, x1, x2


@njit(cache=True)
def joint_frames(R, p, joint_col, axis, anchor, n_joints, ax_w, p_w):  # type: ignore[no-untyped-def]
    """Fill ax_w [J, 3] and p_w [J, 3] with every hinge's world axis and anchor."""
    for b in range(joint_col.shape[0]):
        c = joint_col[b]
        if c < 0:
            continue
        for i in range(3):
            ax_w[c, i] = R[b, i, 0] * axis[b, 0] + R[b, i, 1] * axis[b, 1] + R[b, i, 2] * axis[b, 2]
            p_w[c, i] = (
                p[b, i] + R[b, i, 0] * anchor[b, 0] + R[b, i, 1] * anchor[b, 1] + R[b, i, 2] * anchor[b, 2]
            )


@njit(cache=True)
def palm_jacobians(
    qs, parent, R_local, p_local, joint_col, q0, axis, anchor, moves, n_moves, palm_body, palm_p, jac
):  # type: ignore[no-untyped-def]  # noqa: E501
    """Fill jac [B, 6, J] with the palm site's Jacobian ``[translational; rotational]`` at each
    of qs [B, J]: for every hinge c that moves the palm, ``axis_c x (x_palm - anchor_c)`` and
    ``axis_c`` (what ``mj_jacSite`` gives for hinge joints); zero elsewhere."""
    B, nJ = qs.shape
    nb = parent.shape[0]
    R = np.empty((nb, 3, 3))
    p = np.empty((nb, 3))
    ax_w = np.empty((nJ, 3))
    p_w = np.empty((nJ, 3))
    b = palm_body
    for k in range(B):
        body_frames(qs[k], parent, R_local, p_local, joint_col, q0, axis, anchor, R, p)
        joint_frames(R, p, joint_col, axis, anchor, nJ, ax_w, p_w)
        x0 = p[b, 0] + R[b, 0, 0] * palm_p[0] + R[b, 0, 1] * palm_p[1] + R[b, 0, 2] * palm_p[2]
        x1 = p[b, 1] + R[b, 1, 0] * palm_p[0] + R[b, 1, 1] * palm_p[1] + R[b, 1, 2] * palm_p[2]
        x2 = p[b, 2] + R[b, 2, 0] * palm_p[0] + R[b, 2, 1] * palm_p[1] + R[b, 2, 2] * palm_p[2]
        for i in range(6):
            for c in range(nJ):
                jac[k, i, c] = 0.0
        for m in range(n_moves[b]):
            c = moves[b, m]
            a0, a1, a2 = ax_w[c, 0], ax_w[c, 1], ax_w[c, 2]
            r0, r1, r2 = x0 - p_w[c, 0], x1 - p_w[c, 1], x2 - p_w[c, 2]
            jac[k, 0, c] = a1 * r2 - a2 * r1
            jac[k, 1, c] = a2 * r0 - a0 * r2
            jac[k, 2, c] = a0 * r1 - a1 * r0
            jac[k, 3, c] = a0
            jac[k, 4, c] = a1
            jac[k, 5, c] = a2


@njit(cache=True, inline="always")
def palm_frame(R, p, palm_body, palm_R, palm_p, out):  # type: ignore[no-untyped-def]
    """Fill out[:3, :3] and out[:3, 3] (out [4, 4] or larger) with T_world_palm from the body
    frames R [nb, 3, 3], p [nb, 3]."""
    b = palm_body
    for i in range(3):
        out[i, 3] = p[b, i] + R[b, i, 0] * palm_p[0] + R[b, i, 1] * palm_p[1] + R[b, i, 2] * palm_p[2]
        for j in range(3):
            out[i, j] = R[b, i, 0] * palm_R[0, j] + R[b, i, 1] * palm_R[1, j] + R[b, i, 2] * palm_R[2, j]


@njit(cache=True)
def palm_poses(qs, parent, R_local, p_local, joint_col, q0, axis, anchor, palm_body, palm_R, palm_p, out):  # type: ignore[no-untyped-def]  # noqa: E501
    """Fill out [B, 4, 4] with T_world_palm at each of qs [B, J]."""
    nb = parent.shape[0]
    R = np.empty((nb, 3, 3))
    p = np.empty((nb, 3))
    for k in range(qs.shape[0]):
        body_frames(qs[k], parent, R_local, p_local, joint_col, q0, axis, anchor, R, p)
        palm_frame(R, p, palm_body, palm_R, palm_p, out[k])
        out[k, 3, 0], out[k, 3, 1], out[k, 3, 2], out[k, 3, 3] = 0.0, 0.0, 0.0, 1.0

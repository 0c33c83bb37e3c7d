"""Rotations and quaternions: the one place fpte states their conventions and formulas.

* **Quaternions are scalar-first, ``wxyz``**, as in MuJoCo (``data.xquat``, ``model.body_quat``).
  :func:`matrix_to_quat_wxyz` returns the canonical sign: ``w >= 0``; where ``w == 0`` exactly
  (180-degree rotations) the first non-zero of ``x, y, z`` is made positive.
* Rotation matrices act on column vectors; their columns are the axes of the child frame
  expressed in the parent frame. ``quat_mul(a, b)`` is the rotation ``a`` after ``b``
  (``R(a) @ R(b)``).
* A rotation vector (axis-angle, the SO(3) log) is ``angle * axis`` with ``angle in [0, pi]``.
* :func:`pose_error` is the error every IK in fpte minimises: the world-frame position
  difference and the rotation vector of ``R_goal R_cur^T``.

Every function here is numpy (`rotation_vector_torch`: torch, imported on first use) and
batched over leading dimensions ``...`` unless it says otherwise. `fpte.grasp.frames`
(transforms) builds on this module and re-exports its quaternion functions.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from fpte.errors import NonFiniteError, ShapeError

if TYPE_CHECKING:
    import torch

__all__ = [
    "ROTATION_ATOL",
    "QUAT_NORM_ATOL",
    "as_rotation",
    "as_trailing",
    "geodesic_angle",
    "is_rotation",
    "matrix_to_quat_wxyz",
    "mj_matrix_quat",
    "mj_quat_matrix",
    "pose_error",
    "quat_from_axis_angle",
    "quat_from_rpy",
    "quat_mul",
    "quat_wxyz_to_matrix",
    "rotation_vector",
    "rotation_vector_torch",
    "skew",
]

ROTATION_ATOL: float = 1e-5
"""Default tolerance on ``|R^T R - I|`` and ``|det R - 1|`` (loose enough for float32 inputs)."""

QUAT_NORM_ATOL: float = 1e-5
"""Default tolerance on ``| |q| - 1 |`` of a quaternion taken as a unit quaternion."""


# ---------------------------------------------------------------------------- validation
def as_trailing(x: npt.ArrayLike, tail: Sequence[int], name: str) -> np.ndarray:
    """Return ``x`` as a finite float64 array of shape ``[..., *tail]`` or raise."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name}: cannot convert to a float64 array ({exc})") from exc
    k = len(tail)
    if arr.ndim < k or tuple(arr.shape[arr.ndim - k :]) != tuple(tail):
        want = "(..., " + ", ".join(str(t) for t in tail) + ")"
        raise ShapeError(f"{name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(arr.size - np.count_nonzero(np.isfinite(arr)))
        raise NonFiniteError(f"{name}: {bad} of {arr.size} values are NaN or infinite")
    return arr


def _rotation_defects(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-matrix ``max|R^T R - I|`` and ``|det R - 1|`` over the leading dims."""
    gram = np.swapaxes(R, -1, -2) @ R
    ortho = np.max(np.abs(gram - np.eye(3)), axis=(-2, -1))
    det = np.abs(np.linalg.det(R) - 1.0)
    return ortho, det


def is_rotation(R: npt.ArrayLike, atol: float = ROTATION_ATOL) -> np.ndarray:
    """Whether each ``R[..., 3, 3]`` is a proper rotation: ``R^T R = I`` and ``det R = +1``.

    Returns a bool array of shape ``[...]`` (a 0-d array for a single matrix). Entries that are
    not finite are reported as not rotations. Raises :class:`ShapeError` on a wrong shape.
    """
    try:
        arr = np.asarray(R, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"R: cannot convert to a float64 array ({exc})") from exc
    if arr.ndim < 2 or arr.shape[-2:] != (3, 3):
        raise ShapeError(f"R: expected shape (..., 3, 3), got {arr.shape}")
    finite = np.all(np.isfinite(arr), axis=(-2, -1))
    safe = np.where(finite[..., None, None], arr, np.eye(3))
    ortho, det = _rotation_defects(safe)
    return np.asarray(finite & (ortho <= atol) & (det <= atol))


def as_rotation(R: npt.ArrayLike, name: str = "R", atol: float = ROTATION_ATOL) -> np.ndarray:
    """Return ``R[..., 3, 3]`` as float64 after checking it is finite and a proper rotation.

    Raises :class:`ShapeError` for a wrong shape or a matrix that is not orthonormal with
    determinant +1 (the message gives the worst defect), :class:`NonFiniteError` for NaN/inf.
    """
    arr = as_trailing(R, (3, 3), name)
    ortho, det = _rotation_defects(arr)
    bad = (ortho > atol) | (det > atol)
    if np.any(bad):
        n_bad = int(np.count_nonzero(bad))
        raise ShapeError(
            f"{name}: {n_bad} of {bad.size} matrices are not proper rotations "
            f"(max |R^T R - I| = {float(np.max(ortho)):.3g}, max |det R - 1| = "
            f"{float(np.max(det)):.3g}, tolerance {atol:g}); re-orthonormalize them "
            "(e.g. matrix_from_rotation_6d) or check the frame convention"
        )
    return arr


# ---------------------------------------------------------------------------- quaternions
def quat_wxyz_to_matrix(
    quat_wxyz: npt.ArrayLike, atol: float = QUAT_NORM_ATOL, normalize: bool = True
) -> np.ndarray:
    """Rotation matrices ``[..., 3, 3]`` from unit quaternions ``[..., 4]`` ordered ``w, x, y, z``.

    A quaternion whose norm differs from 1 by more than ``atol`` is rejected
    (:class:`ShapeError`); within tolerance it is normalized first (unless ``normalize`` is
    False: the caller has normalized it already).
    """
    q = as_trailing(quat_wxyz, (4,), "quat_wxyz")
    norm = np.linalg.norm(q, axis=-1)
    if np.any(np.abs(norm - 1.0) > atol):
        raise ShapeError(
            f"quat_wxyz: expected unit quaternions (wxyz), norms range "
            f"[{float(np.min(norm)):.6g}, {float(np.max(norm)):.6g}]; normalize them first"
        )
    if normalize:
        q = q / norm[..., None]
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[..., 0, 1] = 2.0 * (x * y - w * z)
    R[..., 0, 2] = 2.0 * (x * z + w * y)
    R[..., 1, 0] = 2.0 * (x * y + w * z)
    R[..., 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[..., 1, 2] = 2.0 * (y * z - w * x)
    R[..., 2, 0] = 2.0 * (x * z - w * y)
    R[..., 2, 1] = 2.0 * (y * z + w * x)
    R[..., 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R


def _canonical_sign(q: np.ndarray) -> np.ndarray:
    """Flip ``q[..., 4]`` so its first component above a tiny tolerance is positive."""
    sign = np.zeros(q.shape[:-1])
    for i in range(4):
        undecided = sign == 0.0
        decide = undecided & (np.abs(q[..., i]) > 1e-12)
        sign = np.where(decide, np.sign(q[..., i]), sign)
    sign = np.where(sign == 0.0, 1.0, sign)
    return q * sign[..., None]


def matrix_to_quat_unchecked(R: np.ndarray) -> np.ndarray:
    """Canonical unit quaternions of rotations ``R[..., 3, 3]`` that are not validated.

    Shepperd's method: pick, per matrix, the largest of ``4w^2, 4x^2, 4y^2, 4z^2``.
    """
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    trace = m00 + m11 + m22
    cand = np.stack([trace, m00, m11, m22], axis=-1)
    choice = np.argmax(cand, axis=-1)
    # Each case computes 4*c*q with c the chosen (largest) component; then divide by its norm.
    q_w = np.stack(
        [1.0 + trace, R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    q_x = np.stack(
        [
            R[..., 2, 1] - R[..., 1, 2],
            1.0 + m00 - m11 - m22,
            R[..., 0, 1] + R[..., 1, 0],
            R[..., 0, 2] + R[..., 2, 0],
        ],
        axis=-1,
    )
    q_y = np.stack(
        [
            R[..., 0, 2] - R[..., 2, 0],
            R[..., 0, 1] + R[..., 1, 0],
            1.0 - m00 + m11 - m22,
            R[..., 1, 2] + R[..., 2, 1],
        ],
        axis=-1,
    )
    q_z = np.stack(
        [
            R[..., 1, 0] - R[..., 0, 1],
            R[..., 0, 2] + R[..., 2, 0],
            R[..., 1, 2] + R[..., 2, 1],
            1.0 - m00 - m11 + m22,
        ],
        axis=-1,
    )
    all_q = np.stack([q_w, q_x, q_y, q_z], axis=-2)  # [..., 4 cases, 4 comps]
    q = np.take_along_axis(all_q, choice[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return _canonical_sign(q)


def matrix_to_quat_wxyz(R: npt.ArrayLike, atol: float = ROTATION_ATOL) -> np.ndarray:
    """Unit quaternions ``[..., 4]`` (``w, x, y, z``, canonical ``w >= 0``) from rotations."""
    return matrix_to_quat_unchecked(as_rotation(R, "R", atol=atol))


def quat_mul(a: npt.ArrayLike, b: npt.ArrayLike) -> np.ndarray:
    """Hamilton product ``a * b`` of wxyz quaternions ``[..., 4]`` (the rotation ``a`` after ``b``)."""
    qa, qb = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    w1, x1, y1, z1 = qa[..., 0], qa[..., 1], qa[..., 2], qa[..., 3]
    w2, x2, y2, z2 = qb[..., 0], qb[..., 1], qb[..., 2], qb[..., 3]
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def quat_from_axis_angle(axis: npt.ArrayLike, angle: npt.ArrayLike) -> np.ndarray:
    """wxyz quaternions ``[..., 4]`` of rotations by ``angle [...]`` (rad) about ``axis [..., 3]``
    (normalized here; a zero axis raises :class:`ShapeError`)."""
    a = np.asarray(axis, dtype=np.float64)
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise ShapeError("axis: zero rotation axis")
    a = a / n
    half = np.asarray(angle, dtype=np.float64)[..., None] / 2.0
    return np.concatenate([np.cos(half), a * np.sin(half) + 0.0], axis=-1)  # + 0.0: no -0.0


def quat_from_rpy(rpy: npt.ArrayLike) -> np.ndarray:
    """URDF-style fixed-axis roll-pitch-yaw ``[..., 3]`` (rad; ``R = Rz(yaw) Ry(pitch) Rx(roll)``)
    -> wxyz quaternions ``[..., 4]``."""
    r = np.asarray(rpy, dtype=np.float64)
    xyzw = Rotation.from_euler("xyz", r.reshape(-1, 3)).as_quat()
    return np.roll(xyzw, 1, axis=-1).reshape(*r.shape[:-1], 4)


def mj_quat_matrix(quat_wxyz: npt.ArrayLike) -> np.ndarray:
    """One wxyz quaternion [4] as MuJoCo itself turns it into a matrix [3, 3] (``mju_quat2Mat``,
    normalizing), for code that must round exactly like ``mj_kinematics`` (model quaternions)."""
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat_wxyz, dtype=np.float64))
    return out.reshape(3, 3)


def mj_matrix_quat(R: npt.ArrayLike) -> np.ndarray:
    """One rotation matrix [3, 3] as MuJoCo turns it into a wxyz quaternion [4]
    (``mju_mat2Quat``), for poses written into a MuJoCo model (a camera, the robot base)."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, dtype=np.float64).flatten())
    return q


# ---------------------------------------------------------------------------- SO(3)
def skew(v: npt.ArrayLike) -> np.ndarray:
    """Cross-product matrices ``[..., 3, 3]`` of ``v [..., 3]``: ``skew(v) @ x = v x x``."""
    a = np.asarray(v, dtype=np.float64)
    K = np.zeros((*a.shape[:-1], 3, 3))
    K[..., 0, 1], K[..., 0, 2] = -a[..., 2], a[..., 1]
    K[..., 1, 0], K[..., 1, 2] = a[..., 2], -a[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -a[..., 1], a[..., 0]
    return K


def rotation_vector(R: npt.ArrayLike) -> np.ndarray:
    """The SO(3) log: rotation vectors ``[..., 3]`` (``angle * axis``, ``angle in [0, pi]``) of
    rotations ``R [..., 3, 3]`` (not validated; scipy's ``as_rotvec``, exact at the identity
    and robust at 180 degrees)."""
    arr = np.asarray(R, dtype=np.float64)
    rv = Rotation.from_matrix(arr.reshape(-1, 3, 3)).as_rotvec()
    return np.asarray(rv.reshape(*arr.shape[:-2], 3))


def rotation_vector_torch(R: torch.Tensor) -> torch.Tensor:
    """`rotation_vector` on tensors (differentiable; the fabrics planner's task error):
    rotation vectors [..., 3] (angle * axis, angle in [0, pi]) of rotations R [..., 3, 3].

    Through the quaternion (Shepperd's choice of the largest component), so it is accurate
    near 0 and near pi."""
    import torch

    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    r21, r12 = R[..., 2, 1], R[..., 1, 2]
    r02, r20 = R[..., 0, 2], R[..., 2, 0]
    r10, r01 = R[..., 1, 0], R[..., 0, 1]
    cands = torch.stack(
        [
            torch.stack([1 + tr, r21 - r12, r02 - r20, r10 - r01], -1),
            torch.stack([r21 - r12, 1 + m00 - m11 - m22, r01 + r10, r02 + r20], -1),
            torch.stack([r02 - r20, r01 + r10, 1 - m00 + m11 - m22, r12 + r21], -1),
            torch.stack([r10 - r01, r02 + r20, r12 + r21, 1 - m00 - m11 + m22], -1),
        ],
        -2,
    )  # [..., 4 cases, 4 components], each case = 4 c q for its largest component c
    choice = torch.stack([tr, m00, m11, m22], -1).argmax(-1)
    quat = torch.gather(cands, -2, choice[..., None, None].expand(*choice.shape, 1, 4))[..., 0, :]
    quat = quat / quat.norm(dim=-1, keepdim=True)
    quat = torch.where(quat[..., :1] < 0, -quat, quat)
    w, v = quat[..., 0], quat[..., 1:]
    s = v.norm(dim=-1)
    angle = 2 * torch.atan2(s, w)
    scale = torch.where(s > 1e-7, angle / s.clamp(min=1e-7), 2.0 / w.clamp(min=1e-7))
    return v * scale[..., None]


def geodesic_angle(R_a: npt.ArrayLike, R_b: npt.ArrayLike) -> np.ndarray:
    """The angle [...] (rad, in [0, pi]) of the rotation between ``R_a`` and ``R_b`` [..., 3, 3]
    (not validated; broadcast), from the trace: ``arccos((tr(R_a^T R_b) - 1) / 2)``."""
    A, B = np.asarray(R_a, dtype=np.float64), np.asarray(R_b, dtype=np.float64)
    cos = (np.einsum("...ab,...ab->...", A, B) - 1.0) / 2.0
    return np.asarray(np.arccos(np.clip(cos, -1.0, 1.0)))


def pose_error(Ts_cur: np.ndarray, Ts_goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-frame position error ``[..., 3]`` (goal - current) and rotation vector ``[..., 3]``
    of ``R_goal R_cur^T`` (the rotation taking the current frame to the goal, world axes) of
    transforms ``[..., 4, 4]``. Their norms are the position error and the geodesic angle."""
    dp = Ts_goal[..., :3, 3] - Ts_cur[..., :3, 3]
    R_err = Ts_goal[..., :3, :3] @ np.swapaxes(Ts_cur[..., :3, :3], -1, -2)
    return dp, rotation_vector(R_err)

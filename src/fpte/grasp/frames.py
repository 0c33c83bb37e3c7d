"""Rigid transforms and rotation conventions: the one place fpte states them.

Conventions (every other module follows these):

* **Quaternions are scalar-first, ``wxyz``**, as in MuJoCo; the quaternion and rotation
  formulas live in :mod:`fpte.robot.rotations` (re-exported here: ``quat_wxyz_to_matrix``,
  ``matrix_to_quat_wxyz``, ``is_rotation``, ``as_rotation``).
* A transform ``T_a_b`` is a homogeneous ``4x4`` matrix that maps points expressed in frame ``b``
  to frame ``a``: ``p_a = T_a_b @ p_b``. Hence ``compose(T_a_b, T_b_c) = T_a_c``.
* Rotation matrices act on column vectors; their columns are the axes of the child frame
  expressed in the parent frame.
* The 6D rotation representation is the first two columns of ``R`` stacked column after column:
  ``[R00, R10, R20, R01, R11, R21]``.

All functions are pure numpy, batched over any leading dimensions ``...`` (``()`` included),
validate their inputs and raise :mod:`fpte.errors` exceptions with a message.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from fpte.errors import ShapeError
from fpte.robot.rotations import (
    ROTATION_ATOL,
    as_rotation,
    is_rotation,
    matrix_to_quat_unchecked,
    matrix_to_quat_wxyz,
    quat_wxyz_to_matrix,
)
from fpte.robot.rotations import as_trailing as _as_trailing

__all__ = [
    "ROTATION_ATOL",
    "as_rotation",
    "as_transform",
    "compose",
    "invert_transform",
    "is_rotation",
    "make_transform",
    "matrix_from_rotation_6d",
    "matrix_to_quat_wxyz",
    "position_error",
    "quat_wxyz_to_matrix",
    "rotation_6d_from_matrix",
    "rotation_error_per_axis_deg",
    "transform_points",
]

_DEGENERATE_NORM: float = 1e-9


def as_transform(T: npt.ArrayLike, name: str = "T", atol: float = ROTATION_ATOL) -> np.ndarray:
    """Return ``T[..., 4, 4]`` as float64 after checking it is a rigid homogeneous transform.

    The bottom row must be ``[0, 0, 0, 1]`` and the upper-left block a proper rotation.
    """
    arr = _as_trailing(T, (4, 4), name)
    bottom = arr[..., 3, :]
    if np.any(np.abs(bottom - np.array([0.0, 0.0, 0.0, 1.0])) > atol):
        raise ShapeError(
            f"{name}: bottom row of a homogeneous transform must be [0, 0, 0, 1], "
            f"max deviation {float(np.max(np.abs(bottom - [0.0, 0.0, 0.0, 1.0]))):.3g}"
        )
    as_rotation(arr[..., :3, :3], name=f"{name}[..., :3, :3]", atol=atol)
    return arr


def make_transform(pos: npt.ArrayLike, rotmat: npt.ArrayLike) -> np.ndarray:
    """Build ``T[..., 4, 4]`` from ``pos[..., 3]`` and ``rotmat[..., 3, 3]``.

    The leading dims of ``pos`` and ``rotmat`` broadcast against each other.
    """
    p = _as_trailing(pos, (3,), "pos")
    R = as_rotation(rotmat, "rotmat")
    try:
        batch = np.broadcast_shapes(p.shape[:-1], R.shape[:-2])
    except ValueError as exc:
        raise ShapeError(
            f"pos {p.shape} and rotmat {R.shape} have leading dims that do not broadcast"
        ) from exc
    T = np.zeros((*batch, 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def invert_transform(T_a_b: npt.ArrayLike) -> np.ndarray:
    """Return ``T_b_a[..., 4, 4]``, the inverse of a rigid ``T_a_b`` (``R^T``, ``-R^T p``)."""
    T = as_transform(T_a_b, "T_a_b")
    R_t = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = R_t
    out[..., :3, 3] = -(R_t @ T[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def compose(T_a_b: npt.ArrayLike, T_b_c: npt.ArrayLike) -> np.ndarray:
    """Return ``T_a_c = T_a_b @ T_b_c``; leading dims broadcast."""
    A = as_transform(T_a_b, "T_a_b")
    B = as_transform(T_b_c, "T_b_c")
    try:
        return np.asarray(A @ B)
    except ValueError as exc:
        raise ShapeError(
            f"T_a_b {A.shape} and T_b_c {B.shape} have leading dims that do not broadcast"
        ) from exc


def transform_points(T_a_b: npt.ArrayLike, pts_b: npt.ArrayLike) -> np.ndarray:
    """Map ``pts_b[..., N, 3]`` (frame ``b``) to frame ``a`` with ``T_a_b[..., 4, 4]``.

    The leading dims of ``T_a_b`` broadcast against those of ``pts_b`` (without ``N``); a single
    ``T_a_b[4, 4]`` applies to every cloud. Returns ``pts_a[..., N, 3]``.
    """
    T = as_transform(T_a_b, "T_a_b")
    pts = _as_trailing(pts_b, (3,), "pts_b")
    if pts.ndim < 2:
        raise ShapeError(f"pts_b: expected shape (..., N, 3), got {pts.shape}")
    R = T[..., :3, :3]
    p = T[..., None, :3, 3]
    try:
        return np.asarray(pts @ np.swapaxes(R, -1, -2) + p)
    except ValueError as exc:
        raise ShapeError(
            f"T_a_b {T.shape} and pts_b {pts.shape} have leading dims that do not broadcast"
        ) from exc


def rotation_6d_from_matrix(R: npt.ArrayLike, atol: float = ROTATION_ATOL) -> np.ndarray:
    """6D representation ``[..., 6]``: the first two columns of ``R``, column after column."""
    arr = as_rotation(R, "R", atol=atol)
    return np.concatenate([arr[..., :, 0], arr[..., :, 1]], axis=-1)


def matrix_from_rotation_6d(r6: npt.ArrayLike) -> np.ndarray:
    """Rotation matrices ``[..., 3, 3]`` from 6D vectors ``[..., 6]`` by Gram-Schmidt.

    ``a1 = r6[..., :3]`` and ``a2 = r6[..., 3:]`` need not be unit or orthogonal:
    ``b1 = a1/|a1|``, ``b2 = normalize(a2 - (b1.a2) b1)``, ``b3 = b1 x b2``, ``R = [b1 b2 b3]``.
    For the output of :func:`rotation_6d_from_matrix` this returns the original matrix.
    Raises :class:`ShapeError` where ``a1`` is zero or ``a2`` is parallel to it.
    """
    v = _as_trailing(r6, (6,), "r6")
    a1, a2 = v[..., :3], v[..., 3:]
    n1 = np.linalg.norm(a1, axis=-1, keepdims=True)
    if np.any(n1 < _DEGENERATE_NORM):
        raise ShapeError("r6: first column is (near) zero; cannot build a rotation")
    b1 = a1 / n1
    u2 = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    n2 = np.linalg.norm(u2, axis=-1, keepdims=True)
    if np.any(n2 < _DEGENERATE_NORM):
        raise ShapeError("r6: second column is (near) zero or parallel to the first; cannot build a rotation")
    b2 = u2 / n2
    b3 = np.cross(b1, b2)
    return np.stack([b1, b2, b3], axis=-1)


def rotation_error_per_axis_deg(R_a: npt.ArrayLike, R_b: npt.ArrayLike) -> np.ndarray:
    """Absolute per-axis angle, in degrees, of the rotation taking ``R_a`` to ``R_b``.

    Precisely: with the relative rotation ``R_a_b = R_a^T R_b`` (``R_b`` expressed in frame
    ``a``), let ``r = angle * axis`` be its rotation vector (log map, ``angle in [0, 180]``
    degrees, the axis expressed in frame ``a``). The result is ``|r|`` component-wise in degrees,
    shape ``[..., 3]`` = ``[|r_x|, |r_y|, |r_z|]``. For a rotation about a single axis of frame
    ``a`` this is exactly that angle on that axis (10 degrees about ``x`` gives ``[10, 0, 0]``);
    for small errors the components match roll/pitch/yaw differences to first order. It is not
    an Euler-angle decomposition. The components' Euclidean norm is the geodesic angle.
    This is the quantity a "within D degrees per axis" reach test compares against D.
    Leading dims of ``R_a`` and ``R_b`` broadcast.
    """
    A = as_rotation(R_a, "R_a")
    B = as_rotation(R_b, "R_b")
    try:
        R_rel = np.swapaxes(A, -1, -2) @ B
    except ValueError as exc:
        raise ShapeError(f"R_a {A.shape} and R_b {B.shape} have leading dims that do not broadcast") from exc
    q = matrix_to_quat_unchecked(R_rel)
    # Using |w| picks the shorter of q, -q (angle <= 180); the final abs() makes the sign of
    # the vector part irrelevant.
    w = np.abs(q[..., 0])
    vec = q[..., 1:]
    s = np.linalg.norm(vec, axis=-1)
    angle = 2.0 * np.arctan2(s, w)
    # angle / s -> 2 / w as s -> 0 (w -> 1); avoids 0/0 at the identity.
    safe_s = np.where(s > 1e-12, s, 1.0)
    scale = np.where(s > 1e-12, angle / safe_s, 2.0 / np.maximum(w, 1e-12))
    rotvec = vec * scale[..., None]
    return np.asarray(np.degrees(np.abs(rotvec)))


def position_error(T_a: npt.ArrayLike, T_b: npt.ArrayLike) -> np.ndarray:
    """Euclidean distance ``[...]`` between the origins of ``T_a`` and ``T_b`` (same units)."""
    A = as_transform(T_a, "T_a")
    B = as_transform(T_b, "T_b")
    try:
        diff = A[..., :3, 3] - B[..., :3, 3]
    except ValueError as exc:
        raise ShapeError(f"T_a {A.shape} and T_b {B.shape} have leading dims that do not broadcast") from exc
    return np.asarray(np.linalg.norm(diff, axis=-1))

"""Grasps and the frame conventions they are expressed in (quaternions are wxyz)."""

from fpte.grasp.frames import (
    ROTATION_ATOL,
    as_rotation,
    as_transform,
    compose,
    invert_transform,
    is_rotation,
    make_transform,
    matrix_from_rotation_6d,
    matrix_to_quat_wxyz,
    position_error,
    quat_wxyz_to_matrix,
    rotation_6d_from_matrix,
    rotation_error_per_axis_deg,
    transform_points,
)
from fpte.grasp.grasp import Grasps

__all__ = [
    "ROTATION_ATOL",
    "Grasps",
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

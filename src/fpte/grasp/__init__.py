"""Grasps and the frame conventions they are expressed in (quaternions are wxyz)."""

from fpte.grasp.config import HeuristicConfig, SplitConfig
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
from fpte.grasp.geometry import ConvexRegion, estimate_normals
from fpte.grasp.grasp import Grasps
from fpte.grasp.heuristic import HeuristicProposals, propose_grasps, propose_grasps_detailed
from fpte.robot.hand import HandKinematics, fingertip_ik

__all__ = [
    "ROTATION_ATOL",
    "ConvexRegion",
    "Grasps",
    "HandKinematics",
    "HeuristicConfig",
    "HeuristicProposals",
    "SplitConfig",
    "as_rotation",
    "as_transform",
    "compose",
    "estimate_normals",
    "fingertip_ik",
    "invert_transform",
    "is_rotation",
    "make_transform",
    "matrix_from_rotation_6d",
    "matrix_to_quat_wxyz",
    "position_error",
    "propose_grasps",
    "propose_grasps_detailed",
    "quat_wxyz_to_matrix",
    "rotation_6d_from_matrix",
    "rotation_error_per_axis_deg",
    "transform_points",
]

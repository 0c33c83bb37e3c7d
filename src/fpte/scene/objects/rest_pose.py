"""How a user's mesh is stood on the table: as given when it stands, else on its most likely face.

A mesh comes in whatever orientation its author saved it in. Household scans are usually
upright and stand as given, but a capsule saved along z stands on a point and topples, and the
placement check (`PlacementConfig`) then refuses every placement of it. `rest_rotation` keeps
the given orientation when the mesh stands on it statically with some reserve (the smallest
angle it must be tipped by before its centre of mass passes an edge of its support polygon is
at least ``min_tip_deg``), and otherwise turns the mesh onto the stable pose on a plane with
the largest such reserve (the candidates are trimesh's `compute_stable_poses` over the convex
hull's faces; an ellipsoid then lies on its flat side, not on the facet a drop most often
ends on, from which it rolls). Frames: the mesh's own frame in, a rotation R_new_old [3, 3] out.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from fpte.errors import ConfigError

RestPose = Literal["auto", "as_given", "stable"]
REST_POSES: tuple[str, ...] = ("auto", "as_given", "stable")

# hull vertices within this share of the mesh's extent above its lowest point touch the table
_SUPPORT_TOL_FRAC = 0.005


def tip_angle_deg(vertices: np.ndarray, center_mass: np.ndarray) -> float:
    """The smallest tip (degrees) that brings the centre of mass over an edge of the support
    polygon, for the vertices [V, 3] resting on z = min z as given; 0 when they do not stand (a
    point or line of support, or the centre of mass outside the polygon)."""
    v = np.asarray(vertices, dtype=np.float64)
    extent = float(np.ptp(v, axis=0).max())
    z0 = float(v[:, 2].min())
    foot = v[v[:, 2] <= z0 + _SUPPORT_TOL_FRAC * extent, :2]
    height = float(center_mass[2]) - z0
    if len(foot) < 3 or not height > 0.0:
        return 0.0
    try:
        poly = ConvexHull(foot)
    except QhullError:  # collinear support: a line
        return 0.0
    # equations: n . x + b <= 0 inside, n unit -> -(n . c + b) is the distance to each edge
    dist = -(poly.equations[:, :2] @ np.asarray(center_mass[:2]) + poly.equations[:, 2])
    d = float(dist.min())
    return math.degrees(math.atan2(d, height)) if d > 0.0 else 0.0


def rest_rotation(
    hull: trimesh.Trimesh,
    center_mass: np.ndarray,
    mode: RestPose = "auto",
    min_tip_deg: float = 8.0,
) -> np.ndarray:
    """R_new_old [3, 3]: the rotation that stands the mesh (see the module doc).

    ``mode`` 'as_given' -> identity; 'stable' -> the stable pose with the largest tip reserve;
    'auto' -> the identity when the mesh stands as given with a tip reserve of ``min_tip_deg``,
    else 'stable'.
    """
    if mode not in REST_POSES:
        raise ConfigError(f"rest_pose {mode!r} is not one of {REST_POSES}")
    if not (math.isfinite(min_tip_deg) and 0.0 <= min_tip_deg < 90.0):
        raise ConfigError(f"min_tip_deg must lie in [0, 90), got {min_tip_deg}")
    v = np.asarray(hull.vertices, dtype=np.float64)
    c = np.asarray(center_mass, dtype=np.float64)
    if mode == "as_given" or (mode == "auto" and tip_angle_deg(v, c) >= min_tip_deg):
        return np.eye(3)
    transforms, _probs = trimesh.poses.compute_stable_poses(hull, center_mass=c)
    if len(transforms) == 0:  # not expected for a hull with volume; keep the mesh as it is
        return np.eye(3)
    Rs = np.asarray(transforms, dtype=np.float64)[:, :3, :3]  # most probable first
    tips = [tip_angle_deg(v @ R.T, R @ c) for R in Rs]
    return Rs[int(np.argmax(tips))]  # argmax keeps the most probable of equal reserves

"""Signed distances of primitive shapes, numpy side (float64): MuJoCo geoms in their own frame
and oriented boxes in the world.

The torch side of the same box distance is `fpte.planning.collision.box_signed_distance`
(the batched checkers and planners); the two agree to float precision (tested). Users: the
world model (a geom filled with spheres), the sampling planners' one-state checker
(`fpte.planning.rrt.StateChecker`) and the tests that measure against true objects.
"""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.spatial import ConvexHull

from fpte.errors import ConfigError

__all__ = ["box_signed_distance_np", "geom_signed_distance", "geom_signed_distance_world"]

_G = mujoco.mjtGeom


def _box_local(q: np.ndarray) -> np.ndarray:
    """Signed distance from |x| - half sizes, q [..., 3]."""
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def box_signed_distance_np(
    points: np.ndarray, centers: np.ndarray, rotations: np.ndarray, half_sizes: np.ndarray
) -> np.ndarray:
    """Exact signed distance of points [..., 3] to Nb oriented boxes (centres [Nb, 3],
    R_world_box [Nb, 3, 3], half sizes [Nb, 3]) -> [..., Nb]."""
    local = np.einsum("...ki,kij->...kj", points[..., None, :] - centers, rotations)
    return _box_local(np.abs(local) - half_sizes)


def geom_signed_distance(m: mujoco.MjModel, g: int, x: np.ndarray) -> np.ndarray:
    """Signed distance of points x [N, 3], given in the frame of geom ``g`` of model ``m``:
    exact for spheres, boxes, capsules and cylinders; a lower bound outside (and exact or
    lower inside) for ellipsoids; for a mesh, the distance to the planes of its convex hull
    (what MuJoCo collides), exact inside and a lower bound outside."""
    t, s = int(m.geom_type[g]), m.geom_size[g]
    if t == int(_G.mjGEOM_SPHERE):
        return np.linalg.norm(x, axis=1) - s[0]
    if t == int(_G.mjGEOM_BOX):
        return _box_local(np.abs(x) - s)
    if t == int(_G.mjGEOM_CAPSULE):
        z = np.clip(x[:, 2], -s[1], s[1])
        return np.linalg.norm(x - np.stack([0 * z, 0 * z, z], 1), axis=1) - s[0]
    if t == int(_G.mjGEOM_CYLINDER):
        return _box_local(np.stack([np.hypot(x[:, 0], x[:, 1]) - s[0], np.abs(x[:, 2]) - s[1]], 1))
    if t == int(_G.mjGEOM_ELLIPSOID):  # lower bound: the map x -> x/s contracts by 1/min(s)
        return (np.linalg.norm(x / s[:3], axis=1) - 1.0) * float(np.min(s[:3]))
    if t == int(_G.mjGEOM_MESH):  # MuJoCo collides a mesh by its convex hull
        mid = int(m.geom_dataid[g])
        a, n = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
        eq = ConvexHull(m.mesh_vert[a : a + n].astype(np.float64)).equations
        return (x @ eq[:, :3].T + eq[:, 3]).max(axis=1)
    raise ConfigError(f"geom {g}: type {t} has no signed distance here")


def geom_signed_distance_world(m: mujoco.MjModel, d: mujoco.MjData, g: int, x: np.ndarray) -> np.ndarray:
    """`geom_signed_distance` of world points x [N, 3] at the geom's pose in ``d``."""
    local = (x - d.geom_xpos[g]) @ d.geom_xmat[g].reshape(3, 3)
    return geom_signed_distance(m, g, local)

"""Triangle meshes of compiled MuJoCo geoms, for drawing (the viewer, saved decision files).

Every geom of a compiled model becomes a small triangle mesh in its own geom frame (primitives
are tessellated coarsely, mesh geoms use their compiled vertices); `geom_poses` reads where the
geoms are after `mj_kinematics`. Nothing here is a second description of the robot or the
scene: the geometry comes from the model that physics uses.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh

from fpte.errors import SceneError


@dataclass(frozen=True)
class TriangleMesh:
    vertices: np.ndarray  # [V, 3] float
    faces: np.ndarray  # [F, 3] int

    def transformed(self, T: np.ndarray) -> TriangleMesh:
        """The mesh with its vertices mapped by the 4x4 transform T."""
        return TriangleMesh(self.vertices @ T[:3, :3].T + T[:3, 3], self.faces)


def merge_meshes(meshes: Sequence[TriangleMesh]) -> TriangleMesh:
    """One mesh holding all of ``meshes`` (faces re-indexed)."""
    if not meshes:
        return TriangleMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return TriangleMesh(
        np.concatenate([m.vertices for m in meshes]),
        np.concatenate([m.faces + o for m, o in zip(meshes, offsets, strict=True)]).astype(np.int64),
    )


def _capsule(radius: float, half: float, sections: int) -> TriangleMesh:
    m = trimesh.creation.capsule(height=2 * half, radius=radius, count=[sections, max(3, sections // 2 - 1)])
    return TriangleMesh(np.asarray(m.vertices), np.asarray(m.faces))


def geom_mesh(model: mujoco.MjModel, g: int, sections: int = 16) -> TriangleMesh:
    """Geom ``g`` of ``model`` as a triangle mesh in the geom's frame (round primitives with
    ``sections`` segments around)."""
    t = int(model.geom_type[g])
    size = model.geom_size[g]
    G = mujoco.mjtGeom
    if t == int(G.mjGEOM_BOX):
        m = trimesh.creation.box(extents=2 * size)
    elif t == int(G.mjGEOM_SPHERE):
        m = trimesh.creation.icosphere(subdivisions=1 if sections >= 10 else 0, radius=float(size[0]))
    elif t == int(G.mjGEOM_ELLIPSOID):
        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        m.vertices = np.asarray(m.vertices) * size
    elif t == int(G.mjGEOM_CAPSULE):
        return _capsule(float(size[0]), float(size[1]), sections)
    elif t == int(G.mjGEOM_CYLINDER):
        m = trimesh.creation.cylinder(radius=float(size[0]), height=2 * float(size[1]), sections=sections)
    elif t == int(G.mjGEOM_MESH):
        mid = int(model.geom_dataid[g])
        v0, nv = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        f0, nf = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
        return TriangleMesh(
            np.asarray(model.mesh_vert[v0 : v0 + nv], dtype=float).copy(),
            np.asarray(model.mesh_face[f0 : f0 + nf], dtype=np.int64).copy(),
        )
    elif t == int(G.mjGEOM_PLANE):
        sx, sy = (float(size[0]) or 5.0), (float(size[1]) or 5.0)
        m = trimesh.creation.box(extents=[2 * sx, 2 * sy, 1e-3])
    else:
        raise SceneError(f"geom {g}: type {t} cannot be drawn (no triangle mesh for it)")
    return TriangleMesh(np.asarray(m.vertices, dtype=float), np.asarray(m.faces, dtype=np.int64))


def geom_poses(data: mujoco.MjData, geom_ids: Sequence[int] | np.ndarray) -> np.ndarray:
    """World poses [G, 4, 4] of ``geom_ids`` after mj_kinematics / mj_forward on ``data``."""
    ids = np.asarray(geom_ids, dtype=int)
    T = np.tile(np.eye(4), (len(ids), 1, 1))
    T[:, :3, :3] = data.geom_xmat[ids].reshape(-1, 3, 3)
    T[:, :3, 3] = data.geom_xpos[ids]
    return T


def geoms_world_mesh(
    model: mujoco.MjModel, data: mujoco.MjData, geom_ids: Sequence[int] | np.ndarray
) -> TriangleMesh:
    """The geoms ``geom_ids`` as one world-frame mesh, at the poses held in ``data``."""
    Ts = geom_poses(data, geom_ids)
    return merge_meshes([geom_mesh(model, int(g)).transformed(T) for g, T in zip(geom_ids, Ts, strict=True)])

"""`WorldModel`: what a planner knows about the world it must not hit.

Static geometry is a set of oriented boxes (table top and legs, obstacles, pedestal, and the
floor as a thick box just below z = 0); the objects are a set of spheres. The object spheres
come either from the simulator's own geoms (`from_scene(include_objects=True)`, an oracle) or
from observed point clouds (`with_object_cloud`, voxel-downsampled): the target's and every
other object's seen, which is what the paper's planners see ("all the detected objects and the
environment modeled as collisions"). All quantities are in the world frame, metres.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import numpy.typing as npt

from fpte._validate import as_array
from fpte.errors import ConfigError, PerceptionError, ShapeError
from fpte.planning.sdf import geom_signed_distance

if TYPE_CHECKING:
    from fpte.scene.scene import Scene

FLOOR_HALF_THICKNESS = 0.05
FLOOR_HALF_EXTENT = 5.0  # used when a plane geom has size 0 (infinite)

_G = mujoco.mjtGeom


@dataclass(frozen=True, eq=False)
class WorldModel:
    """Oriented boxes (``R_world_box``, centre, half extents) and object spheres.

    Nb boxes, No object spheres (either may be zero). Build with the classmethods; arrays are
    float64 and read-only.
    """

    box_centers: np.ndarray  # [Nb, 3]
    box_rotations: np.ndarray  # [Nb, 3, 3] R_world_box (columns = box axes in the world)
    box_half_sizes: np.ndarray  # [Nb, 3]
    box_names: tuple[str, ...]
    object_spheres_centers: np.ndarray  # [No, 3]
    object_spheres_radii: np.ndarray  # [No]
    # how many of the object spheres (the last ones) are other objects than the target
    n_obstacle_spheres: int = 0

    def __post_init__(self) -> None:
        nb = self.box_centers.shape[0] if self.box_centers.ndim == 2 else -1
        as_array(self.box_centers, (None, 3), "box_centers")
        as_array(self.box_rotations, (nb, 3, 3), "box_rotations")
        hs = as_array(self.box_half_sizes, (nb, 3), "box_half_sizes")
        if len(self.box_names) != nb:
            raise ShapeError(f"box_names: expected {nb} names, got {len(self.box_names)}")
        if np.any(hs <= 0):
            raise ConfigError(f"box half sizes must be > 0, got min {hs.min():.3g}")
        R = self.box_rotations
        if nb and not np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-6):
            raise ConfigError("box_rotations must be proper rotation matrices (R R^T = I)")
        if nb and not np.allclose(np.linalg.det(R), 1.0, atol=1e-6):
            raise ConfigError("box_rotations must have determinant +1")
        no = self.object_spheres_centers.shape[0] if self.object_spheres_centers.ndim == 2 else -1
        as_array(self.object_spheres_centers, (None, 3), "object_spheres_centers")
        r = as_array(self.object_spheres_radii, (no,), "object_spheres_radii")
        if np.any(r <= 0):
            raise ConfigError("object sphere radii must be > 0")
        if not 0 <= self.n_obstacle_spheres <= no:
            raise ConfigError(f"n_obstacle_spheres must be in [0, {no}], got {self.n_obstacle_spheres}")

    # ----------------------------------------------------------------- sizes
    @property
    def n_boxes(self) -> int:
        return int(self.box_centers.shape[0])

    @property
    def n_object_spheres(self) -> int:
        return int(self.object_spheres_centers.shape[0])

    # ----------------------------------------------------------------- factories
    @classmethod
    def from_boxes(
        cls,
        centers: npt.ArrayLike,
        half_sizes: npt.ArrayLike,
        rotations: npt.ArrayLike | None = None,
        names: tuple[str, ...] | None = None,
        object_spheres_centers: npt.ArrayLike | None = None,
        object_spheres_radii: npt.ArrayLike | None = None,
    ) -> WorldModel:
        """Boxes given explicitly: centers [Nb,3], half_sizes [Nb,3], rotations [Nb,3,3]
        (identity when None), names (``box{i}`` when None), optional object spheres."""
        c = as_array(centers, (None, 3), "centers")
        nb = c.shape[0]
        h = as_array(half_sizes, (nb, 3), "half_sizes")
        R = (
            np.tile(np.eye(3), (nb, 1, 1))
            if rotations is None
            else as_array(rotations, (nb, 3, 3), "rotations")
        )
        if (object_spheres_centers is None) != (object_spheres_radii is None):
            raise ConfigError("give both object_spheres_centers and object_spheres_radii, or neither")
        oc = as_array(
            np.zeros((0, 3)) if object_spheres_centers is None else object_spheres_centers,
            (None, 3),
            "object_spheres_centers",
        )
        orad = as_array(
            np.zeros(0) if object_spheres_radii is None else object_spheres_radii,
            (oc.shape[0],),
            "object_spheres_radii",
        )
        return cls._make(c, R, h, names or tuple(f"box{i}" for i in range(nb)), oc, orad)

    @classmethod
    def _make(
        cls,
        c: np.ndarray,
        R: np.ndarray,
        h: np.ndarray,
        names: tuple[str, ...],
        oc: np.ndarray,
        orad: np.ndarray,
    ) -> WorldModel:
        arrs = [np.array(a, dtype=np.float64) for a in (c, R, h, oc, orad)]
        for a in arrs:
            a.flags.writeable = False
        return cls(arrs[0], arrs[1], arrs[2], tuple(names), arrs[3], arrs[4])

    @classmethod
    def from_scene(
        cls,
        scene: Scene,
        include_objects: bool = True,
        data: mujoco.MjData | None = None,
        object_voxel: float = 0.01,
    ) -> WorldModel:
        """Read a compiled scene: every collidable geom that is neither robot nor object becomes
        a box (boxes exactly; planes as a thick box under the plane; other shapes as their
        bounding box), and with ``include_objects`` each object geom becomes spheres
        (see :func:`geom_spheres`). Poses come from ``data`` (default: the settled initial
        state, ``scene.qpos_init``)."""
        m = scene.model
        if data is None:
            data = mujoco.MjData(m)
            data.qpos[:] = scene.qpos_init
            mujoco.mj_kinematics(m, data)
        robot = set(int(g) for g in scene.robot_geoms)
        objects = set(int(g) for gs in scene.object_geoms for g in gs)
        centers, rots, halves, names = [], [], [], []
        for g in range(m.ngeom):
            if g in robot or g in objects or (m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0):
                continue
            R = data.geom_xmat[g].reshape(3, 3).copy()
            pos = data.geom_xpos[g].copy()
            t = int(m.geom_type[g])
            if t == int(_G.mjGEOM_BOX):
                h = m.geom_size[g].copy()
            elif t == int(_G.mjGEOM_PLANE):
                sx, sy = (float(s) if s > 0 else FLOOR_HALF_EXTENT for s in m.geom_size[g][:2])
                h = np.array([sx, sy, FLOOR_HALF_THICKNESS])
                pos = pos - R[:, 2] * FLOOR_HALF_THICKNESS
            else:  # conservative: the geom's bounding box in its own frame
                aabb = m.geom_aabb[g]
                pos = pos + R @ aabb[:3]
                h = aabb[3:].copy()
            centers.append(pos)
            rots.append(R)
            halves.append(np.maximum(h, 1e-6))
            names.append(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}")
        oc, orad = np.zeros((0, 3)), np.zeros(0)
        if include_objects:
            parts = [geom_spheres(m, data, int(g), object_voxel) for gs in scene.object_geoms for g in gs]
            if parts:
                oc = np.concatenate([p[0] for p in parts])
                orad = np.concatenate([p[1] for p in parts])
        return cls._make(
            np.array(centers).reshape(-1, 3),
            np.array(rots).reshape(-1, 3, 3),
            np.array(halves).reshape(-1, 3),
            tuple(names),
            oc,
            orad,
        )

    # ----------------------------------------------------------------- object variants
    def with_object_cloud(
        self,
        points_world: npt.ArrayLike,
        radius: float = 0.01,
        voxel: float = 0.01,
        obstacle_points_world: npt.ArrayLike | None = None,
    ) -> WorldModel:
        """Replace the object spheres by the observed target cloud points_world [N,3], and the
        other objects' cloud ``obstacle_points_world`` [M,3] (M may be 0), each downsampled to
        one sphere of ``radius`` at the centroid of its points in each ``voxel``-sized cell."""
        p = as_array(points_world, (None, 3), "points_world")
        if p.shape[0] == 0:
            raise PerceptionError("with_object_cloud: the cloud is empty; is the object visible?")
        if radius <= 0 or voxel <= 0:
            raise ConfigError(f"radius and voxel must be > 0, got {radius}, {voxel}")
        cent = voxel_centroids(p, voxel)
        n_obst = 0
        if obstacle_points_world is not None:
            q = as_array(obstacle_points_world, (None, 3), "obstacle_points_world")
            if q.shape[0]:
                obst = voxel_centroids(q, voxel)
                n_obst = obst.shape[0]
                cent = np.concatenate([cent, obst])
        return self._with_objects(cent, np.full(cent.shape[0], float(radius)), n_obst)

    def without_object(self) -> WorldModel:
        """The same static boxes and no object spheres."""
        return self._with_objects(np.zeros((0, 3)), np.zeros(0))

    def _with_objects(self, c: np.ndarray, r: np.ndarray, n_obstacle: int = 0) -> WorldModel:
        c, r = np.array(c, dtype=np.float64), np.array(r, dtype=np.float64)
        c.flags.writeable = False
        r.flags.writeable = False
        return dataclasses.replace(
            self, object_spheres_centers=c, object_spheres_radii=r, n_obstacle_spheres=int(n_obstacle)
        )


def voxel_centroids(points: np.ndarray, voxel: float) -> np.ndarray:
    """[V, 3] the centroid of the points [N, 3] in each occupied ``voxel``-sized cell."""
    keys = np.floor(points / voxel).astype(np.int64)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    cent = np.zeros((counts.shape[0], 3))
    np.add.at(cent, inv, points)
    return cent / counts[:, None]


# ----------------------------------------------------------------- geoms as spheres
def geom_spheres(
    m: mujoco.MjModel, data: mujoco.MjData, g: int, voxel: float = 0.01
) -> tuple[np.ndarray, np.ndarray]:
    """Spheres (centers [n,3] world, radii [n]) filling geom g at its pose in ``data``.

    A sphere geom is itself. Otherwise the geom's bounding box is cut into cells of at most
    ``voxel`` per side, and every cell whose centre lies inside the geom gets the sphere
    circumscribing the cell: the union covers the geom up to slivers at its surface and errs
    outward by at most ~0.87 voxel. Geoms thinner than a voxel get one layer of cells.
    """
    R = data.geom_xmat[g].reshape(3, 3)
    p = data.geom_xpos[g]
    if int(m.geom_type[g]) == int(_G.mjGEOM_SPHERE):
        return p[None].copy(), np.array([float(m.geom_size[g][0])])
    if voxel <= 0:
        raise ConfigError(f"voxel must be > 0, got {voxel}")
    aabb = m.geom_aabb[g]
    n = np.maximum(1, np.ceil(2 * aabb[3:] / voxel).astype(int))
    cell = 2 * aabb[3:] / n
    axes = [aabb[i] - aabb[3 + i] + cell[i] * (np.arange(n[i]) + 0.5) for i in range(3)]
    x = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    x = x[geom_signed_distance(m, g, x) <= 0]
    if x.shape[0] == 0:  # degenerate: one sphere around the bounding box
        return (p + R @ aabb[:3])[None], np.array([float(np.linalg.norm(aabb[3:]))])
    return x @ R.T + p, np.full(x.shape[0], 0.5 * float(np.linalg.norm(cell)))

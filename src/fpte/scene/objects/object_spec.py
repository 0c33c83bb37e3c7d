"""A graspable rigid object: a named union of primitive or convex-mesh parts.

Frames and conventions (stated once, used by every module of :mod:`fpte.scene.objects`):

* Every length is in metres, every mass in kilograms, densities in kg/m^3.
* Quaternions are **wxyz** (scalar first), like MuJoCo.
* A part's ``pos``/``quat_wxyz`` place the part frame in the *object body frame* ("local" frame);
  mesh vertices are given in the part frame.
* Builders put the body origin at the centre of the object's axis-aligned bounding box, so an
  object with identity orientation rests on a table top at ``z = table_top + resting_height()``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Literal, get_args

import mujoco
import numpy as np
import numpy.typing as npt

from fpte._validate import as_array
from fpte.errors import ConfigError, MeshError, SceneError
from fpte.robot.rotations import quat_wxyz_to_matrix

PartKind = Literal["box", "cylinder", "sphere", "ellipsoid", "capsule", "mesh"]

PART_KINDS: tuple[str, ...] = get_args(PartKind)

# Number of MuJoCo size parameters per kind (mesh geoms take their size from the mesh).
_SIZE_LEN: dict[str, int] = {
    "box": 3,  # half extents along the part's x, y, z
    "cylinder": 2,  # radius, half height along the part's z
    "sphere": 1,  # radius
    "ellipsoid": 3,  # semi-axes along the part's x, y, z
    "capsule": 2,  # radius, half length of the cylindrical section along the part's z
    "mesh": 0,
}

_GEOM_TYPE: dict[str, mujoco.mjtGeom] = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "mesh": mujoco.mjtGeom.mjGEOM_MESH,
}

_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_\-]*$")

# Directions in the horizontal plane used by footprint_radius(); the support function is exact,
# only the direction set is discrete, and the result is inflated to stay an upper bound.
_N_FOOTPRINT_DIRS = 720


def _frozen(arr: np.ndarray) -> np.ndarray:
    out = np.array(arr, copy=True)
    out.setflags(write=False)
    return out


def _check_vec(value: tuple[float, ...], n: int, what: str) -> None:
    if len(value) != n or not all(math.isfinite(float(v)) for v in value):
        raise ConfigError(f"{what}: expected {n} finite numbers, got {value!r}")


def _mesh_signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    tri = vertices[faces]  # [F, 3 corners, 3 xyz]
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


@dataclass(frozen=True, eq=False)
class ObjectPart:
    """One collision/visual primitive of an object, placed in the object body frame.

    ``size`` holds MuJoCo's size parameters for ``kind`` (half extents for boxes, ``(radius,
    half_height)`` for cylinders and capsules, ``(radius,)`` for spheres, semi-axes for
    ellipsoids, empty for meshes). For ``kind == "mesh"``, ``vertices`` [V,3] (part frame) and
    ``faces`` [F,3] (outward winding) describe one convex piece; MuJoCo collides with the convex
    hull of a mesh, so non-convex pieces only make sense for visuals. Use the class-method
    constructors, which validate and copy their inputs into read-only arrays.
    """

    kind: PartKind
    size: tuple[float, ...] = ()
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    vertices: np.ndarray | None = field(default=None, repr=False)
    faces: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.kind not in _SIZE_LEN:
            raise ConfigError(f"ObjectPart.kind {self.kind!r} is not one of {PART_KINDS}")
        _check_vec(self.size, _SIZE_LEN[self.kind], f"ObjectPart({self.kind}).size")
        if any(float(s) <= 0.0 for s in self.size):
            raise ConfigError(f"ObjectPart({self.kind}).size must be positive, got {self.size}")
        _check_vec(self.pos, 3, "ObjectPart.pos")
        _check_vec(self.quat_wxyz, 4, "ObjectPart.quat_wxyz")
        qn = math.sqrt(sum(float(v) ** 2 for v in self.quat_wxyz))
        if abs(qn - 1.0) > 1e-4:
            raise ConfigError(f"ObjectPart.quat_wxyz must be a unit quaternion (wxyz), got norm {qn:.6f}")
        if self.kind == "mesh":
            v, f = self.vertices, self.faces
            if not isinstance(v, np.ndarray) or not isinstance(f, np.ndarray):
                raise ConfigError(
                    "a mesh ObjectPart needs vertices [V,3] and faces [F,3] numpy arrays; "
                    "build it with ObjectPart.convex_mesh(points) or ObjectPart.mesh(v, f)"
                )
            if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 4 or not np.all(np.isfinite(v)):
                raise ConfigError(f"mesh vertices: need [V>=4, 3] finite values, got {v.shape}")
            if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] < 4 or f.dtype.kind not in "iu":
                raise ConfigError(f"mesh faces: need [F>=4, 3] integers, got {f.shape} {f.dtype}")
            if int(f.min()) < 0 or int(f.max()) >= v.shape[0]:
                raise ConfigError("mesh faces index vertices that do not exist")
        elif self.vertices is not None or self.faces is not None:
            raise ConfigError(f"only mesh parts carry vertices/faces, not {self.kind!r}")

    # ----------------------------------------------------------------- constructors
    @classmethod
    def box(
        cls,
        half_extents: npt.ArrayLike,
        pos: npt.ArrayLike = (0.0, 0.0, 0.0),
        quat_wxyz: npt.ArrayLike = (1.0, 0.0, 0.0, 0.0),
    ) -> ObjectPart:
        """A box with the given half extents (m)."""
        return cls("box", _tup(half_extents, 3, "half_extents"), _p(pos), _q(quat_wxyz))

    @classmethod
    def cylinder(
        cls,
        radius: float,
        half_height: float,
        pos: npt.ArrayLike = (0.0, 0.0, 0.0),
        quat_wxyz: npt.ArrayLike = (1.0, 0.0, 0.0, 0.0),
    ) -> ObjectPart:
        """A cylinder along the part's z axis."""
        return cls("cylinder", (float(radius), float(half_height)), _p(pos), _q(quat_wxyz))

    @classmethod
    def sphere(cls, radius: float, pos: npt.ArrayLike = (0.0, 0.0, 0.0)) -> ObjectPart:
        """A sphere."""
        return cls("sphere", (float(radius),), _p(pos))

    @classmethod
    def ellipsoid(
        cls,
        radii: npt.ArrayLike,
        pos: npt.ArrayLike = (0.0, 0.0, 0.0),
        quat_wxyz: npt.ArrayLike = (1.0, 0.0, 0.0, 0.0),
    ) -> ObjectPart:
        """An ellipsoid with semi-axes ``radii`` along the part's x, y, z."""
        return cls("ellipsoid", _tup(radii, 3, "radii"), _p(pos), _q(quat_wxyz))

    @classmethod
    def capsule(
        cls,
        radius: float,
        half_length: float,
        pos: npt.ArrayLike = (0.0, 0.0, 0.0),
        quat_wxyz: npt.ArrayLike = (1.0, 0.0, 0.0, 0.0),
    ) -> ObjectPart:
        """A capsule whose cylindrical section (half length ``half_length``) is along z."""
        return cls("capsule", (float(radius), float(half_length)), _p(pos), _q(quat_wxyz))

    @classmethod
    def convex_mesh(
        cls,
        points: npt.ArrayLike,
        pos: npt.ArrayLike = (0.0, 0.0, 0.0),
        quat_wxyz: npt.ArrayLike = (1.0, 0.0, 0.0, 0.0),
    ) -> ObjectPart:
        """The convex hull of ``points`` [N,3] (part frame) as a mesh part.

        Raises :class:`MeshError` if the points are (nearly) flat and span no volume.
        """
        import trimesh  # local: only mesh parts need it

        pts = as_array(points, (None, 3), "points")
        if pts.shape[0] < 4:
            raise MeshError(f"a convex mesh needs at least 4 points, got {pts.shape[0]}")
        with np.errstate(invalid="ignore", divide="ignore"):  # flat input divides by 0 volume
            try:
                hull = trimesh.Trimesh(vertices=pts, process=True).convex_hull
            except Exception as exc:  # qhull raises its own error types on flat input
                raise MeshError(f"cannot take the convex hull of {pts.shape[0]} points: {exc}") from exc
            if len(hull.faces) < 4 or not hull.volume > 1e-12:
                raise MeshError("the points are flat or collinear and span no volume")
        verts = np.asarray(hull.vertices, dtype=np.float64)
        faces = np.asarray(hull.faces, dtype=np.int64)
        if _mesh_signed_volume(verts, faces) < 0.0:
            faces = faces[:, ::-1]
        return cls("mesh", (), _p(pos), _q(quat_wxyz), _frozen(verts), _frozen(faces))

    @classmethod
    def mesh(
        cls,
        vertices: npt.ArrayLike,
        faces: npt.ArrayLike,
        pos: npt.ArrayLike = (0.0, 0.0, 0.0),
        quat_wxyz: npt.ArrayLike = (1.0, 0.0, 0.0, 0.0),
    ) -> ObjectPart:
        """A mesh part taken as given (closed, outward winding); MuJoCo collides with its hull."""
        v = as_array(vertices, (None, 3), "vertices")
        f = as_array(faces, (None, 3), "faces", dtype=np.int64)
        return cls("mesh", (), _p(pos), _q(quat_wxyz), _frozen(v), _frozen(f))

    # ----------------------------------------------------------------- value semantics
    def _key(self) -> tuple[object, ...]:
        v = None if self.vertices is None else (self.vertices.shape, self.vertices.tobytes())
        f = None if self.faces is None else (self.faces.shape, self.faces.tobytes())
        return (self.kind, self.size, self.pos, self.quat_wxyz, v, f)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ObjectPart):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    # ----------------------------------------------------------------- geometry
    def rotation(self) -> np.ndarray:
        """R_body_part [3,3]."""
        q = np.asarray(self.quat_wxyz, dtype=np.float64)  # a unit quaternion (checked on construction)
        return quat_wxyz_to_matrix(q / float(np.linalg.norm(q)), atol=1e-4, normalize=False)

    def vertices_local(self) -> np.ndarray:
        """Mesh vertices in the body frame [V,3] (mesh parts only)."""
        if self.vertices is None:
            raise ConfigError(f"a {self.kind} part has no vertices")
        return self.vertices @ self.rotation().T + np.asarray(self.pos)

    def support(self, directions: npt.ArrayLike) -> np.ndarray:
        """Support function h(d) = max_{x in part} d . x (body frame) for directions [D,3]."""
        d = as_array(directions, (None, 3), "directions")
        p = np.asarray(self.pos, dtype=np.float64)
        if self.kind == "mesh":
            return (self.vertices_local() @ d.T).max(axis=0)
        dl = d @ self.rotation()  # directions in the part frame (R^T d, row-wise)
        s = np.asarray(self.size, dtype=np.float64)
        dn = np.linalg.norm(d, axis=1)
        if self.kind == "box":
            ext = np.abs(dl) @ s
        elif self.kind == "sphere":
            ext = s[0] * dn
        elif self.kind == "ellipsoid":
            ext = np.linalg.norm(dl * s, axis=1)
        elif self.kind == "cylinder":
            dz = np.abs(dl[:, 2])
            ext = s[1] * dz + s[0] * np.sqrt(np.maximum(dn**2 - dz**2, 0.0))
        else:  # capsule
            ext = s[1] * np.abs(dl[:, 2]) + s[0] * dn
        return d @ p + ext

    def volume(self) -> float:
        """Enclosed volume (m^3); mesh volume from the closed triangle surface."""
        s = self.size
        if self.kind == "box":
            return 8.0 * s[0] * s[1] * s[2]
        if self.kind == "sphere":
            return 4.0 / 3.0 * math.pi * s[0] ** 3
        if self.kind == "ellipsoid":
            return 4.0 / 3.0 * math.pi * s[0] * s[1] * s[2]
        if self.kind == "cylinder":
            return math.pi * s[0] ** 2 * 2.0 * s[1]
        if self.kind == "capsule":
            return math.pi * s[0] ** 2 * 2.0 * s[1] + 4.0 / 3.0 * math.pi * s[0] ** 3
        assert self.vertices is not None and self.faces is not None
        return abs(_mesh_signed_volume(self.vertices, self.faces))

    def translated(self, offset: npt.ArrayLike) -> ObjectPart:
        """The same part moved by ``offset`` [3] in the body frame."""
        o = as_array(offset, (3,), "offset")
        return replace(self, pos=_p(np.asarray(self.pos) + o))

    def scaled(self, factor: float) -> ObjectPart:
        """The part scaled uniformly about the body origin."""
        k = float(factor)
        new_pos = _p(np.asarray(self.pos) * k)
        if self.kind == "mesh":
            assert self.vertices is not None
            return replace(self, pos=new_pos, vertices=_frozen(self.vertices * k))
        return replace(self, size=tuple(float(v) * k for v in self.size), pos=new_pos)


def _tup(x: npt.ArrayLike, n: int, name: str) -> tuple[float, ...]:
    return tuple(float(v) for v in as_array(x, (n,), name))


def _p(x: npt.ArrayLike) -> tuple[float, float, float]:
    a = as_array(x, (3,), "pos")
    return (float(a[0]), float(a[1]), float(a[2]))


def _q(x: npt.ArrayLike) -> tuple[float, float, float, float]:
    a = as_array(x, (4,), "quat_wxyz")
    n = float(np.linalg.norm(a))
    if n < 1e-12:
        raise ConfigError("quat_wxyz: zero quaternion; use (1, 0, 0, 0) for no rotation")
    a = a / n
    return (float(a[0]), float(a[1]), float(a[2]), float(a[3]))


@dataclass(frozen=True)
class ObjectSpec:
    """A graspable rigid object: parts in the body frame plus material properties.

    Mass comes from ``density`` times the summed part volumes unless ``explicit_mass`` is given,
    in which case every geom gets the density that makes the total equal ``explicit_mass``
    (used for imported meshes, whose convex pieces overlap). ``friction`` is MuJoCo's
    (sliding, torsional, rolling) triple; ``condim`` is 3, 4 or 6.
    """

    name: str
    parts: tuple[ObjectPart, ...]
    density: float = 500.0
    explicit_mass: float | None = None
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)
    condim: int = 4
    rgba: tuple[float, float, float, float] = (0.8, 0.5, 0.3, 1.0)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME_RE.match(self.name):
            raise ConfigError(
                f"object name {self.name!r} must start with a letter and use only letters, digits, '_' or '-'"
            )
        if not isinstance(self.parts, tuple) or len(self.parts) == 0:
            raise ConfigError(f"object {self.name!r}: parts must be a non-empty tuple")
        if not all(isinstance(p, ObjectPart) for p in self.parts):
            raise ConfigError(f"object {self.name!r}: every part must be an ObjectPart")
        if not (math.isfinite(self.density) and self.density > 0.0):
            raise ConfigError(f"object {self.name!r}: density must be > 0, got {self.density}")
        if self.explicit_mass is not None and not (
            math.isfinite(self.explicit_mass) and self.explicit_mass > 0.0
        ):
            raise ConfigError(
                f"object {self.name!r}: explicit_mass must be > 0 or None, got {self.explicit_mass}"
            )
        _check_vec(self.friction, 3, f"object {self.name!r} friction")
        if any(f < 0.0 for f in self.friction) or self.friction[0] <= 0.0:
            raise ConfigError(f"object {self.name!r}: friction must be >= 0 with sliding > 0")
        if self.condim not in (1, 3, 4, 6):
            raise ConfigError(f"object {self.name!r}: condim must be 1, 3, 4 or 6")
        _check_vec(self.rgba, 4, f"object {self.name!r} rgba")
        if any(not 0.0 <= c <= 1.0 for c in self.rgba):
            raise ConfigError(f"object {self.name!r}: rgba values must lie in [0, 1]")

    # ----------------------------------------------------------------- mass
    @cached_property
    def _volume(self) -> float:
        return float(sum(p.volume() for p in self.parts))

    def volume(self) -> float:
        """Sum of part volumes (m^3); overlapping parts count twice, as in MuJoCo."""
        return self._volume

    def mass(self) -> float:
        """Total mass (kg) the compiled MuJoCo body will have."""
        if self.explicit_mass is not None:
            return float(self.explicit_mass)
        return self.density * self._volume

    def geom_density(self) -> float:
        """The density every geom is given so that the body mass equals :meth:`mass`."""
        return self.mass() / self._volume

    # ----------------------------------------------------------------- geometry
    def support(self, directions: npt.ArrayLike) -> np.ndarray:
        """Support function of the whole object in the body frame for directions [D,3]."""
        d = as_array(directions, (None, 3), "directions")
        return np.max(np.stack([p.support(d) for p in self.parts]), axis=0)

    @cached_property
    def _aabb(self) -> tuple[np.ndarray, np.ndarray]:
        eye = np.eye(3)
        hi = self.support(eye)
        lo = -self.support(-eye)
        hi.setflags(write=False)
        lo.setflags(write=False)
        return lo, hi

    def aabb_local(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo[3], hi[3]) of the axis-aligned bounding box in the body frame."""
        lo, hi = self._aabb
        return lo.copy(), hi.copy()

    def extents(self) -> np.ndarray:
        """Full side lengths [3] of the body-frame bounding box."""
        lo, hi = self._aabb
        return hi - lo

    def resting_height(self) -> float:
        """Height of the body origin above the lowest point (identity orientation).

        Place the body at ``z = table_top + resting_height()`` to have it touch the table.
        """
        return float(-self._aabb[0][2])

    def footprint_radius(self) -> float:
        """Radius of the smallest vertical cylinder about the body origin holding the object."""
        ang = np.linspace(0.0, 2.0 * math.pi, _N_FOOTPRINT_DIRS, endpoint=False)
        dirs = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=1)
        return float(self.support(dirs).max() / math.cos(math.pi / _N_FOOTPRINT_DIRS))

    # ----------------------------------------------------------------- derived specs
    def translated(self, offset: npt.ArrayLike) -> ObjectSpec:
        """The object with every part moved by ``offset`` [3] (the body origin stays)."""
        return replace(self, parts=tuple(p.translated(offset) for p in self.parts))

    def recentered(self) -> ObjectSpec:
        """The object shifted so the body origin is the centre of its bounding box."""
        lo, hi = self._aabb
        return self.translated(-(lo + hi) / 2.0)

    def scaled(self, factor: float, name: str | None = None) -> ObjectSpec:
        """The object scaled uniformly by ``factor`` about its origin (density kept)."""
        k = float(factor)
        if not (math.isfinite(k) and k > 0.0):
            raise ConfigError(f"scale factor must be > 0, got {factor}")
        mass = None if self.explicit_mass is None else self.explicit_mass * k**3
        return replace(
            self,
            name=self.name if name is None else name,
            parts=tuple(p.scaled(k) for p in self.parts),
            explicit_mass=mass,
        )

    def renamed(self, name: str) -> ObjectSpec:
        """The same object under another name."""
        return replace(self, name=name)

    # ----------------------------------------------------------------- MuJoCo
    def add_to_spec(
        self,
        spec: mujoco.MjSpec,
        body_name: str,
        pos: npt.ArrayLike,
        quat_wxyz: npt.ArrayLike = (1.0, 0.0, 0.0, 0.0),
        free: bool = True,
    ) -> None:
        """Add the object to ``spec`` as a child of the world body.

        Creates body ``body_name`` at ``pos``/``quat_wxyz`` (world frame, wxyz), a free joint
        ``f"{body_name}_joint"`` when ``free`` (else the body is welded to the world), geoms
        ``f"{body_name}_g{i}"`` (group 0, contype = conaffinity = 1) and meshes
        ``f"{body_name}_m{i}"``.
        """
        if not isinstance(body_name, str) or not _NAME_RE.match(body_name):
            raise SceneError(
                f"body name {body_name!r} must start with a letter and use only letters, digits, '_' or '-'"
            )
        if spec.body(body_name) is not None:
            raise SceneError(f"the spec already has a body named {body_name!r}; pick another")
        p = as_array(pos, (3,), "pos")
        q = np.asarray(_q(quat_wxyz))
        density = self.geom_density()
        body = spec.worldbody.add_body(name=body_name, pos=p, quat=q)
        if free:
            body.add_freejoint(name=f"{body_name}_joint")
        for i, part in enumerate(self.parts):
            geom = body.add_geom(
                name=f"{body_name}_g{i}",
                type=_GEOM_TYPE[part.kind],
                pos=np.asarray(part.pos),
                quat=np.asarray(part.quat_wxyz),
                density=density,
                friction=np.asarray(self.friction),
                condim=self.condim,
                contype=1,
                conaffinity=1,
                group=0,
                rgba=np.asarray(self.rgba),
            )
            if part.kind == "mesh":
                assert part.vertices is not None and part.faces is not None
                mesh_name = f"{body_name}_m{i}"
                if spec.mesh(mesh_name) is not None:
                    raise SceneError(f"the spec already has a mesh named {mesh_name!r}")
                mesh = spec.add_mesh(
                    name=mesh_name,
                    uservert=part.vertices.astype(np.float32).ravel(),
                    userface=part.faces.astype(np.int32).ravel(),
                )
                mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_EXACT
                geom.meshname = mesh_name
            else:
                size = np.zeros(3)
                size[: len(part.size)] = part.size
                geom.size = size

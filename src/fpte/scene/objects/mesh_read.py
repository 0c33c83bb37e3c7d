"""Read a mesh file (OBJ, STL, PLY) into vertex and face arrays, repairing what can be repaired
and saying so.

Nothing is dropped silently: vertices with NaN or infinite coordinates, faces whose indices lie
outside the vertex list and zero-area faces are removed, and each kind is counted in
:attr:`RawMesh.repairs` (the loader turns them into one warning). A file that leaves no usable
triangle after that, or cannot be parsed, is refused with a :class:`~fpte.errors.MeshError` that
names the cause.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from fpte.errors import MeshError

MESH_EXTENSIONS: tuple[str, ...] = (".obj", ".stl", ".ply")
# a face is zero-area when its area is below this share of the squared bounding-box diagonal
_ZERO_AREA = 1e-14


@dataclass(frozen=True)
class RawMesh:
    """A mesh as read: ``vertices`` (V, 3) float64 metres as in the file, ``faces`` (F, 3) int64,
    and the repairs made on reading (e.g. ``("2 faces with indices past the 258 vertices",)``)."""

    vertices: np.ndarray
    faces: np.ndarray
    repairs: tuple[str, ...]


def check_mesh_path(path: Path) -> str:
    """The file type (``'obj'``, ``'stl'``, ``'ply'``) of ``path``; MeshError when it is missing,
    not a file, empty or of another type."""
    if not path.exists():
        raise MeshError(f"mesh file {str(path)!r} does not exist; check the path")
    if not path.is_file():
        raise MeshError(f"{str(path)!r} is not a file; pass a mesh file, or use load_mesh_directory")
    ext = path.suffix.lower()
    if ext not in MESH_EXTENSIONS:
        raise MeshError(
            f"mesh file {str(path)!r} has unsupported extension {path.suffix!r}; "
            f"convert it to one of {', '.join(MESH_EXTENSIONS)}"
        )
    if path.stat().st_size == 0:
        raise MeshError(f"mesh file {str(path)!r} is empty (0 bytes); re-export the mesh")
    return ext[1:]


def _parse_obj_positions(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The ``v`` positions and ``f`` faces (polygons as fans; 1-based or negative indices) of an OBJ
    file, read line by line and kept as written, out-of-range indices included (they are then
    removed and counted by `clean_arrays`)."""
    vertices: list[list[float]] = []
    faces: list[list[int]] = []
    try:
        for line in path.read_text(errors="replace").splitlines():
            parts = line.split()
            if not parts:
                continue
            if parts[0] == "v" and len(parts) >= 4:
                vertices.append([float(x) for x in parts[1:4]])
            elif parts[0] == "f" and len(parts) >= 4:
                idx = [int(p.split("/")[0]) for p in parts[1:]]
                idx = [i - 1 if i > 0 else len(vertices) + i for i in idx]
                faces += [[idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1)]
    except (ValueError, OSError) as exc:
        raise MeshError(f"cannot read mesh file {str(path)!r} as OBJ ({exc}); re-export the mesh") from exc
    if not vertices or not faces:
        raise MeshError(f"mesh file {str(path)!r} contains no triangles; re-export it as a triangle mesh")
    return np.asarray(vertices, np.float64), np.asarray(faces, np.int64)


def _parse(path: Path, kind: str) -> tuple[np.ndarray, np.ndarray]:
    try:
        with np.errstate(all="ignore"):
            loaded = trimesh.load(str(path), file_type=kind, force="mesh", process=False)
    except IndexError as exc:  # trimesh's OBJ reader indexes faces into the vertex list as it parses
        if kind != "obj":
            raise MeshError(
                f"mesh file {str(path)!r} has faces that index past its vertex list ({exc}); "
                "re-export the mesh"
            ) from exc
        return _parse_obj_positions(path)
    except Exception as exc:  # parsers raise anything from ValueError to struct.error
        raise MeshError(
            f"cannot read mesh file {str(path)!r} ({type(exc).__name__}: {str(exc)[:200]}); check that "
            f"it is a valid {kind.upper()} file"
        ) from exc
    if not isinstance(loaded, trimesh.Trimesh):
        raise MeshError(
            f"mesh file {str(path)!r} contains no triangles (malformed or not a {kind.upper()} surface "
            "mesh); re-export it as a triangle mesh"
        )
    vertices = np.asarray(loaded.vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(loaded.faces)
    if faces.size == 0 or vertices.size == 0:
        raise MeshError(
            f"mesh file {str(path)!r} contains no triangles (malformed or not a {kind.upper()} surface "
            "mesh); re-export it as a triangle mesh"
        )
    if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
        raise MeshError(f"mesh file {str(path)!r} has faces of shape {faces.shape}, not triangles")
    return vertices, faces.astype(np.int64)


def clean_arrays(vertices: np.ndarray, faces: np.ndarray, label: str) -> RawMesh:
    """``vertices`` (V, 3) and ``faces`` (F, 3) with non-finite vertices, out-of-range faces and
    zero-area faces removed (each kind counted in ``repairs``) and the vertices merged (STL
    stores each triangle's own copies); MeshError when no triangle with area is left."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3:
        raise MeshError(
            f"mesh {label} has vertices {V.shape} and faces {F.shape}; expected (V, 3) and (F, 3)"
        )
    F = F.astype(np.int64)
    repairs: list[str] = []
    in_range = np.all((F >= 0) & (F < len(V)), axis=1)
    if not in_range.all():
        repairs.append(f"{int((~in_range).sum())} faces with indices outside the {len(V)} vertices")
        F = F[in_range]
    finite = np.all(np.isfinite(V), axis=1)
    if not finite.all():
        uses_bad = ~np.all(finite[F], axis=1) if len(F) else np.zeros(0, bool)
        repairs.append(
            f"{int((~finite).sum())} vertices with NaN or infinite coordinates and the "
            f"{int(uses_bad.sum())} faces using them"
        )
        F = F[~uses_bad]
    if len(F) == 0:
        raise MeshError(f"mesh {label} has no triangle with finite, in-range vertices; re-export the mesh")
    with np.errstate(all="ignore"):
        used = V[np.unique(F)]
        diag2 = float(np.sum((used.max(0) - used.min(0)) ** 2))
        tri = V[F]
        area2 = np.sum(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]) ** 2, axis=1)
    flat = ~(area2 > (_ZERO_AREA * diag2) ** 2) if diag2 > 0.0 else np.ones(len(F), bool)
    if flat.all():
        raise MeshError(f"mesh {label} has only zero-area triangles (all {len(F)}); it encloses no volume")
    if flat.any():
        repairs.append(f"{int(flat.sum())} zero-area faces")
        F = F[~flat]
    mesh = trimesh.Trimesh(V, F, process=False)
    with np.errstate(all="ignore"):
        mesh.remove_unreferenced_vertices()  # the non-finite ones go here, before merging
        mesh.merge_vertices()
    return RawMesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64), tuple(repairs))


def read_mesh_file(path: Path) -> RawMesh:
    """The triangles of an OBJ/STL/PLY file, repaired as the module doc says; MeshError when the
    file is missing, unreadable or holds no usable triangle."""
    kind = check_mesh_path(path)
    vertices, faces = _parse(path, kind)
    return clean_arrays(vertices, faces, repr(str(path)))

"""Turn user mesh files (OBJ, STL, PLY) into :class:`ObjectSpec` objects.

The mesh is centred at its bounding-box centre (the body origin), optionally rescaled, and split
into convex pieces, because MuJoCo collides with the convex hull of every mesh geom. The mass
is ``density`` times the volume of the watertight input mesh, not of the (overlapping, larger)
pieces.

A mesh with holes (a scan, an export that dropped faces) is closed first: trimesh's filler for
single-triangle and quad holes, else MeshFix (``pymeshfix``, which fills larger boundaries and
removes self-intersections, every component kept). The closed mesh is then loaded like a
watertight one, so its concavities (a mug's handle, the gap between two parts) survive the
decomposition; only a mesh that neither closes falls back to its convex hull. Both outcomes
are reported in a warning with the volumes involved.

Convex decompositions (coacd) are cached by a hash of the mesh and the decomposition settings
under :func:`cache_dir` (``$FPTE_CACHE_DIR``, else ``$XDG_CACHE_HOME/fpte`` or ``~/.cache/fpte``),
so a directory loads in seconds the second time. coacd runs in a child process with a time cap
(``coacd_time_cap_s``); a decomposition that takes longer is stopped and the mesh falls back to its
convex hull (with a warning, and that outcome is cached too). :func:`open_mesh_directory` loads a
mesh only when it is first asked for, so a job decomposes only the meshes it draws.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import subprocess
import sys
import tempfile
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
import trimesh

from fpte._defaults import DEFAULT_MESH_DENSITY
from fpte.errors import ConfigError, MeshError
from fpte.scene.objects.object_spec import ObjectPart, ObjectSpec
from fpte.scene.objects.rest_pose import REST_POSES, RestPose, rest_rotation

MESH_EXTENSIONS: tuple[str, ...] = (".obj", ".stl", ".ply")
# meshes with more faces are decimated to this many before the convex decomposition
DECOMPOSE_MAX_FACES = 8000

Decomposition = Literal["auto", "coacd", "hull", "none"]
_DECOMPOSITIONS: tuple[str, ...] = ("auto", "coacd", "hull", "none")

# In 'auto' mode a mesh whose volume fills more than this share of its hull is taken as convex.
CONVEX_VOLUME_RATIO = 0.95
# Convex pieces smaller than this share of the mesh volume are dropped (slivers upset MuJoCo).
_MIN_PIECE_FRACTION = 1e-4
# The sizes an object may have (largest extent, metres) unless target_size rescales it: a file
# outside them is taken to be in other units.
MIN_EXTENT_M = 0.005
MAX_EXTENT_M = 1.0
# Below this volume (m^3) a mesh is treated as degenerate (flat, a line, a point).
_MIN_VOLUME = 1e-10


def _name_from_path(path: Path) -> str:
    stem = re.sub(r"[^A-Za-z0-9_\-]", "_", path.stem)
    return stem if re.match(r"^[A-Za-z]", stem) else f"mesh_{stem}"


def _read_mesh(path: Path) -> trimesh.Trimesh:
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
    try:
        mesh = trimesh.load(str(path), file_type=ext[1:], force="mesh", process=True)
    except Exception as exc:  # parsers raise anything from ValueError to IndexError
        raise MeshError(
            f"cannot read mesh file {str(path)!r} ({type(exc).__name__}: {exc}); check that it "
            f"is a valid {ext[1:].upper()} file"
        ) from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise MeshError(
            f"mesh file {str(path)!r} contains no triangles (malformed or not a "
            f"{ext[1:].upper()} surface mesh); re-export it as a triangle mesh"
        )
    if not np.all(np.isfinite(mesh.vertices)):
        raise MeshError(f"mesh file {str(path)!r} has NaN or infinite vertex coordinates")
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise MeshError(f"mesh file {str(path)!r} has only degenerate (zero-area) triangles")
    return mesh


def _close_holes(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, str] | None:
    """A watertight copy of an open ``mesh`` and how it was closed, or None when neither
    trimesh's small-hole filler nor MeshFix closes it."""
    filled = mesh.copy()
    trimesh.repair.fill_holes(filled)
    if filled.is_watertight:
        return filled, "filled its small holes"
    try:
        import pymeshfix

        fix = pymeshfix.MeshFix(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int32))
        fix.repair(joincomp=False, remove_smallest_components=False)
        fixed = trimesh.Trimesh(np.asarray(fix.points), np.asarray(fix.faces), process=True)
    except Exception:  # MeshFix gives up on some inputs (a flat sheet, a point soup)
        return None
    if fixed.is_watertight and len(fixed.faces) and fixed.volume != 0.0:
        return fixed, "closed its holes with MeshFix"
    return None


def _hull(mesh: trimesh.Trimesh, path: Path) -> trimesh.Trimesh:
    with np.errstate(invalid="ignore", divide="ignore"):  # flat input divides by 0 volume
        try:
            hull = mesh.convex_hull
            hull_volume = float(hull.volume)
        except Exception as exc:  # qhull fails on flat or collinear input
            raise MeshError(
                f"mesh {str(path)!r} is degenerate (flat or a line: {exc}); it encloses no volume"
            ) from exc
    if not isinstance(hull, trimesh.Trimesh) or not hull_volume > _MIN_VOLUME:
        raise MeshError(
            f"mesh {str(path)!r} is degenerate: it encloses (almost) no volume; "
            "check its units and that it is a closed solid"
        )
    return hull


CACHE_ENV = "FPTE_CACHE_DIR"
_CACHE_VERSION = 1  # bump when the cached content or its meaning changes

# run by the child process: decompose the mesh in argv[1] (npz) into argv[2] (npz)
_COACD_CHILD = """
import sys
import numpy as np
import coacd
if hasattr(coacd, "set_log_level"):
    coacd.set_log_level("error")
a = np.load(sys.argv[1])
pieces = coacd.run_coacd(coacd.Mesh(a["vertices"], a["faces"]), threshold=float(a["threshold"]),
                         max_convex_hull=int(a["max_convex_hull"]))
np.savez(sys.argv[2], *[np.asarray(v, dtype=np.float64) for v, _ in pieces])
"""


def cache_dir() -> Path:
    """fpte's cache folder: ``$FPTE_CACHE_DIR``, else ``$XDG_CACHE_HOME/fpte``, else ``~/.cache/fpte``."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "fpte"


def _decomposition_key(mesh: trimesh.Trimesh, threshold: float, max_convex_hull: int, cap: float) -> str:
    h = hashlib.sha256()
    h.update(f"coacd:{_CACHE_VERSION}:{threshold:.6g}:{max_convex_hull}:{cap:.6g}".encode())
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return h.hexdigest()


def _coacd_pieces(
    mesh: trimesh.Trimesh, threshold: float, max_convex_hull: int, time_cap_s: float, label: str
) -> list[np.ndarray] | None:
    """coacd's convex pieces (vertex arrays), from the cache or a capped child process; None
    when the decomposition ran past ``time_cap_s`` (the caller falls back to the hull)."""
    folder = cache_dir() / "decompositions"
    path = folder / f"{_decomposition_key(mesh, threshold, max_convex_hull, time_cap_s)}.npz"
    if path.exists():
        try:
            with np.load(path) as z:
                if "timed_out" in z.files:
                    return None
                return [z[k] for k in sorted(z.files, key=lambda k: int(k.split("_")[1]))]
        except (OSError, ValueError):
            pass  # a damaged cache entry is recomputed
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        src, dst = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(
            src,
            vertices=np.asarray(mesh.vertices, dtype=np.float64),
            faces=np.asarray(mesh.faces, dtype=np.int64),
            threshold=threshold,
            max_convex_hull=max_convex_hull,
        )
        try:
            subprocess.run(
                [sys.executable, "-c", _COACD_CHILD, str(src), str(dst)],
                timeout=time_cap_s,
                check=True,
                capture_output=True,
            )
        except subprocess.TimeoutExpired:
            warnings.warn(
                f"convex decomposition of {label} ran past its {time_cap_s:g} s cap; using the "
                "convex hull (raise coacd_time_cap_s to decompose it)",
                UserWarning,
                stacklevel=3,
            )
            np.savez(Path(tmp) / "timeout.npz", timed_out=np.array(True))
            os.replace(Path(tmp) / "timeout.npz", path)
            return None
        except subprocess.CalledProcessError as exc:
            raise MeshError(
                f"convex decomposition of {label} failed ({exc.stderr.decode(errors='replace')[-300:]}); "
                "load it with convex_decomposition='hull'"
            ) from exc
        with np.load(dst) as z:
            pieces = [z[k] for k in sorted(z.files, key=lambda k: int(k.split("_")[1]))]
        os.replace(dst, path)  # atomic: a concurrent reader sees all or nothing
    return pieces


def _for_decomposition(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """``mesh``, or a quadric decimation of it to `DECOMPOSE_MAX_FACES` faces where it has more:
    coacd's time grows with the faces (a noisy 65k-face torus took 21 s, its 8k-face decimation,
    closed, 5.7 s with 99.3 % of the volume), and its pieces are convex hulls at a concavity
    tolerance far above what the extra faces add."""
    if len(mesh.faces) <= DECOMPOSE_MAX_FACES:
        return mesh
    try:
        small = mesh.simplify_quadric_decimation(face_count=DECOMPOSE_MAX_FACES)
    except Exception:  # no fast_simplification, or it gave up: decompose the full mesh
        return mesh
    if not small.is_watertight:  # decimation opens seams; coacd would remesh it (slow)
        closed = _close_holes(small)
        if closed is None:
            return mesh
        small = closed[0]
    return small if len(small.faces) >= 4 else mesh


def _coacd_parts(
    mesh: trimesh.Trimesh,
    threshold: float,
    max_convex_hull: int,
    min_volume: float,
    time_cap_s: float = 60.0,
    label: str = "a mesh",
) -> list[ObjectPart]:
    pieces = _coacd_pieces(_for_decomposition(mesh), threshold, max_convex_hull, time_cap_s, label)
    if pieces is None:
        return []
    parts = []
    for vertices in pieces:
        try:
            part = ObjectPart.convex_mesh(np.asarray(vertices, dtype=np.float64))
        except MeshError:
            continue  # a flat sliver
        if part.volume() >= min_volume:
            parts.append(part)
    return parts


def load_mesh_object(
    path: str | os.PathLike[str],
    *,
    name: str | None = None,
    density: float = DEFAULT_MESH_DENSITY,
    target_size: float | None = None,
    convex_decomposition: Decomposition = "auto",
    coacd_threshold: float = 0.08,
    max_convex_hull: int = 16,
    coacd_time_cap_s: float = 60.0,
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001),
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0),
    rest_pose: RestPose = "auto",
) -> ObjectSpec:
    """Load an OBJ/STL/PLY file as an object (metres; body origin at the bounding-box centre).

    ``target_size`` rescales the mesh so its largest extent equals it. ``convex_decomposition``
    picks the collision shape: 'hull' (one convex hull), 'coacd' (approximate convex
    decomposition, ``coacd_threshold`` concavity, at most ``max_convex_hull`` pieces), 'none'
    (the mesh as one geom; MuJoCo collides with its hull) or 'auto' (the hull when the mesh fills
    more than 95% of it, else coacd). A mesh that is not watertight is closed first (module doc),
    with a warning; one that cannot be closed falls back to its convex hull, with a warning,
    and its mass is then taken from the hull. coacd results are cached (module
    doc); a decomposition running past ``coacd_time_cap_s`` seconds falls back to the hull.
    ``rest_pose`` says how the mesh stands on the table (:mod:`~fpte.scene.objects.rest_pose`):
    'auto' keeps the file's orientation when the mesh stands on it and otherwise turns it onto
    its most stable face (the largest tip reserve), 'as_given' never turns it, 'stable' always does.
    """
    if rest_pose not in REST_POSES:
        raise ConfigError(f"rest_pose {rest_pose!r} is not one of {REST_POSES}")
    if not (math.isfinite(coacd_time_cap_s) and coacd_time_cap_s > 0.0):
        raise ConfigError(f"coacd_time_cap_s must be > 0 s, got {coacd_time_cap_s}")
    if convex_decomposition not in _DECOMPOSITIONS:
        raise ConfigError(f"convex_decomposition {convex_decomposition!r} is not one of {_DECOMPOSITIONS}")
    if not (math.isfinite(density) and density > 0.0):
        raise ConfigError(f"density must be > 0 kg/m^3, got {density}")
    if target_size is not None and not (math.isfinite(target_size) and target_size > 0.0):
        raise ConfigError(f"target_size must be > 0 m or None, got {target_size}")
    if not (math.isfinite(coacd_threshold) and 0.0 < coacd_threshold <= 1.0):
        raise ConfigError(f"coacd_threshold must lie in (0, 1], got {coacd_threshold}")
    if int(max_convex_hull) < 1 and int(max_convex_hull) != -1:
        raise ConfigError(f"max_convex_hull must be >= 1 (or -1: no limit), got {max_convex_hull}")

    file = Path(path)
    mesh = _read_mesh(file)
    if not mesh.is_watertight:
        closed = _close_holes(mesh)
        if closed is not None:
            open_hull = float(_hull(mesh, file).volume)
            mesh, how = closed
            if mesh.volume < 0.0:
                mesh.invert()
            warnings.warn(
                f"mesh {str(file)!r} is not watertight; {how} (closed volume "
                f"{1e6 * float(mesh.volume):.4g} cm^3, convex hull {1e6 * open_hull:.4g} cm^3) and loads "
                "it as a closed mesh",
                UserWarning,
                stacklevel=2,
            )
    lo, hi = mesh.bounds
    mesh.apply_translation(-(lo + hi) / 2.0)
    extent = float(np.max(hi - lo))
    if not extent > 0.0:
        raise MeshError(f"mesh {str(file)!r} is degenerate: all vertices coincide")
    if target_size is not None:
        mesh.apply_scale(float(target_size) / extent)
    elif not MIN_EXTENT_M <= extent <= MAX_EXTENT_M:
        unit = "millimetres" if extent > MAX_EXTENT_M else "kilometres"
        raise MeshError(
            f"mesh {str(file)!r} is {extent:.4g} m across; fpte reads metres and takes objects of "
            f"{100 * MIN_EXTENT_M:g} cm to {MAX_EXTENT_M:g} m. Is it in {unit}? Rescale the file "
            "(in Python: load_mesh_object(..., target_size=METRES))"
        )

    hull = _hull(mesh, file)
    mode = convex_decomposition
    if mesh.is_watertight:
        if mesh.volume < 0.0:
            mesh.invert()
        volume = float(mesh.volume)
        if not volume > _MIN_VOLUME:
            raise MeshError(
                f"mesh {str(file)!r} is degenerate: its closed surface encloses volume "
                f"{volume:.3g} m^3; check its units and face orientation"
            )
    else:
        warnings.warn(
            f"mesh {str(file)!r} is not watertight and could not be closed; using its convex hull "
            "for collision and mass (repair the mesh to keep concavities)",
            UserWarning,
            stacklevel=2,
        )
        volume = float(hull.volume)
        mode = "hull"

    center_mass = np.asarray(mesh.center_mass if mesh.is_watertight else hull.center_mass, dtype=np.float64)
    R_new_old = rest_rotation(hull, center_mass, rest_pose)
    if not np.allclose(R_new_old, np.eye(3)):
        T = np.eye(4)
        T[:3, :3] = R_new_old
        for m in (mesh, hull):
            m.apply_transform(T)
        lo, hi = mesh.bounds
        for m in (mesh, hull):
            m.apply_translation(-(lo + hi) / 2.0)

    if mode == "auto":
        mode = "hull" if volume / float(hull.volume) > CONVEX_VOLUME_RATIO else "coacd"

    parts: list[ObjectPart] = []
    if mode == "coacd":
        parts = _coacd_parts(
            mesh,
            coacd_threshold,
            int(max_convex_hull),
            _MIN_PIECE_FRACTION * volume,
            coacd_time_cap_s,
            repr(str(file)),
        )
    elif mode == "none":
        parts = [ObjectPart.mesh(mesh.vertices, mesh.faces)]
    if not parts:  # 'hull', or coacd found nothing usable
        parts = [ObjectPart.convex_mesh(hull.vertices)]

    return ObjectSpec(
        name=_name_from_path(file) if name is None else name,
        parts=tuple(parts),
        density=float(density),
        explicit_mass=float(density) * volume,
        friction=friction,
        rgba=rgba,
    )


def load_mesh_directory(directory: str | os.PathLike[str], **kwargs: Any) -> dict[str, ObjectSpec]:
    """Load every OBJ/STL/PLY file directly in ``directory``, keyed by object name.

    Names come from file stems; files sharing a stem (``a.obj``, ``a.stl``) are named
    ``a_obj``, ``a_stl``. Keyword arguments go to :func:`load_mesh_object` (except ``name``).
    :func:`open_mesh_directory` is the lazy version (loads a mesh when it is asked for).
    """
    return dict(open_mesh_directory(directory, **kwargs).items())


class MeshDirectory(Mapping[str, ObjectSpec]):
    """The meshes of a directory by object name, each loaded (and decomposed) on first access."""

    def __init__(self, files: dict[str, Path], kwargs: dict[str, Any]) -> None:
        self._files = files
        self._kwargs = kwargs
        self._loaded: dict[str, ObjectSpec] = {}

    def __getitem__(self, name: str) -> ObjectSpec:
        if name not in self._loaded:
            self._loaded[name] = load_mesh_object(self._files[name], name=name, **self._kwargs)
        return self._loaded[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._files)

    def __len__(self) -> int:
        return len(self._files)

    @property
    def loaded(self) -> tuple[str, ...]:
        """Names of the meshes loaded so far."""
        return tuple(self._loaded)


def _one_mesh_per_subfolder(folder: Path) -> dict[str, Path] | None:
    """``{subfolder name: its mesh}`` when every subfolder of ``folder`` that holds a mesh file
    (at any depth) holds exactly one, as scanned-object datasets are laid out
    (``<object>/meshes/model.obj``); None otherwise."""
    out: dict[str, Path] = {}
    for sub in sorted(p for p in folder.iterdir() if p.is_dir()):
        found = sorted(p for p in sub.rglob("*") if p.is_file() and p.suffix.lower() in MESH_EXTENSIONS)
        if len(found) > 1:
            return None
        if found:
            out[sub.name] = found[0]
    return out or None


def open_mesh_directory(directory: str | os.PathLike[str], **kwargs: Any) -> MeshDirectory:
    """The OBJ/STL/PLY files directly in ``directory`` as a lazy mapping (see
    :func:`load_mesh_directory` for the names); nothing is read until a mesh is asked for.

    A directory with no mesh files of its own but one in each subfolder (at any depth, as
    scanned-object datasets ship: ``<object>/meshes/model.obj``) gives one object per
    subfolder, named after it."""
    if "name" in kwargs:
        raise ConfigError("load_mesh_directory names objects after their files; drop 'name'")
    folder = Path(directory)
    if not folder.is_dir():
        raise MeshError(f"mesh directory {str(folder)!r} does not exist or is not a directory")
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in MESH_EXTENSIONS)
    if not files:
        per_object = _one_mesh_per_subfolder(folder)
        if per_object is not None:  # a dataset's layout: DIR/<object>/.../model.obj
            return MeshDirectory(per_object, kwargs)
        deeper = sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix.lower() in MESH_EXTENSIONS)
        hint = (
            f"; {len(deeper)} lie in its subfolders (e.g. {str(deeper[0].relative_to(folder))!r}), "
            "not one in each: put one mesh per object directly in one folder (links will do)"
            if deeper
            else ""
        )
        raise MeshError(f"mesh directory {str(folder)!r} holds no {', '.join(MESH_EXTENSIONS)} files{hint}")
    stems = [_name_from_path(p) for p in files]
    out: dict[str, Path] = {}
    for file, stem in zip(files, stems, strict=True):
        name = stem if stems.count(stem) == 1 else f"{stem}_{file.suffix.lower()[1:]}"
        if name in out:
            raise MeshError(f"two files in {str(folder)!r} map to the object name {name!r}")
        out[name] = file
    return MeshDirectory(out, kwargs)

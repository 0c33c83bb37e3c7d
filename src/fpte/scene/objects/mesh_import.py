"""Turn user mesh files (OBJ, STL, PLY) into :class:`ObjectSpec` objects, one at a time or a
whole directory in parallel.

A file is read and repaired (:mod:`~fpte.scene.objects.mesh_read`: NaN vertices, out-of-range and
zero-area faces removed and counted in a warning), made into a closed solid true to its shape
(:mod:`~fpte.scene.objects.mesh_solid`: the union of its closed components, else a
generalized-winding-number remesh; every component, through-hole and open cavity kept, checked
against the winding-number volume), centred at its bounding-box centre, optionally rescaled, stood
on the table (:mod:`~fpte.scene.objects.rest_pose`) and split into convex pieces
(:mod:`~fpte.scene.objects.mesh_decompose`, coacd), because MuJoCo collides with the convex hull of
every mesh geom. The mass is ``density`` times the solid's volume, not the pieces'.

Objects, solids and decompositions are cached (by the file's bytes and the options, by the file's
bytes, by the solid's hash) under :func:`cache_dir`, so a directory loads in seconds the second
time. :func:`load_mesh_directory` and
:func:`survey_mesh_directory` load in worker processes with one progress bar; the survey gives
every mesh an answer (a :class:`MeshReport`, with the error of those refused).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import pickle
import re
import sys
import time
import warnings
from collections.abc import Iterator, Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Literal

import numpy as np
import trimesh

from fpte._defaults import DEFAULT_MESH_DENSITY
from fpte.errors import ConfigError, FpteError, MeshError
from fpte.scene.objects.mesh_decompose import (
    CACHE_ENV as CACHE_ENV,
)
from fpte.scene.objects.mesh_decompose import (
    DECOMPOSE_MAX_FACES as DECOMPOSE_MAX_FACES,
)
from fpte.scene.objects.mesh_decompose import (
    FAST_COACD,
    FASTER_COACD,
    cache_dir,
    coacd_pieces,
    decimated,
)
from fpte.scene.objects.mesh_read import MESH_EXTENSIONS as MESH_EXTENSIONS
from fpte.scene.objects.mesh_read import check_mesh_path, read_mesh_file
from fpte.scene.objects.mesh_solid import Solid, make_solid
from fpte.scene.objects.object_spec import ObjectPart, ObjectSpec
from fpte.scene.objects.rest_pose import REST_POSES, RestPose, rest_rotation

Decomposition = Literal["auto", "coacd", "hull", "none"]
_DECOMPOSITIONS: tuple[str, ...] = ("auto", "coacd", "hull", "none")

# In 'auto' mode a solid that fills more than this share of its hull is taken as convex.
CONVEX_VOLUME_RATIO = 0.95
# Convex pieces smaller than this share of the solid's volume are dropped (slivers upset MuJoCo).
_MIN_PIECE_FRACTION = 1e-4
# The sizes an object may have (largest extent, metres) unless target_size rescales it: a file
# outside them is taken to be in other units.
MIN_EXTENT_M = 0.005
MAX_EXTENT_M = 1.0
_SOLID_CACHE_VERSION = 1
# the convex hull (collision shape and rest pose) is taken of the solid decimated to this many faces
HULL_MAX_FACES = 4000


@dataclass(frozen=True)
class MeshReport:
    """What became of one mesh file: its object ``name`` and ``file``; for a loaded one the
    ``extents_m`` (3,) as it stands, the ``solid_volume_m3``, ``hull_volume_m3``, ``mass_kg``, how it
    was made solid (``solid_method``), the collision shape (``collision``: 'coacd', 'hull' or 'mesh')
    and its ``pieces``; the ``warnings`` it raised; for a refused one the ``error``."""

    name: str
    file: str
    extents_m: tuple[float, float, float] | None = None
    solid_volume_m3: float | None = None
    hull_volume_m3: float | None = None
    mass_kg: float | None = None
    solid_method: str | None = None
    collision: str | None = None
    pieces: int | None = None
    warnings: tuple[str, ...] = ()
    error: str | None = None
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return self.error is None


def _name_from_path(path: Path) -> str:
    stem = re.sub(r"[^A-Za-z0-9_\-]", "_", path.stem)
    return stem if re.match(r"^[A-Za-z]", stem) else f"mesh_{stem}"


def _hull(mesh: trimesh.Trimesh, label: str) -> trimesh.Trimesh:
    with np.errstate(all="ignore"):
        try:
            hull = mesh.convex_hull
            hull_volume = float(hull.volume)
        except Exception as exc:  # qhull fails on flat or collinear input
            raise MeshError(
                f"mesh {label} is degenerate (flat or a line: {exc}); it encloses no volume"
            ) from exc
    if not isinstance(hull, trimesh.Trimesh) or not hull_volume > 1e-10:
        raise MeshError(f"mesh {label} is degenerate: its convex hull encloses (almost) no volume")
    return hull


def _solid_cache_path(path: Path) -> Path:
    h = hashlib.sha256(f"solid:{_SOLID_CACHE_VERSION}".encode())
    h.update(path.read_bytes())
    return cache_dir() / "solids" / f"{h.hexdigest()}.npz"


def _cached_solid(path: Path, label: str) -> tuple[Solid, tuple[str, ...], float]:
    """The solid of the file at ``path``, the repairs made on reading it and the largest extent of
    the raw vertices (m), from the cache or computed (and cached)."""
    check_mesh_path(path)
    cached = _solid_cache_path(path)
    if cached.exists():
        try:
            with np.load(cached) as z:
                meta = json.loads(str(z["meta"]))
                solid = Solid(
                    z["vertices"],
                    z["faces"],
                    meta["method"],
                    meta["volume"],
                    meta["reference"],
                    meta["components"],
                    meta["note"],
                )
                return solid, tuple(meta["repairs"]), float(meta["extent"])
        except (OSError, ValueError, KeyError):
            pass  # a damaged entry is recomputed
    raw = read_mesh_file(path)
    used = raw.vertices[np.unique(raw.faces)]
    extent = float(np.max(used.max(0) - used.min(0)))
    if not extent > 0.0:
        raise MeshError(f"mesh {label} is degenerate: all vertices coincide")
    try:
        solid = make_solid(raw.vertices, raw.faces, label)
    except FpteError:
        raise
    except Exception as exc:  # a geometry library's own failure on a pathological soup
        raise MeshError(
            f"mesh {label}: no closed solid could be made ({type(exc).__name__}: {str(exc)[:200]}); "
            "repair the mesh or export it as closed surfaces"
        ) from exc
    meta = {
        "method": solid.method,
        "volume": solid.volume_m3,
        "reference": solid.reference_volume_m3,
        "components": solid.components,
        "note": solid.note,
        "repairs": list(raw.repairs),
        "extent": extent,
    }
    cached.parent.mkdir(parents=True, exist_ok=True)
    tmp = cached.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(tmp, vertices=solid.vertices, faces=solid.faces, meta=np.array(json.dumps(meta)))
    os.replace(tmp, cached)
    return solid, raw.repairs, extent


def _check_config(
    density: float,
    target_size: float | None,
    decomposition: str,
    coacd_threshold: float,
    max_convex_hull: int,
    coacd_time_cap_s: float,
    rest_pose: str,
) -> None:
    if rest_pose not in REST_POSES:
        raise ConfigError(f"rest_pose {rest_pose!r} is not one of {REST_POSES}")
    if not (math.isfinite(coacd_time_cap_s) and coacd_time_cap_s > 0.0):
        raise ConfigError(f"coacd_time_cap_s must be > 0 s, got {coacd_time_cap_s}")
    if decomposition not in _DECOMPOSITIONS:
        raise ConfigError(f"convex_decomposition {decomposition!r} is not one of {_DECOMPOSITIONS}")
    if not (math.isfinite(density) and density > 0.0):
        raise ConfigError(f"density must be > 0 kg/m^3, got {density}")
    if target_size is not None and not (math.isfinite(target_size) and target_size > 0.0):
        raise ConfigError(f"target_size must be > 0 m or None, got {target_size}")
    if not (math.isfinite(coacd_threshold) and 0.0 < coacd_threshold <= 1.0):
        raise ConfigError(f"coacd_threshold must lie in (0, 1], got {coacd_threshold}")
    if int(max_convex_hull) < 1 and int(max_convex_hull) != -1:
        raise ConfigError(f"max_convex_hull must be >= 1 (or -1: no limit), got {max_convex_hull}")


def _check_units(extent: float, label: str) -> None:
    if not MIN_EXTENT_M <= extent <= MAX_EXTENT_M:
        unit = "millimetres" if extent > MAX_EXTENT_M else "kilometres"
        raise MeshError(
            f"mesh {label} is {extent:.4g} m across; fpte reads metres and takes objects of "
            f"{100 * MIN_EXTENT_M:g} cm to {MAX_EXTENT_M:g} m. Is it in {unit}? Rescale the file "
            "(in Python: load_mesh_object(..., target_size=METRES))"
        )


def _solid_warnings(solid: Solid, repairs: tuple[str, ...], label: str) -> list[str]:
    out = []
    if repairs:
        out.append(
            f"mesh {label}: removed {'; '.join(repairs)} on reading; the solid closes what they leave open"
        )
    if solid.method == "winding-remesh":
        out.append(
            f"mesh {label} is not a set of closed surfaces; closed it by a winding-number remesh "
            f"(volume {1e6 * solid.volume_m3:.4g} cm^3, winding-number estimate "
            f"{1e6 * solid.reference_volume_m3:.4g} cm^3)"
        )
    if solid.note:
        out.append(f"mesh {label}: {solid.note}")
    return out


def _decompose(
    mesh: trimesh.Trimesh, threshold: float, max_convex_hull: int, min_volume: float, cap: float, label: str
) -> list[ObjectPart]:
    """coacd's pieces of the solid: the fast settings, then the faster ones after a timeout; [] when
    both run past ``cap`` (the caller falls back to the hull, with a warning)."""
    for settings in (replace(FAST_COACD, threshold=threshold, max_convex_hull=max_convex_hull), FASTER_COACD):
        pieces = coacd_pieces(mesh, settings, cap, label)
        if pieces is None:
            continue
        parts = []
        for vertices in pieces:
            try:
                part = ObjectPart.convex_mesh(np.asarray(vertices, dtype=np.float64))
            except MeshError:
                continue  # a flat sliver
            if part.volume() >= min_volume:
                parts.append(part)
        if parts:
            return parts
    warnings.warn(
        f"convex decomposition of {label} ran past its {cap:g} s cap twice (fast and faster settings); "
        "using the convex hull (raise coacd_time_cap_s to decompose it)",
        UserWarning,
        stacklevel=4,
    )
    return []


def _load(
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
) -> tuple[ObjectSpec, MeshReport]:
    _check_config(
        density,
        target_size,
        convex_decomposition,
        coacd_threshold,
        max_convex_hull,
        coacd_time_cap_s,
        rest_pose,
    )
    t0 = time.perf_counter()
    file = Path(path)
    label = repr(str(file))
    solid, repairs, raw_extent = _cached_solid(file, label)
    scale = 1.0 if target_size is None else float(target_size) / raw_extent
    if target_size is None:
        _check_units(raw_extent, label)
    notes = _solid_warnings(solid, repairs, label)
    for note in notes:
        warnings.warn(note, UserWarning, stacklevel=3)
    mesh = trimesh.Trimesh(solid.vertices * scale, solid.faces, process=False)
    volume = solid.volume_m3 * scale**3
    lo, hi = mesh.bounds
    mesh.apply_translation(-(lo + hi) / 2.0)
    # the hull of a decimated copy: a dense convex solid's own hull has as many faces as it, and the
    # rest pose's stable-pose search over them took minutes (82k faces: 400 s on a loaded machine)
    hull = _hull(decimated(mesh, HULL_MAX_FACES), label)
    with np.errstate(all="ignore"):
        center_mass = np.asarray(mesh.center_mass, dtype=np.float64)
    R_new_old = rest_rotation(hull, center_mass, rest_pose)
    if not np.allclose(R_new_old, np.eye(3)):
        T = np.eye(4)
        T[:3, :3] = R_new_old
        for m in (mesh, hull):
            m.apply_transform(T)
        lo, hi = mesh.bounds
        for m in (mesh, hull):
            m.apply_translation(-(lo + hi) / 2.0)
    hull_volume = float(hull.volume)
    mode = convex_decomposition
    if mode == "auto":
        mode = "hull" if volume / hull_volume > CONVEX_VOLUME_RATIO else "coacd"
    parts: list[ObjectPart] = []
    collision: str = mode
    if mode == "coacd":
        parts = _decompose(
            mesh, coacd_threshold, int(max_convex_hull), _MIN_PIECE_FRACTION * volume, coacd_time_cap_s, label
        )
    elif mode == "none":
        parts = [ObjectPart.mesh(mesh.vertices, mesh.faces)]
        collision = "mesh"
    if not parts:  # 'hull', or coacd found nothing usable
        parts = [ObjectPart.convex_mesh(hull.vertices)]
        collision = "hull"
    spec = ObjectSpec(
        name=_name_from_path(file) if name is None else name,
        parts=tuple(parts),
        density=float(density),
        explicit_mass=float(density) * volume,
        friction=friction,
        rgba=rgba,
    )
    e = np.asarray(mesh.bounds[1] - mesh.bounds[0], dtype=np.float64)
    report = MeshReport(
        name=spec.name,
        file=str(file),
        extents_m=(float(e[0]), float(e[1]), float(e[2])),
        solid_volume_m3=volume,
        hull_volume_m3=hull_volume,
        mass_kg=float(density) * volume,
        solid_method=solid.method,
        collision=collision,
        pieces=len(parts),
        warnings=tuple(notes),
        seconds=time.perf_counter() - t0,
    )
    return spec, report


_OBJECT_CACHE_VERSION = 2


def _object_entry(file: Path, kwargs: Mapping[str, Any]) -> Path:
    """The object cache entry of ``file`` loaded with ``kwargs``."""
    h = hashlib.sha256(f"object:{_OBJECT_CACHE_VERSION}:{_SOLID_CACHE_VERSION}:".encode())
    h.update(repr(sorted(kwargs.items())).encode())
    h.update(f"{FAST_COACD.key()}|{FASTER_COACD.key()}|{CONVEX_VOLUME_RATIO}|{HULL_MAX_FACES}".encode())
    h.update(file.read_bytes())
    return cache_dir() / "objects" / f"{h.hexdigest()}.pkl"


def _is_cached(name: str, file: Path, kwargs: Mapping[str, Any]) -> bool:
    try:
        return _object_entry(file, {**kwargs, "name": name}).exists()
    except (OSError, FpteError):
        return False


def _load_cached(path: str | os.PathLike[str], **kwargs: Any) -> tuple[ObjectSpec, MeshReport]:
    """`_load`, served from the object cache when the same file was loaded with the same options
    (a directory's second load then takes milliseconds a mesh); its warnings are given again."""
    file = Path(path)
    check_mesh_path(file)
    entry = _object_entry(file, kwargs)
    t0 = time.perf_counter()
    if entry.exists():
        try:
            with entry.open("rb") as fh:
                spec, report = pickle.load(fh)
            if isinstance(spec, ObjectSpec) and isinstance(report, MeshReport):
                for message in report.warnings:
                    warnings.warn(message, UserWarning, stacklevel=3)
                return spec, replace(report, file=str(file), seconds=time.perf_counter() - t0)
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError, TypeError):
            pass  # a damaged or outdated entry is recomputed
    spec, report = _load(file, **kwargs)
    entry.parent.mkdir(parents=True, exist_ok=True)
    tmp = entry.with_suffix(f".{os.getpid()}.tmp")
    with tmp.open("wb") as fh:
        pickle.dump((spec, report), fh)
    os.replace(tmp, entry)
    return spec, report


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

    The file is repaired and made solid as the module doc says (warnings say what was removed and
    how it was closed); the mass is ``density`` times the solid's volume. ``target_size`` rescales
    the mesh so its largest extent equals it. ``convex_decomposition`` picks the collision shape:
    'hull' (one convex hull), 'coacd' (approximate convex decomposition, ``coacd_threshold``
    concavity, at most ``max_convex_hull`` pieces; a try past ``coacd_time_cap_s`` seconds is
    retried with faster settings, then falls back to the hull), 'none' (the solid as one geom;
    MuJoCo collides with its hull) or 'auto' (the hull when the solid fills more than 95% of it,
    else coacd). ``rest_pose`` says how the mesh stands on the table
    (:mod:`~fpte.scene.objects.rest_pose`): 'auto' keeps the file's orientation when the mesh
    stands on it and otherwise turns it onto its most stable face, 'as_given' never turns it,
    'stable' always does.
    """
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # numpy's divide-by-zero inside trimesh
        _check_config(
            density,
            target_size,
            convex_decomposition,
            coacd_threshold,
            max_convex_hull,
            coacd_time_cap_s,
            rest_pose,
        )
        return _load_cached(
            path,
            name=name,
            density=density,
            target_size=target_size,
            convex_decomposition=convex_decomposition,
            coacd_threshold=coacd_threshold,
            max_convex_hull=max_convex_hull,
            coacd_time_cap_s=coacd_time_cap_s,
            friction=friction,
            rgba=rgba,
            rest_pose=rest_pose,
        )[0]


def _report_one(name: str, path: Path, kwargs: dict[str, Any]) -> tuple[MeshReport, ObjectSpec | None]:
    """Load one mesh for a directory; every fpte error becomes the report's ``error``."""
    t0 = time.perf_counter()
    with np.errstate(all="ignore"), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            spec, report = _load_cached(path, name=name, **kwargs)
        except FpteError as exc:
            return MeshReport(
                name=name, file=str(path), error=str(exc), seconds=time.perf_counter() - t0
            ), None
    extra = tuple(
        str(w.message)
        for w in caught
        if issubclass(w.category, UserWarning) and str(w.message) not in report.warnings
    )
    return replace(report, warnings=report.warnings + extra), spec


def _survey(
    files: Mapping[str, Path], kwargs: dict[str, Any], workers: int | None, progress: bool
) -> list[tuple[MeshReport, ObjectSpec | None]]:
    from tqdm import tqdm

    n = len(files)
    workers = max(1, min(n, os.cpu_count() or 1)) if workers is None else int(workers)
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    out: dict[str, tuple[MeshReport, ObjectSpec | None]] = {}
    bar = tqdm(total=n, desc="loading meshes", unit="mesh", disable=not progress, file=sys.stderr)
    try:
        # cached objects load here in milliseconds; only the others go to worker processes
        todo = {}
        for name, path in files.items():
            if workers == 1 or _is_cached(name, path, kwargs):
                out[name] = _report_one(name, path, kwargs)
                bar.update(1)
            else:
                todo[name] = path
        if len(todo) == 1:
            ((name, path),) = todo.items()
            out[name] = _report_one(name, path, kwargs)
            bar.update(1)
        elif todo:
            with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
                futures = {pool.submit(_report_one, name, path, kwargs): name for name, path in todo.items()}
                for fut in as_completed(futures):
                    out[futures[fut]] = fut.result()
                    bar.update(1)
    finally:
        bar.close()
    return [out[name] for name in files]


def survey_mesh_directory(
    directory: str | os.PathLike[str], *, workers: int | None = None, progress: bool = True, **kwargs: Any
) -> list[MeshReport]:
    """A :class:`MeshReport` for every mesh of ``directory`` (named as :func:`load_mesh_directory`
    says), loaded in ``workers`` processes (default: one per core) with one progress bar; a mesh
    that fails gets its error in the report and does not stop the others. Keyword arguments go to
    :func:`load_mesh_object`."""
    return [r for r, _ in _survey(open_mesh_directory(directory, **kwargs).files, kwargs, workers, progress)]


def load_mesh_directory(
    directory: str | os.PathLike[str], *, workers: int | None = None, progress: bool = False, **kwargs: Any
) -> dict[str, ObjectSpec]:
    """Load every OBJ/STL/PLY file directly in ``directory``, keyed by object name, in ``workers``
    processes (default: one per core; ``progress`` shows one bar).

    Names come from file stems; files sharing a stem (``a.obj``, ``a.stl``) are named
    ``a_obj``, ``a_stl``. Keyword arguments go to :func:`load_mesh_object` (except ``name``). Every
    mesh is tried; when some fail, one MeshError lists them all. :func:`open_mesh_directory` is the
    lazy version (loads a mesh when it is asked for); :func:`survey_mesh_directory` reports on every
    mesh without raising.
    """
    results = _survey(open_mesh_directory(directory, **kwargs).files, kwargs, workers, progress)
    failed = [r for r, _ in results if r.error is not None]
    if failed:
        raise MeshError(
            f"{len(failed)} of {len(results)} meshes in {str(directory)!r} could not be loaded: "
            + "; ".join(r.error or "" for r in failed)
        )
    for report, _ in results:
        for message in report.warnings:
            warnings.warn(message, UserWarning, stacklevel=2)
    return {r.name: spec for r, spec in results if spec is not None}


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
    def files(self) -> dict[str, Path]:
        """The mesh file of each object name."""
        return dict(self._files)

    def preload(self, workers: int | None = None, progress: bool = False) -> dict[str, MeshError]:
        """Load every mesh not loaded yet, in ``workers`` processes (default: one per core) with one
        progress bar; the error of each mesh that fails, by name (the others are loaded)."""
        todo = {n: p for n, p in self._files.items() if n not in self._loaded}
        bad: dict[str, MeshError] = {}
        for report, spec in _survey(todo, self._kwargs, workers, progress):
            if spec is None:
                bad[report.name] = MeshError(report.error or f"mesh {report.file!r} did not load")
                continue
            self._loaded[report.name] = spec
            for message in report.warnings:
                warnings.warn(message, UserWarning, stacklevel=2)
        return bad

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

"""A closed solid from any triangle soup, true to the shape the surface bounds.

The reference is the generalized winding number (libigl's ``fast_winding_number``): for a query
point it sums the solid angles of every triangle, so it is 1 inside a closed surface, 0 outside,
and it degrades gracefully (about 1/2 at a gap) where the surface has holes, unwelded seams, separate
panels or self-intersecting overlapping parts. A point is inside where |w| > 1/2; the volume
estimate is the share of a grid's cell centres that are inside.

:func:`make_solid` tries, in order (docs/meshes.md has the measurements behind the choice):

1. ``watertight`` / ``union``: when every connected component is closed (after trimesh fills
   single-triangle holes), the manifold3d union of the components: exact, keeps every part, every
   through-hole and open cavity, and removes the overlaps that would count twice in the mass.
2. ``winding-remesh``: otherwise, marching cubes of the winding number at 1/2 on a grid fine enough
   for the thinnest extent: closes seams, gaps and panels, keeps every component and the holes the
   grid resolves.

A result whose volume differs from the winding-number estimate by more than `VOLUME_TOLERANCE`
is not taken silently: the next candidate is tried, and if none agrees, the one closest to the
estimate is used with a note that says which and why (the loader warns with it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh

from fpte.errors import MeshError

# a solid whose volume differs from the winding-number estimate by more than this share is
# not accepted without a note
VOLUME_TOLERANCE = 0.25
# grid cells of the winding-number volume estimate and of the remesh
ESTIMATE_CELLS = 48**3
REMESH_CELLS = 64**3
# at least this many cells across the thinnest extent of the bounding box
_MIN_CELLS_ACROSS = 10
# soups with more faces are decimated to this many before the winding number is evaluated on a grid
WINDING_MAX_FACES = 30_000
# remeshed components smaller than this share of the solid are dropped (marching-cubes specks)
_MIN_COMPONENT_SHARE = 1e-3
_MIN_VOLUME = 1e-10  # m^3

SOLID_METHODS: tuple[str, ...] = ("watertight", "union", "winding-remesh")


@dataclass(frozen=True)
class Solid:
    """A closed, outward-oriented surface (``vertices`` (V, 3) m, ``faces`` (F, 3)), how it was
    made (one of `SOLID_METHODS`), its volume, the winding-number estimate it was checked against,
    the number of input components, and a note of what was changed beyond that (small holes
    filled; the volume check failed and which solid was used), empty when nothing was."""

    vertices: np.ndarray
    faces: np.ndarray
    method: str
    volume_m3: float
    reference_volume_m3: float
    components: int
    note: str = ""

    def mesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices, self.faces, process=False)


def _grid(lo: np.ndarray, hi: np.ndarray, cells: int, pad: int) -> tuple[list[np.ndarray], float]:
    """Cell-centre coordinates per axis of a grid over [lo, hi] with about ``cells`` cells (at
    least `_MIN_CELLS_ACROSS` across the thinnest side) and ``pad`` cells of margin, and the
    spacing."""
    ext = np.maximum(hi - lo, float(np.max(hi - lo)) / 500.0)  # a flat sheet still gets a grid
    h = float(np.cbrt(np.prod(ext) / cells))
    h = min(h, float(ext.min()) / _MIN_CELLS_ACROSS)
    while np.prod(np.ceil(ext / h) + 2 * pad) > 8 * cells:  # at most 8x the budget
        h *= 1.1
    n = np.ceil(ext / h).astype(int) + 2 * pad
    centre = (lo + hi) / 2.0
    axes = [centre[i] + (np.arange(n[i]) - (n[i] - 1) / 2.0) * h for i in range(3)]
    return axes, h


def _winding(V: np.ndarray, F: np.ndarray, Q: np.ndarray, h: float) -> np.ndarray:
    """|w| of the soup at the query points ``Q`` (N, 3) on a grid of spacing ``h``. Triangles much
    larger than a cell are split first: the fast winding number's tree then separates near from far
    triangles better (3x faster on a 334-face bottle, results within 0.006)."""
    import igl

    edges = np.linalg.norm(V[F] - V[np.roll(F, 1, axis=1)], axis=2).max(axis=1)
    if float(edges.max()) > 4.0 * h and len(F) < WINDING_MAX_FACES:
        try:
            V2, F2 = trimesh.remesh.subdivide_to_size(V, F, max_edge=4.0 * h, max_iter=6)
        except ValueError:  # needs more than 6 rounds: evaluate the soup as it is
            V2, F2 = V, F
        if len(F2) <= 4 * WINDING_MAX_FACES:
            V, F = V2, F2
    with np.errstate(all="ignore"):
        w = igl.fast_winding_number(
            np.ascontiguousarray(V, np.float64), np.ascontiguousarray(F, np.int64), np.ascontiguousarray(Q)
        )
    return np.nan_to_num(np.abs(w), nan=0.0)


def _for_winding(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The soup, decimated to `WINDING_MAX_FACES` where it has more (the winding number's cost
    grows with the faces; a quadric decimation keeps the surface within a fraction of a cell)."""
    if len(F) <= WINDING_MAX_FACES:
        return V, F
    try:
        import fast_simplification

        v2, f2 = fast_simplification.simplify(
            np.asarray(V, np.float32),
            np.asarray(F, np.int32),
            target_reduction=1.0 - WINDING_MAX_FACES / len(F),
        )
    except Exception:  # keep the full soup
        return V, F
    return (np.asarray(v2, np.float64), np.asarray(f2, np.int64)) if len(f2) >= 4 else (V, F)


def winding_volume(V: np.ndarray, F: np.ndarray, cells: int = ESTIMATE_CELLS) -> float:
    """The volume (m^3) of {x : |w(x)| > 1/2} for the generalized winding number w of the soup
    (``V`` (V, 3), ``F`` (F, 3)), counted on a grid of about ``cells`` cell centres."""
    V, F = _for_winding(V, F)
    lo, hi = V[np.unique(F)].min(0), V[np.unique(F)].max(0)
    axes, h = _grid(lo, hi, cells, pad=0)
    Q = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return float(np.count_nonzero(_winding(V, F, Q, h) > 0.5)) * h**3


def winding_remesh(V: np.ndarray, F: np.ndarray, cells: int = REMESH_CELLS) -> tuple[trimesh.Trimesh, float]:
    """A closed surface: marching cubes of the soup's winding number at 1/2 on a grid of about
    ``cells`` cells (specks below `_MIN_COMPONENT_SHARE` of the volume dropped), and the volume of
    the grid's inside corners (the winding-number estimate on that grid)."""
    import igl

    V, F = _for_winding(V, F)
    lo, hi = V[np.unique(F)].min(0), V[np.unique(F)].max(0)
    axes, h = _grid(lo, hi, cells, pad=2)
    nx, ny, nz = (len(a) for a in axes)
    # igl's corner order: x fastest, then y, then z
    Z, Y, X = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    GV = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    S = _winding(V, F, GV, h)
    estimate = float(np.count_nonzero(S > 0.5)) * h**3
    mv, mf, _ = igl.marching_cubes(S, GV, nx, ny, nz, 0.5)
    if len(mf) == 0:
        return trimesh.Trimesh(), estimate
    mesh = trimesh.Trimesh(mv, mf, process=True)
    with np.errstate(all="ignore"):
        if mesh.volume < 0.0:
            mesh.invert()
        parts = mesh.split(only_watertight=False, repair=False)
        total = sum(abs(float(p.volume)) for p in parts)
        keep = [p for p in parts if abs(float(p.volume)) >= _MIN_COMPONENT_SHARE * total]
    if keep and len(keep) != len(parts):
        joined = trimesh.util.concatenate(keep)
        if isinstance(joined, trimesh.Trimesh):
            mesh = joined
    return mesh, estimate


def union_of_components(V: np.ndarray, F: np.ndarray) -> tuple[trimesh.Trimesh, int, int] | None:
    """The manifold3d union of the soup's connected components, their number and the number of
    them whose small holes were filled, or None when one of them is open (after filling
    single-triangle and quad holes) or not a 2-manifold."""
    import manifold3d

    mesh = trimesh.Trimesh(V, F, process=False)
    with np.errstate(all="ignore"):
        comps = mesh.split(only_watertight=False, repair=False)
        solids = []
        filled = 0
        for c in comps:
            if not c.is_watertight:
                filled += 1
                trimesh.repair.fill_holes(c)
                if not c.is_watertight:
                    return None
            if not c.is_winding_consistent:
                trimesh.repair.fix_winding(c)
            if c.volume < 0.0:
                c.invert()
            try:
                solids.append(
                    manifold3d.Manifold(
                        manifold3d.Mesh(np.asarray(c.vertices, np.float32), np.asarray(c.faces, np.uint32))
                    )
                )
            except Exception:  # not an oriented 2-manifold
                return None
    if not solids:
        return None
    out = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add).to_mesh()
    result = trimesh.Trimesh(
        np.asarray(out.vert_properties[:, :3], np.float64), np.asarray(out.tri_verts, np.int64), process=False
    )
    return result, len(comps), filled


def _no_volume(label: str, reference: float) -> MeshError:
    return MeshError(
        f"mesh {label} is degenerate: it encloses no volume (winding-number volume {reference:.3g} m^3); "
        "it is flat, a line, or an open surface without thickness: export it as a closed or thick surface"
    )


def make_solid(V: np.ndarray, F: np.ndarray, label: str = "a mesh") -> Solid:
    """A closed solid of the triangle soup (``V`` (V, 3), ``F`` (F, 3)), as the module doc says;
    MeshError when the soup encloses no volume (an open sheet, a flat or degenerate mesh)."""
    union = union_of_components(V, F)
    note = ""
    if union is not None:
        reference = winding_volume(V, F)
        if not reference > _MIN_VOLUME:
            raise _no_volume(label, reference)
        method = "watertight" if union[1] == 1 else "union"
        if abs(float(union[0].volume) / reference - 1.0) <= VOLUME_TOLERANCE:
            filled = f"filled the small holes of {union[2]} of its {union[1]} components" if union[2] else ""
            return _solid(union[0], method, reference, union[1], filled)
        note = (
            f"the {method} of its closed parts ({1e6 * float(union[0].volume):.4g} cm^3) differs from the "
            f"winding-number volume ({1e6 * reference:.4g} cm^3) by more than {100 * VOLUME_TOLERANCE:.0f}%"
        )
    n_comp = int(trimesh.Trimesh(V, F, process=False).body_count)
    remesh, estimate = winding_remesh(V, F)
    if not estimate > _MIN_VOLUME or not len(remesh.faces) or not remesh.volume > _MIN_VOLUME:
        if union is not None:  # the union is all there is
            return _solid(
                union[0],
                method,
                reference,
                union[1],
                note + "; the winding-number remesh is empty, used the union",
            )
        raise _no_volume(label, estimate)
    reference = estimate if union is None else reference
    if abs(float(remesh.volume) / reference - 1.0) <= VOLUME_TOLERANCE:
        return _solid(
            remesh,
            "winding-remesh",
            reference,
            n_comp,
            note + "; used the winding-number remesh" if note else "",
        )
    tried = [("winding-remesh", remesh, n_comp)] + (
        [(method, union[0], union[1])] if union is not None else []
    )
    best, mesh, n = min(tried, key=lambda t: abs(math.log(float(t[1].volume) / reference)))
    note = (
        f"no solid agrees with the winding-number volume {1e6 * reference:.4g} cm^3 within "
        f"{100 * VOLUME_TOLERANCE:.0f}% ("
        + ", ".join(f"{m}: {1e6 * float(x.volume):.4g} cm^3" for m, x, _ in tried)
        + f"); used the closest, {best}"
    )
    return _solid(mesh, best, reference, n, note)


def _solid(mesh: trimesh.Trimesh, method: str, reference: float, components: int, note: str) -> Solid:
    with np.errstate(all="ignore"):
        volume = float(mesh.volume)
    return Solid(
        np.asarray(mesh.vertices, np.float64),
        np.asarray(mesh.faces, np.int64),
        method,
        volume,
        reference,
        components,
        note,
    )

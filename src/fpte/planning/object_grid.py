"""Which object spheres can be nearest, cell by cell: an exact candidate grid for the compiled
distance kernels.

The observed object is a set of spheres (one per occupied 1 cm voxel of the cloud: 100-600 of
them). The compiled kernels want, for a robot sphere near the object, the object sphere with the
least signed distance ``|x - c_o| - r_o``, and before this grid they compared every one. The grid
covers a cube around the object's bounding sphere; for each cell it lists the object spheres that
can be the nearest for **some** point of the cell: sphere o is listed when its least distance to
the cell, ``dmin(cell, c_o) - r_o``, is at most the smallest greatest distance of any sphere,
``min_o' dmax(cell, c_o') - r_o'`` (plus 1e-9 m for rounding). The nearest sphere of any point in
the cell is then in the list, and so is every sphere tied with it, so a search over the list in
ascending index order returns exactly the sphere (and the distance) that the search over all of
them returns. A point outside the grid is searched over every sphere, and so is one in a cell
wholly outside the ball that the grid is built for (the object's bounding sphere grown by the
pad: the kernels query nothing farther), which lists nothing. Nothing is approximated.

The lists are built once per object cloud, in parallel over the grid's slabs, and cached by the
identity of the world's sphere array, which a `WorldModel` never changes; the build's time is
in `docs/planning.md`.

Each cell also stores a lower bound of the signed distance from any of its points to the
object, ``min_o dmin(cell, c_o) - r_o`` (a cell outside the ball: its least distance to the
bounding sphere), so that a kernel which needs exact distances only below some reach can skip
the search for a point whose cell is already farther (`cell_lower_bound`): the distances it
returns below that reach, and so the planners' trajectories and verdicts, do not change.

Encoding, so the kernels take two arrays: ``grid_f`` float64 [4 + n0 n1 n2] = (corner x, y, z,
1 / cell size, the cells' lower bounds); ``grid_i`` int64 = (n0, n1, n2, 0, starts [n0 n1 n2 +
1], candidates ...), the candidates of cell c at ``grid_i[off + starts[c] : off + starts[c +
1]]`` with ``off = 5 + n0 n1 n2`` (none: the cell lists nothing). An empty grid (no object) is
n0 = n1 = n2 = 0.
"""

from __future__ import annotations

import math

import numpy as np

from fpte.robot.numba_kinematics import HAVE_NUMBA, njit

if HAVE_NUMBA:
    from numba import prange
else:  # pragma: no cover
    prange = range  # type: ignore[misc,assignment]

__all__ = ["CELLS_PER_AXIS", "GRID_PAD_M", "candidate_range", "cell_lower_bound", "object_grid"]

CELLS_PER_AXIS = 24  # the cube's cells per axis (the cell is at least MIN_CELL_M)
MIN_CELL_M = 0.006
# the cube reaches this far beyond the object's bounding sphere (plus the largest robot sphere
# radius): the fabrics kernel searches within its reach (3.6 cm, `FabricsConfig.distance_reach`),
# the verdicts within the margin (a few mm); anything beyond is searched in full, so this is a
# speed setting only (0.25.0: 0.08 m, for a 7.1 cm reach)
GRID_PAD_M = 0.05

_CACHE: list[tuple[object, float, tuple[np.ndarray, np.ndarray]]] = []
_CACHE_SIZE = 8


@njit(cache=True, parallel=True)
def _fill(obj_c, obj_r, lo, h, n, ball_c, ball_r, obj_br, equal, counts, starts, out, lower):  # type: ignore[no-untyped-def]
    """Count each cell's candidates into counts [n^3] and its distance lower bound into
    lower [n^3] (starts is empty) or write the candidates at starts [n^3 + 1] into out. Cells
    wholly outside the ball (centre ball_c, radius ball_r) get none: no query is made there,
    and one that is searches every sphere; their bound is their least distance to the
    object's bounding sphere (radius obj_br about ball_c)."""
    N = obj_c.shape[0]
    for i0 in prange(n):
        dmin = np.empty(N)
        a0 = lo[0] + i0 * h
        for i1 in range(n):
            a1 = lo[1] + i1 * h
            for i2 in range(n):
                a2 = lo[2] + i2 * h
                c = (i0 * n + i1) * n + i2
                g0 = max(a0 - ball_c[0], 0.0, ball_c[0] - a0 - h)
                g1 = max(a1 - ball_c[1], 0.0, ball_c[1] - a1 - h)
                g2 = max(a2 - ball_c[2], 0.0, ball_c[2] - a2 - h)
                if g0 * g0 + g1 * g1 + g2 * g2 > ball_r * ball_r:
                    if starts.shape[0] == 0:
                        counts[c] = 0
                        lower[c] = np.sqrt(g0 * g0 + g1 * g1 + g2 * g2) - obj_br - 1e-9
                    continue
                best_max = np.inf
                for o in range(N):
                    e0 = max(a0 - obj_c[o, 0], 0.0, obj_c[o, 0] - a0 - h)
                    e1 = max(a1 - obj_c[o, 1], 0.0, obj_c[o, 1] - a1 - h)
                    e2 = max(a2 - obj_c[o, 2], 0.0, obj_c[o, 2] - a2 - h)
                    f0 = max(abs(obj_c[o, 0] - a0), abs(obj_c[o, 0] - a0 - h))
                    f1 = max(abs(obj_c[o, 1] - a1), abs(obj_c[o, 1] - a1 - h))
                    f2 = max(abs(obj_c[o, 2] - a2), abs(obj_c[o, 2] - a2 - h))
                    if equal:  # one radius: compare distances, squared
                        dmin[o] = e0 * e0 + e1 * e1 + e2 * e2
                        best_max = min(best_max, f0 * f0 + f1 * f1 + f2 * f2)
                    else:
                        dmin[o] = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2) - obj_r[o]
                        best_max = min(best_max, np.sqrt(f0 * f0 + f1 * f1 + f2 * f2) - obj_r[o])
                bound = (np.sqrt(best_max) + 1e-9) ** 2 if equal else best_max + 1e-9
                k = 0
                least = np.inf
                for o in range(N):
                    least = min(least, dmin[o])
                    if dmin[o] <= bound:
                        if starts.shape[0] > 0:
                            out[starts[c] + k] = o
                        k += 1
                if starts.shape[0] == 0:
                    counts[c] = k
                    # rounded down by 1e-9 m, as the lists are widened by it
                    lower[c] = (np.sqrt(least) - obj_r[0] if equal else least) - 1e-9


def object_grid(
    obj_c: np.ndarray, obj_r: np.ndarray, pad: float, key: object = None
) -> tuple[np.ndarray, np.ndarray]:
    """(grid_f, grid_i) for object spheres (centres [N, 3], radii [N]; world frame) covering
    their bounding sphere grown by ``pad`` metres; see the module doc. With ``key`` (an object
    that identifies these spheres and never changes, e.g. the world's read-only array), the
    grid is cached."""
    if key is not None:
        for k, p, grid in _CACHE:
            if k is key and p == pad:
                return grid
    grid = _build(
        np.ascontiguousarray(obj_c, dtype=np.float64), np.ascontiguousarray(obj_r, dtype=np.float64), pad
    )
    if key is None:
        return grid
    _CACHE.insert(0, (key, pad, grid))
    del _CACHE[_CACHE_SIZE:]
    return grid


def _build(oc: np.ndarray, orad: np.ndarray, pad: float) -> tuple[np.ndarray, np.ndarray]:
    if len(oc) == 0:
        return np.zeros(4), np.zeros(4, dtype=np.int64)
    mid = oc.mean(0)
    br = float(np.max(np.linalg.norm(oc - mid, axis=1) + orad))
    half = br + pad
    h = max(2.0 * half / CELLS_PER_AXIS, MIN_CELL_M)
    n = int(math.ceil(2.0 * half / h))
    lo = mid - 0.5 * n * h
    equal = bool(np.all(orad == orad[0]))
    ball_r = br + pad
    counts = np.zeros(n**3, dtype=np.int64)
    grid_f = np.empty(4 + n**3)
    grid_f[:4] = (lo[0], lo[1], lo[2], 1.0 / h)
    none = np.zeros(0, dtype=np.int64)
    _fill(oc, orad, lo, h, n, mid, ball_r, br, equal, counts, none, none, grid_f[4:])
    starts = np.zeros(n**3 + 1, dtype=np.int64)
    np.cumsum(counts, out=starts[1:])
    cand = np.zeros(int(starts[-1]), dtype=np.int64)
    _fill(oc, orad, lo, h, n, mid, ball_r, br, equal, counts, starts, cand, grid_f[4:])
    grid_i = np.concatenate([np.array([n, n, n, 0], dtype=np.int64), starts, cand])
    return grid_f, grid_i


@njit(cache=True, inline="always")
def _cell(x0, x1, x2, grid_f, grid_i):  # type: ignore[no-untyped-def]
    """The index of the grid cell holding a point, or -1 outside the grid (or no grid)."""
    n0, n1, n2 = grid_i[0], grid_i[1], grid_i[2]
    if n0 > 0:
        inv = grid_f[3]
        i0 = int(math.floor((x0 - grid_f[0]) * inv))
        i1 = int(math.floor((x1 - grid_f[1]) * inv))
        i2 = int(math.floor((x2 - grid_f[2]) * inv))
        if 0 <= i0 < n0 and 0 <= i1 < n1 and 0 <= i2 < n2:
            return (i0 * n1 + i1) * n2 + i2
    return -1


@njit(cache=True, inline="always")
def candidate_range(x0, x1, x2, grid_f, grid_i, n_obj):  # type: ignore[no-untyped-def]
    """(first, end, listed) for a point: the candidates are grid_i[first:end] where listed,
    else every object sphere first..end-1 (the point is outside the grid)."""
    c = _cell(x0, x1, x2, grid_f, grid_i)
    if c >= 0:
        off = 5 + grid_i[0] * grid_i[1] * grid_i[2]
        first, end = off + grid_i[4 + c], off + grid_i[5 + c]
        if end > first:  # a listed cell holds at least the nearest sphere
            return first, end, True
    return 0, n_obj, False


@njit(cache=True, inline="always")
def cell_lower_bound(x0, x1, x2, grid_f, grid_i):  # type: ignore[no-untyped-def]
    """A lower bound of the object's signed distance at a point: its cell's (module doc);
    -inf outside the grid or where there is no object."""
    c = _cell(x0, x1, x2, grid_f, grid_i)
    return grid_f[4 + c] if c >= 0 else -np.inf

"""Compiled kernels of the heuristic's second round (``HeuristicConfig.compiled_stages2``, on
top of ``compiled``; data jobs made before them turn it off and replay bit for bit), and the
switch to them (`enabled`). With them the checks of `fpte.grasp.stages._evaluate` look only at
the candidates still in the running, and theta_g is solved only for those that pass theta_p's.

- The hand: `fpte.grasp.fused_hand` (the fingertip IK bit for bit with less work, the hand's
  spheres at its solutions, the self clearance one configuration at a time).
- `region_status` is the facet test of `fpte.grasp.geometry.ConvexRegion.clear_of`, sphere by
  sphere, stopping at the first facet that clears a sphere and at the first sphere that
  blocks a row of them; only spheres outside every facet plane by less than their radius need
  the distance to the surface samples (the caller's k-d tree).
- `wall_contacts` is `fpte.grasp.rim._wall_contacts` as a loop over the lines and the points
  (the point tests as there; distances computed directly, so a point at the edge of the tube
  can fall the other way at float64 round-off, as in `fpte.grasp.fused.cloud_contacts`).
- Not compiled, in `fpte.grasp.parts`: `_paying_cut` bounds each cut from below before its
  hulls are built (the same parts).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from fpte.grasp.fused_hand import HandKernels, kernels_of
from fpte.robot.numba_kinematics import HAVE_NUMBA, njit

if HAVE_NUMBA:
    from numba import prange
else:  # pragma: no cover
    prange = range  # type: ignore[misc,assignment]

if TYPE_CHECKING:
    from fpte.grasp.heuristic import HeuristicConfig

__all__ = [
    "HandKernels",
    "cloud_contacts",
    "enabled",
    "kernels_of",
    "region_status",
    "rigid",
    "wall_contacts",
]


def enabled(cfg: HeuristicConfig) -> bool:
    """Whether ``cfg`` takes the second round (``compiled`` and ``compiled_stages2``, where
    numba is installed; a config pickled before the field existed has none: the first round)."""
    return bool(cfg.compiled and getattr(cfg, "compiled_stages2", False) and HAVE_NUMBA)


# ---------------------------------------------------------------------- convex region
@njit(cache=True, parallel=True)
def _region_kernel(x, r, A, b, center, radius, stop_rows, status, plane_out, row):  # type: ignore[no-untyped-def]
    M, S = x.shape[0], x.shape[1]
    n_f = A.shape[0]
    for m in prange(M):
        row[m] = 1
        hint = 0  # the facet that cleared the last sphere: neighbouring spheres share it
        for s in range(S):
            x0, x1, x2 = x[m, s, 0], x[m, s, 1], x[m, s, 2]
            rr = r[m, s]
            c0, c1, c2 = x0 - center[0], x1 - center[1], x2 - center[2]
            if not np.sqrt(c0 * c0 + c1 * c1 + c2 * c2) <= radius + rr:
                status[m, s] = 1  # far from the region
                continue
            pl = -np.inf  # the largest facet value, in any order (a max is exact)
            for j in range(n_f):
                k = hint + j if hint + j < n_f else hint + j - n_f
                v = x0 * A[k, 0] + x1 * A[k, 1] + x2 * A[k, 2] + b[k]
                if v > pl:
                    pl = v
                    if pl > rr:  # the facet plane alone clears it
                        hint = k
                        break
            plane_out[m, s] = pl
            if pl > rr:
                status[m, s] = 1
            elif pl <= 0.0:  # inside: the signed distance is the plane's, not above r
                status[m, s] = 0
                row[m] = 0
                if stop_rows:
                    break
            else:  # outside by less than r: the surface samples decide
                status[m, s] = 2
                if row[m] == 1:
                    row[m] = 2


def region_status(
    A: np.ndarray,
    b: np.ndarray,
    center: np.ndarray,
    radius: float,
    x: np.ndarray,
    r: np.ndarray,
    stop_rows: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Spheres x [M, S, 3] of radii r [M, S] against the polytope ``A x + b <= 0`` inside the
    ball (center, radius) -> (status [M, S]: 1 clear, 0 inside, 2 outside by less than its
    radius (the surface samples decide); with ``stop_rows`` only up to a row's first 0; the
    facet-plane value [M, S] where the status is 2; per row [M]: 0 some sphere inside, else 1
    every sphere clear, else 2)."""
    M, S = x.shape[:2]
    status = np.full((M, S), 3, dtype=np.int8)
    plane = np.zeros((M, S))
    row = np.ones(M, dtype=np.int8)
    if M and S:
        f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
        _region_kernel(
            f64(x), f64(r), f64(A), f64(b), f64(center), float(radius), stop_rows, status, plane, row
        )
    return status, plane, row


# ---------------------------------------------------------------------- cloud contacts
@njit(cache=True, parallel=True)
def _contacts_kernel(a, z, side, pts, nrm, radius, min_facing, best_idx, best_t):  # type: ignore[no-untyped-def]
    M, F = a.shape[0], a.shape[1]
    N = pts.shape[0]
    r2 = radius * radius
    for m in prange(M):
        z0, z1, z2 = z[m, 0], z[m, 1], z[m, 2]
        zn = np.empty(N)
        for i in range(N):
            zn[i] = z0 * nrm[i, 0] + z1 * nrm[i, 1] + z2 * nrm[i, 2]
        facing = np.empty(N, dtype=np.int64)
        n_facing = 0
        for f in range(F):
            a0, a1, a2 = a[m, f, 0], a[m, f, 1], a[m, f, 2]
            sf = side[f]
            if f == 0 or sf != side[f - 1]:  # the points facing this side, ascending
                n_facing = 0
                for i in range(N):
                    if not sf * zn[i] <= min_facing:
                        facing[n_facing] = i
                        n_facing += 1
            best, bi, bt = -np.inf, -1, 0.0
            for q in range(n_facing):
                i = facing[q]
                d0, d1, d2 = pts[i, 0] - a0, pts[i, 1] - a1, pts[i, 2] - a2
                t = d0 * z0 + d1 * z1 + d2 * z2
                perp2 = d0 * d0 + d1 * d1 + d2 * d2 - t * t
                if perp2 < r2 and sf * t > best:
                    best, bi, bt = sf * t, i, t
            best_idx[m, f] = bi
            best_t[m, f] = bt


def cloud_contacts(
    points: np.ndarray,
    normals_cloud: np.ndarray,
    a: np.ndarray,
    z_dir: np.ndarray,
    side: np.ndarray,
    radius: float,
    contacts: np.ndarray,
    normals: np.ndarray,
    min_facing: float = 0.5,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`fpte.grasp.fused.cloud_contacts` (its numbers, bit for bit), each line's facing test
    made once per candidate and side instead of per line and point."""
    M, F = a.shape[:2]
    idx = np.empty((M, F), dtype=np.int64)
    t = np.empty((M, F))
    f64 = lambda x: np.ascontiguousarray(x, dtype=np.float64)  # noqa: E731
    args = (f64(a), f64(z_dir), f64(side), f64(points), f64(normals_cloud))
    _contacts_kernel(*args, float(radius), float(min_facing), idx, t)
    found = idx >= 0
    c = a + t[..., None] * z_dir[:, None, :]
    contacts = np.where(found[..., None], c, contacts)
    normals = np.where(found[..., None], normals_cloud[np.maximum(idx, 0)], normals)
    return contacts, normals, found


@njit(cache=True)  # too little work per row for threads
def _rigid_kernel(R, p, x, out):  # type: ignore[no-untyped-def]
    for m in range(x.shape[0]):
        for s in range(x.shape[1]):
            for i in range(3):
                out[m, s, i] = (
                    R[m, i, 0] * x[m, s, 0] + R[m, i, 1] * x[m, s, 1] + R[m, i, 2] * x[m, s, 2] + p[m, i]
                )


def rigid(R: np.ndarray, p: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``R x + p`` for rotations R [M, 3, 3], translations p [M, 3] and points x [M, S, 3]."""
    out = np.empty(x.shape)
    f64 = lambda v: np.ascontiguousarray(v, dtype=np.float64)  # noqa: E731
    if out.size:
        _rigid_kernel(f64(R), f64(p), f64(x), out)
    return out


# ---------------------------------------------------------------------- rim contacts
@njit(cache=True, parallel=True)
def _wall_kernel(a, z, score_sign, side, digit_inner, pts, nrm, inner, outer, radius, window, min_facing,
                 best_idx, found):  # fmt: skip  # type: ignore[no-untyped-def]
    M, F = a.shape[0], a.shape[1]
    N = pts.shape[0]
    r2 = radius * radius
    for m in prange(M):
        z0, z1, z2 = z[m, 0], z[m, 1], z[m, 2]
        sg = score_sign[m]
        for f in range(F):
            a0, a1, a2 = a[m, f, 0], a[m, f, 1], a[m, f, 2]
            sf = side[f]
            want_inner = digit_inner[m, f]
            best, bi, ok = -np.inf, 0, False
            for i in range(N):
                if not (inner[i] if want_inner else outer[i]):
                    continue
                if not sf * (z0 * nrm[i, 0] + z1 * nrm[i, 1] + z2 * nrm[i, 2]) > min_facing:
                    continue
                d0, d1, d2 = pts[i, 0] - a0, pts[i, 1] - a1, pts[i, 2] - a2
                t = d0 * z0 + d1 * z1 + d2 * z2
                if not abs(t) < window:
                    continue
                if not d0 * d0 + d1 * d1 + d2 * d2 - t * t < r2:
                    continue
                if sg * t > best:
                    best, bi, ok = sg * t, i, True
            best_idx[m, f] = bi
            found[m, f] = ok


def wall_contacts(
    points: np.ndarray,
    normals: np.ndarray,
    inner: np.ndarray,
    outer: np.ndarray,
    a: np.ndarray,
    z_dir: np.ndarray,
    score_sign: np.ndarray,
    side: np.ndarray,
    digit_inner: np.ndarray,
    radius: float,
    window: float,
    min_facing: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The compiled `fpte.grasp.rim._wall_contacts`: (contacts, normals [M, F, 3], found [M, F])."""
    M, F = a.shape[:2]
    idx = np.zeros((M, F), dtype=np.int64)
    found = np.zeros((M, F), dtype=np.bool_)
    f64 = lambda v: np.ascontiguousarray(v, dtype=np.float64)  # noqa: E731
    b_ = lambda v: np.ascontiguousarray(v, dtype=np.bool_)  # noqa: E731
    if M:
        args = (f64(a), f64(z_dir), f64(score_sign), f64(side), b_(digit_inner), f64(points), f64(normals))
        _wall_kernel(*args, b_(inner), b_(outer), float(radius), float(window), float(min_facing), idx, found)
    return points[idx], normals[idx], found

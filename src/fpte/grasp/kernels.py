"""Compiled kernels of the grasp heuristic's stages (numba), where numpy would build large
[candidates x fingers x cloud points] or [lines x facets] tables only to take one extreme.

- `clip_lines`: lines against a convex polytope, one loop over the facets per line.
- `region_status`: spheres against a polytope, sphere by sphere, stopping at the first facet
  that clears a sphere and (``stop_rows``) at the first sphere that blocks a row of them; only
  spheres outside every facet plane by less than their radius need the distance to the surface
  samples (the caller's k-d tree).
- `cloud_contacts`: along each contact line, the cloud point within a tube of it whose normal
  faces the finger and lies farthest along the finger's side (the first on ties).
- `wall_contacts`: the rim family's contacts on a wall's faces (`fpte.grasp.rim`).
- `rigid`: ``R x + p`` for a batch of frames.

Distances are computed directly (not through matrix products), so the numpy references of the
tests (``tests/grasp/stages_reference.py``) agree to float64 round-off: a point at the edge of a
tube can fall the other way there.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from fpte._kernel_cache import install

install()  # fpte's cache locator, before any kernel is defined

__all__ = ["clip_lines", "cloud_contacts", "region_status", "rigid", "wall_contacts"]


# ---------------------------------------------------------------------- convex region
@njit(cache=True, parallel=True)
def _clip_kernel(a, d, A, b, hit, t_in, t_out, i_in, i_out):  # type: ignore[no-untyped-def]
    N, M = a.shape[0], A.shape[0]
    for n in prange(N):
        best_in, best_out, ki, ko = -np.inf, np.inf, 0, 0
        par_out = False
        for m in range(M):
            num = -(a[n, 0] * A[m, 0] + a[n, 1] * A[m, 1] + a[n, 2] * A[m, 2] + b[m])
            den = d[n, 0] * A[m, 0] + d[n, 1] * A[m, 1] + d[n, 2] * A[m, 2]
            if den < -1e-12:
                t = num / den
                if t > best_in:
                    best_in, ki = t, m
            elif den > 1e-12:
                t = num / den
                if t < best_out:
                    best_out, ko = t, m
            elif num < 0:
                par_out = True
        t_in[n], t_out[n], i_in[n], i_out[n] = best_in, best_out, ki, ko
        hit[n] = best_in <= best_out and not par_out and np.isfinite(best_in) and np.isfinite(best_out)


def clip_lines(A: np.ndarray, b: np.ndarray, a: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, ...]:
    """Lines ``a + t d`` (a, d [..., 3]) against the polytope ``A x + b <= 0`` -> (hit, t_in,
    t_out, normal_in, normal_out): where each line enters and leaves and the facet normals there."""
    a, d = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(d, dtype=np.float64))
    shape = a.shape[:-1]
    af = np.ascontiguousarray(a.reshape(-1, 3))
    df = np.ascontiguousarray(d.reshape(-1, 3))
    N = af.shape[0]
    hit = np.zeros(N, dtype=np.bool_)
    t_in, t_out = np.empty(N), np.empty(N)
    i_in, i_out = np.zeros(N, dtype=np.int64), np.zeros(N, dtype=np.int64)
    if N:
        A64, b64 = np.ascontiguousarray(A, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64)
        _clip_kernel(af, df, A64, b64, hit, t_in, t_out, i_in, i_out)
    return (
        hit.reshape(shape),
        t_in.reshape(shape),
        t_out.reshape(shape),
        A[i_in].reshape(*shape, 3),
        A[i_out].reshape(*shape, 3),
    )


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
    """Contacts from the cloud ``points`` [N, 3] with ``normals_cloud`` [N, 3]: along each line
    ``a[m, f] + t z_dir[m]``, the point within ``radius`` of it with the largest ``side[f] * t``
    among those whose normal faces the finger (``side[f] * n . z_dir > min_facing``). Lines
    without such points keep the given ``contacts`` / ``normals`` [M, F, 3]. Returns
    (contacts, normals, found [M, F])."""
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
    """Contacts on a wall along lines ``a[m, f] + t z_dir[m]`` (t = 0 at the pinch centre):
    points within ``radius`` of the line and ``window`` of t = 0, of the digit's face (``inner``
    where ``digit_inner[m, f]``, else ``outer``), whose normal faces the digit
    (``side[f] n . z > min_facing``); the one with the largest ``score_sign[m] * t``.
    Returns (contacts, normals [M, F, 3], found [M, F])."""
    M, F = a.shape[:2]
    idx = np.zeros((M, F), dtype=np.int64)
    found = np.zeros((M, F), dtype=np.bool_)
    f64 = lambda v: np.ascontiguousarray(v, dtype=np.float64)  # noqa: E731
    b_ = lambda v: np.ascontiguousarray(v, dtype=np.bool_)  # noqa: E731
    if M:
        args = (f64(a), f64(z_dir), f64(score_sign), f64(side), b_(digit_inner), f64(points), f64(normals))
        _wall_kernel(*args, b_(inner), b_(outer), float(radius), float(window), float(min_facing), idx, found)
    return points[idx], normals[idx], found

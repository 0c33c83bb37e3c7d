"""Geometry of an observed object cloud: PCA normals and a convex region (polytope) with line
clipping, sphere checks and signed distances; used by the grasp heuristic's families. The
clipping and the sphere checks run in the compiled kernels of `fpte.grasp.kernels`."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt
from scipy.spatial import ConvexHull, QhullError, cKDTree

import fpte.grasp.kernels as kernels
from fpte._validate import as_array
from fpte.errors import PerceptionError

__all__ = ["ConvexRegion", "estimate_normals"]


def estimate_normals(points: npt.ArrayLike, k: int, center: npt.ArrayLike | None = None) -> np.ndarray:
    """Unit normals [N, 3] of a cloud [N, 3]: smallest PCA axis of the k nearest neighbours,
    oriented away from ``center`` (default: the cloud's centroid)."""
    pts = as_array(points, (None, 3), "points")
    n = pts.shape[0]
    if n < 3:
        raise PerceptionError(f"points: need at least 3 points to estimate normals, got {n}")
    k = int(min(k, n))
    _, idx = cKDTree(pts).query(pts, k=k)
    nb = pts[idx]  # [N, k, 3]
    d = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", d, d)
    _, vecs = np.linalg.eigh(cov)  # ascending eigenvalues
    normals = vecs[:, :, 0]
    c = pts.mean(axis=0) if center is None else as_array(center, (3,), "center")
    flip = np.einsum("ni,ni->n", normals, pts - c) < 0
    normals[flip] *= -1.0
    return normals


@dataclass(frozen=True, eq=False)
class ConvexRegion:
    """A convex polytope ``{x : A x + b <= 0}`` (unit outward normals ``A`` [M, 3]) and points
    sampled on its surface (for distances outside it)."""

    A: np.ndarray  # [M, 3]
    b: np.ndarray  # [M]
    center: np.ndarray  # [3] centre of the bounding box
    upper: np.ndarray  # [3] the bounding box's upper corner
    surface: np.ndarray  # [P, 3] samples of the boundary, about ``spacing`` apart
    spacing: float

    @classmethod
    def from_points(cls, points: npt.ArrayLike, spacing: float = 0.003) -> ConvexRegion:
        pts = as_array(points, (None, 3), "points")
        try:
            hull = ConvexHull(pts)
        except QhullError:
            try:
                hull = ConvexHull(pts, qhull_options="QJ")
            except QhullError as exc:
                raise PerceptionError(
                    f"the object cloud ({len(pts)} points) spans no volume; it cannot bound the object"
                ) from exc
        eq = hull.equations
        tri = pts[hull.simplices]  # [M, 3, 3]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        counts = np.ceil(area / spacing**2).astype(int) + 1
        rng = np.random.default_rng(0)  # fixed: the region is a function of the points
        u = rng.uniform(size=(int(counts.sum()), 2))
        flip = u.sum(axis=1) > 1
        u[flip] = 1 - u[flip]
        t = np.repeat(tri, counts, axis=0)
        surf = t[:, 0] + u[:, :1] * (t[:, 1] - t[:, 0]) + u[:, 1:] * (t[:, 2] - t[:, 0])
        surf = np.concatenate([surf, pts[hull.vertices]])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        return cls(
            A=eq[:, :3].copy(),
            b=eq[:, 3].copy(),
            center=0.5 * (lo + hi),
            upper=hi,
            surface=surf,
            spacing=float(spacing),
        )

    @cached_property
    def _tree(self) -> cKDTree:
        return cKDTree(self.surface)

    def signed_distance(self, x: np.ndarray) -> np.ndarray:
        """Signed distance of x [..., 3] to the boundary (< 0 inside): exact inside; outside,
        the distance to the nearest surface sample less half the sampling spacing (within
        about one spacing of the true distance, and never below the facet-plane bound)."""
        plane = np.max(x @ self.A.T + self.b, axis=-1)
        outside = plane > 0
        out = plane.copy()
        if np.any(outside):
            dist, _ = self._tree.query(x[outside])
            out[outside] = np.maximum(dist - 0.5 * self.spacing, plane[outside])
        return out

    @cached_property
    def _radius(self) -> float:
        return float(np.max(np.linalg.norm(self.surface - self.center, axis=1)))

    def clear_of(self, x: np.ndarray, r: npt.ArrayLike) -> np.ndarray:
        """Whether spheres at x [..., 3] of radius r (broadcasting to ``x[..., 0]``) are clear
        of the region (``signed_distance > r``), compiled (`fpte.grasp.kernels.region_status`):
        spheres far from the region are not looked at closely, the facet planes come first
        (stopping at the first facet that clears a sphere), and only spheres outside the
        planes by less than their radius look up the surface samples."""
        x = np.asarray(x, dtype=float)
        r = np.broadcast_to(np.asarray(r, dtype=float), x.shape[:-1])
        rows = x.reshape(-1, x.shape[-2] if x.ndim > 1 else 1, 3)
        rr = r.reshape(rows.shape[:2])
        status, plane, _ = kernels.region_status(self.A, self.b, self.center, self._radius, rows, rr, False)
        out = status == 1
        ask = status == 2
        if np.any(ask):
            dist, _ = self._tree.query(rows[ask])
            out[ask] = np.maximum(dist - 0.5 * self.spacing, plane[ask]) > rr[ask]
        return out.reshape(x.shape[:-1])

    def all_clear(self, x: np.ndarray, r: npt.ArrayLike) -> np.ndarray:
        """``clear_of(x, r).all(axis=-1)`` for rows of spheres x [M, S, 3] (r broadcasting to
        [M, S]), compiled as `clear_of`, and a row stops at its first sphere inside."""
        r = np.broadcast_to(np.asarray(r, dtype=float), x.shape[:-1])
        status, plane, row = kernels.region_status(self.A, self.b, self.center, self._radius, x, r)
        out = row == 1
        ask = (status == 2) & (row == 2)[:, None]
        if np.any(ask):
            dist, _ = self._tree.query(x[ask])
            ok = np.maximum(dist - 0.5 * self.spacing, plane[ask]) > r[ask]
            fail = np.zeros(len(out), bool)
            fail[np.nonzero(ask)[0][~ok]] = True
            out |= (row == 2) & ~fail
        return out

    def clip_lines(self, a: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, ...]:
        """Lines ``a + t d`` (a, d [..., 3]) against the polytope, compiled
        (`fpte.grasp.kernels.clip_lines`).

        Returns (hit [...], t_in [...], t_out [...], normal_in [..., 3], normal_out [..., 3]):
        the parameters where each line enters and leaves and the facet normals there.
        """
        return kernels.clip_lines(self.A, self.b, a, d)

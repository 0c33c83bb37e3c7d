"""Rim (wall-pinch) grasps of objects with an open, concave top: bowls, cups, mugs.

The convex hull that :mod:`fpte.grasp.heuristic` takes for the occupied region fills a bowl's
hollow, so its pinches across the whole object find no room on a bowl. This family pinches the
wall instead, at a point of the rim:

1. *Detection* (:func:`detect_open_top`). The camera looks down at the table from above-front,
   so it sees into an open top: observed points that lie well below the top (``z_top``), inside
   the horizontal outline of the top band (the rim: the points within `BAND` of the top) and
   deep inside the hull of the observed points (extruded to their lowest; a convex object's
   visible surface lies on it). Enough of them (`MIN_CAVITY_POINTS`, `MIN_CAVITY_FRACTION`,
   `DETECT_DEPTH`, `DETECT_SD`, `MIN_OPEN_DEPTH`) make an open top; without one nothing here
   runs and the proposals are those of the convex families, bit for bit.
2. *Faces.* The normals are turned toward the camera (``view_point``): every observed point
   faces it, so this says which side of the surface is air. Points of the hollow whose normal
   looks at the axis (or up) are the *inner face*; those looking away from it the *outer face*
   (a flared wall's outside, seen under the rim, lies as deep in the extruded hull as the
   inner face does); points seen edge-on (`GRAZING_COS`) are neither. The outer face is mostly
   unseen from above (a flared bowl's entirely): the inner face moved out by the wall's
   thickness, estimated from the rim band's width, stands in. Both faces are completed by the
   cloud's 180-degree copy, as for the convex families.
3. *Occupancy* (`ConcaveOccupancy`): the hull of all these points (not extruded to the table)
   less the *cavity*, the space above the inner face within its horizontal outline. A sphere
   is clear if it is outside the hull, or if its centre is in the cavity and it keeps its
   radius from every point: a thumb inside the bowl is allowed, a finger in the wall is not
   (the wall is thinner than the hand's spheres and both its faces are points).
4. *Poses*: a rim point of the top band, the pinch axis (palm ``z``) across the wall there,
   radial and tilted down outward by `AXIS_TILT_DEG` (toward the wall's normal), the pinch
   centre `DEPTH_RANGE` below the top, the palm normal roughly down (rolled about the axis by
   up to `ROLL_DEG`). Half the candidates put the thumb inside the wall and the fingers outside
   (the palm over the opening), half the other way round (the palm outside the rim); 1 to 3
   fingers.
5. *Contacts* on the wall's points: along each digit's line, the points of its side's face
   within `WINDOW` of the pinch centre whose normal faces the digit, away from the other face
   (`CLEAN_FRACTION` of the wall: a normal estimated across a thin rim mixes both); the outer
   digits take the outermost, the inner ones the point nearest the wall (compiled:
   `fpte.grasp.kernels.wall_contacts`). The digits back off
   (``theta_p``) and squeeze (``theta_g``) along the pinch axis.
6. The shared stages of :func:`fpte.grasp.shape.evaluate` (fingertip IK, buried-fingertip
   and collision checks), with the concave occupancy and `TOUCH_PENETRATION`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
import numpy.typing as npt
from scipy.spatial import ConvexHull, QhullError, cKDTree

import fpte.grasp.kernels as kernels
from fpte.grasp.geometry import ConvexRegion
from fpte.grasp.shape import (
    Candidates,
    Checks,
    FamilyDraw,
    ProposalContext,
    Shape,
    central_fingers,
    digits,
    evaluate,
    finger_offsets,
)
from fpte.scene.scene_config import CameraConfig

__all__ = ["ConcaveOccupancy", "OpenTop", "RimFamily", "detect_open_top", "rim_candidates"]

BAND = 0.006  # the top band (rim): points within this of the top
INNER_DEPTH = 0.0025  # inner-surface points lie at least this deep inside the hull, ...
INNER_BELOW_TOP = 0.003  # ... this far below the top and ...
INNER_MARGIN = 0.002  # ... this far inside the top band's horizontal outline
DETECT_DEPTH = 0.01  # an open top needs inner points this far below the top, ...
DETECT_SD = 0.005  # ... this deep in the hull, ...
MIN_CAVITY_POINTS = 30  # ... at least this many of them ...
MIN_CAVITY_FRACTION = 0.03  # ... and this share of the observed cloud
MIN_OPEN_DEPTH = 0.015  # and the deepest of them this far below the top
DEPTH_RANGE = (0.008, 0.022)  # pinch centre below the top
AXIS_TILT_DEG = (-10.0, 25.0)  # pinch axis below the horizontal, outward
ROLL_DEG = 30.0  # palm normal's roll about the pinch axis, off straight down
X_RANGE = (0.05, 0.09)  # contacts' depth from the palm face along the palm normal
WINDOW = 0.03  # contacts within this of the pinch centre along the axis
FLOOR_RADIUS = 0.008  # the cavity's floor under x: the highest inner point this close in xy
MIN_FACING = 0.5  # a contact's normal . the digit's line direction (signed)
WALL_RANGE = (0.003, 0.012)  # the estimated wall thickness is kept within this
FACE_COS = 0.8  # inner: normal . radial < FACE_COS - 1 (or n_z > FACE_COS); outer: > 1 - FACE_COS
GRAZING_COS = 0.2  # points seen closer to edge-on than this belong to neither face
CLEAN_FRACTION = 0.4  # contacts at least this share of the wall from the other face
TOUCH_PENETRATION = 0.008  # touch_penetration of the rim family (at least)


class _Polygon:
    """A convex polygon ``{x : A x + b <= 0}`` from 2D points (None if they span no area)."""

    def __init__(self, A: np.ndarray, b: np.ndarray) -> None:
        self.A, self.b = A, b

    @classmethod
    def hull_of(cls, xy: np.ndarray) -> _Polygon | None:
        if len(xy) < 3:
            return None
        try:
            eq = ConvexHull(xy).equations
        except QhullError:
            return None
        return cls(eq[:, :2].copy(), eq[:, 2].copy())

    def inside(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        return np.asarray(np.max(xy @ self.A.T + self.b, axis=-1) <= -margin)


@dataclass(frozen=True, eq=False)
class ConcaveOccupancy:
    """The object as the hull of its completed cloud less the open cavity (see the module doc)."""

    hull: ConvexRegion
    opening: _Polygon  # horizontal outline of the inner surface
    inner_points: np.ndarray  # [C, 3]
    points: np.ndarray  # [N, 3] the completed cloud with the estimated outer face

    @cached_property
    def _inner_xy(self) -> cKDTree:
        return cKDTree(self.inner_points[:, :2])

    @cached_property
    def tree(self) -> cKDTree:
        return cKDTree(self.points)

    def floor(self, xy: np.ndarray) -> np.ndarray:
        """Height of the inner surface under xy [..., 2]: the highest inner point within
        `FLOOR_RADIUS` (inf where there is none: not in the cavity)."""
        k = min(16, len(self.inner_points))
        flat = xy.reshape(-1, 2)
        d, idx = self._inner_xy.query(flat, k=k, distance_upper_bound=FLOOR_RADIUS)
        d, idx = d.reshape(len(flat), k), idx.reshape(len(flat), k)
        z = np.where(
            np.isfinite(d), self.inner_points[np.minimum(idx, len(self.inner_points) - 1), 2], -np.inf
        )
        h = z.max(axis=1)
        return np.where(np.isfinite(h), h, np.inf).reshape(xy.shape[:-1])

    def in_cavity(self, x: np.ndarray) -> np.ndarray:
        """Whether the points x [..., 3] lie in the open cavity (above the inner surface)."""
        out = self.opening.inside(x[..., :2])
        if np.any(out):
            out[out] = x[out][:, 2] > self.floor(x[out][:, :2])
        return out

    def all_clear(self, x: np.ndarray, r: npt.ArrayLike) -> np.ndarray:
        """Whether every sphere of each row of spheres x [M, S, 3] of radii r is clear of the
        object: outside the hull (`ConvexRegion.clear_of`), or centred in the cavity and at
        least r from every cloud point. A row with a sphere in the hull and outside the
        opening's outline fails without the cavity's floor and the cloud looked at."""
        r = np.broadcast_to(np.asarray(r, dtype=float), x.shape[:-1])
        rest = ~self.hull.clear_of(x, r)
        fail = np.zeros(len(x), bool)
        if np.any(rest):
            row = np.nonzero(rest)[0]
            xs, rs = x[rest], r[rest]
            inside = self.opening.inside(xs[:, :2])
            fail[row[~inside]] = True
            look = inside & ~fail[row]
            if np.any(look):
                xl = xs[look]
                ok = xl[:, 2] > self.floor(xl[:, :2])
                if np.any(ok):
                    dist, _ = self.tree.query(xl[ok])
                    ok[ok] = dist > rs[look][ok]
                fail[row[look][~ok]] = True
        return ~fail


@dataclass(frozen=True, eq=False)
class OpenTop:
    """An open, concave top found in the cloud (world frame)."""

    axis_xy: np.ndarray  # [2] the vertical axis through the completed cloud's centre
    z_top: float
    depth: float  # of the deepest inner point below the top
    wall: float  # estimated wall thickness
    points: np.ndarray  # [N, 3] the completed cloud and the estimated outer face of the wall
    normals: np.ndarray  # [N, 3] outward on the outer surface, into the cavity on the inner one
    inner: np.ndarray  # [N] inner-surface points where contacts may be
    outer: np.ndarray  # [N] outer-surface points where contacts may be (neither: the rim's top)
    rim: np.ndarray  # [R, 3] points of the top band
    occupancy: ConcaveOccupancy


def detect_open_top(shape: Shape, n_observed: int, view_point: npt.ArrayLike) -> OpenTop | None:
    """The open top of ``shape`` (from :func:`fpte.grasp.shape.estimate_shape`; its first
    ``n_observed`` points are the observed ones, the rest their turned copy), seen from the
    camera at ``view_point`` [3] (world), or None."""
    pts, nrm = shape.points, shape.normals
    obs = pts[:n_observed]
    z_top = float(np.quantile(obs[:, 2], 0.99))
    band = pts[pts[:, 2] >= z_top - BAND]
    outline = _Polygon.hull_of(obs[obs[:, 2] >= z_top - BAND, :2])
    if outline is None:
        return None
    # depth inside the hull of the observed points alone, extruded down: a convex object's
    # visible surface lies on it (the turned copy need not fit an object that is not symmetric)
    floor = obs.copy()
    floor[:, 2] = obs[:, 2].min()
    try:
        eq = ConvexHull(np.concatenate([obs, floor])).equations
    except QhullError:
        return None
    sd = np.max(obs @ eq[:, :3].T + eq[:, 3], axis=1)
    below = z_top - obs[:, 2]
    within = outline.inside(obs[:, :2], INNER_MARGIN)
    deep = within & (below >= DETECT_DEPTH) & (sd < -DETECT_SD)
    if deep.sum() < max(MIN_CAVITY_POINTS, MIN_CAVITY_FRACTION * n_observed):
        return None
    if below[deep].max() < MIN_OPEN_DEPTH:
        return None
    lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    axis_xy = 0.5 * (lo + hi)
    # inner or outer face: every observed point faces the camera, so its normal turned toward
    # the camera says which side is air; the inner face looks at the axis (or up: the bottom),
    # the outer one away from it (a flared wall's outside, seen under the rim, is as deep
    # inside the extruded hull as the inner face is)
    n_obs = nrm[:n_observed].copy()
    ray = np.asarray(view_point, dtype=float) - obs
    cos_view = np.einsum("ni,ni->n", n_obs, ray) / np.maximum(np.linalg.norm(ray, axis=1), 1e-9)
    n_obs[cos_view < 0] *= -1.0
    seen = np.abs(cos_view) > GRAZING_COS  # a surface seen edge-on has a normal of either sign
    radial = obs[:, :2] - axis_xy
    radial /= np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-9)
    n_rad = np.einsum("ni,ni->n", n_obs[:, :2], radial)
    bottom = n_obs[:, 2] > FACE_COS
    outer_obs = (n_rad > 1.0 - FACE_COS) & ~bottom & seen
    facing_in = (n_rad < FACE_COS - 1.0) | bottom
    inner_obs = within & (below >= INNER_BELOW_TOP) & (sd < -INNER_DEPTH) & facing_in & seen
    inner = np.concatenate([inner_obs, inner_obs])  # the turned copy keeps the order
    opening = _Polygon.hull_of(pts[inner, :2])
    if opening is None:
        return None
    n_back = n_obs.copy()
    n_back[:, :2] *= -1.0
    normals = np.concatenate([n_obs, n_back])
    # the outer face of the wall is mostly unseen from above (a flared bowl hides it nearly
    # entirely): the inner surface moved out by the wall's thickness stands in, the rim band's
    # width (horizontal, hence times the normal's horizontal part for a flared wall)
    d_in, _ = cKDTree(pts[inner, :2]).query(band[:, :2])
    wall = float(np.clip(np.quantile(d_in, 0.95), *WALL_RANGE))
    n_in = normals[inner]
    offset = np.maximum(wall * np.linalg.norm(n_in[:, :2], axis=1), WALL_RANGE[0])
    outer_pts = pts[inner] - offset[:, None] * n_in
    all_pts = np.concatenate([pts, outer_pts])
    all_n = np.concatenate([normals, -normals[inner]])
    all_inner = np.concatenate([inner, np.zeros(len(outer_pts), bool)])
    # the outer face: the estimate and the points outside the opening (not the inner face
    # just under the rim, too shallow to count as inner)
    away = ~inner & (np.concatenate([outer_obs, outer_obs]) | ~opening.inside(pts[:, :2], -0.5 * wall))
    all_outer = np.concatenate([away, np.ones(len(outer_pts), bool)])
    occupancy = ConcaveOccupancy(ConvexRegion.from_points(all_pts), opening, pts[inner], all_pts)
    # contacts only where the two faces are apart: a point with a point of the other face
    # within part of the wall's thickness has a normal of both (PCA across a thin rim)
    near_other = []
    for mine, other in ((all_inner, all_outer), (all_outer, all_inner)):
        d_other = np.full(len(all_pts), np.inf)
        if np.any(other) and np.any(mine):
            d_other[mine], _ = cKDTree(all_pts[other]).query(all_pts[mine])
        near_other.append(d_other < CLEAN_FRACTION * wall)
    all_inner &= ~near_other[0]
    all_outer &= ~near_other[1]
    return OpenTop(
        axis_xy=axis_xy,
        z_top=z_top,
        depth=float(below[deep].max()),
        wall=wall,
        points=all_pts,
        normals=all_n,
        inner=all_inner,
        outer=all_outer,
        rim=band,
        occupancy=occupancy,
    )


def rim_candidates(
    ctx: ProposalContext, top: OpenTop, M: int, rng: np.random.Generator
) -> tuple[Candidates, dict[str, int]]:
    """M rim-pinch candidates through every stage (as `fpte.grasp.surface.candidates`)."""
    hand, cfg = ctx.hand, ctx.cfg
    F = hand.n_tips
    thumb, fingers, _ = digits(hand, ctx.theta0, cfg)
    check = Checks(M)
    rp = top.rim[rng.integers(len(top.rim), size=M)]
    radial = rp[:, :2] - top.axis_xy
    rn = np.linalg.norm(radial, axis=1)
    check("rim: rim point on the axis", rn > 1e-3)
    r3 = np.zeros((M, 3))
    r3[:, :2] = radial / np.maximum(rn, 1e-9)[:, None]
    up = np.array([0.0, 0.0, 1.0])
    thumb_in = rng.random(M) < 0.5  # the thumb inside the wall, the fingers outside
    s = np.where(thumb_in, 1.0, -1.0)  # palm z outward (thumb inside) or inward
    beta = np.deg2rad(rng.uniform(*AXIS_TILT_DEG, size=M))[:, None]
    alpha = np.deg2rad(rng.uniform(-ROLL_DEG, ROLL_DEG, size=M))[:, None]
    depth = rng.uniform(*DEPTH_RANGE, size=M)
    x_c = rng.uniform(*X_RANGE, size=M)
    count = rng.integers(1, len(fingers) + 1, size=M)
    spacing = rng.uniform(cfg.min_finger_spacing, cfg.finger_spacing, size=M)
    depth = np.minimum(depth, top.depth - 0.005)
    check("rim: too shallow", depth > 0.004)
    w = np.cos(beta) * r3 - np.sin(beta) * up  # across the wall, outward and down
    z_h = s[:, None] * w
    x0 = -(np.cos(beta) * up + np.sin(beta) * r3)  # down, normal to the axis
    tang = np.cross(up, r3)
    x_h = np.cos(alpha) * x0 + np.sin(alpha) * tang
    y_h = np.cross(z_h, x_h)
    R = np.stack([x_h, y_h, z_h], axis=2)
    c = rp - depth[:, None] * up  # the pinch centre
    p = c - x_c[:, None] * x_h - cfg.pinch_offset * z_h - cfg.thumb_lateral * y_h
    # contact lines along z: the thumb's through the pinch centre, the fingers' beside it
    y_lines = np.zeros((M, F))
    active = np.zeros((M, F), bool)
    active[:, thumb] = True
    for k in range(1, len(fingers) + 1):
        sel = count == k
        unit = finger_offsets(k, 1.0)
        for j, f in enumerate(central_fingers(fingers, k)):
            y_lines[sel, f] = unit[j] * spacing[sel]
            active[sel, f] = True
    keep = check.keep()
    R, p, c, z_h, y_h = R[keep], p[keep], c[keep], z_h[keep], y_h[keep]
    s, thumb_in, active, y_lines = s[keep], thumb_in[keep], active[keep], y_lines[keep]
    a = c[:, None, :] + y_lines[:, :, None] * y_h[:, None, :]
    is_thumb = np.arange(F) == thumb
    digit_inner = is_thumb[None, :] == thumb_in[:, None]
    side = np.where(is_thumb, -1.0, 1.0)
    contacts, c_normals, found = kernels.wall_contacts(
        top.points, top.normals, top.inner, top.outer, a, z_h, s, side, digit_inner,
        cfg.contact_tube_radius, WINDOW, MIN_FACING,
    )  # fmt: skip
    active &= found
    check("rim: no wall contact", active[:, thumb] & active[:, fingers].any(axis=1))
    # the digits back off and squeeze along the pinch axis, across the wall
    c_normals = side[None, :, None] * z_h[:, None, :]
    n = -R[:, :, 0]
    flags = np.zeros(len(R), bool)
    # the segmented walls of the library's bowls have ridges inside; a fingertip touching the
    # inner face between them comes closer to the ridge next to it than to a convex face
    cfg_rim = replace(cfg, touch_penetration=max(cfg.touch_penetration, TOUCH_PENETRATION))
    occ = top.occupancy
    out, rejected = evaluate(ctx, R, p, n, flags, contacts, c_normals, active, occ, occ.tree, check, cfg_rim)
    return out, {f"rim: {k}" if not k.startswith("rim: ") else k: v for k, v in rejected.items()}


class RimFamily:
    """Wall pinches of an open top (`detect_open_top`), on a generator of their own."""

    tag: str | None = "rim"

    def __init__(self, ctx: ProposalContext, top: OpenTop) -> None:
        self.ctx, self.top = ctx, top
        self.rng = np.random.default_rng([ctx.cfg.seed, 1])

    @classmethod
    def of(cls, ctx: ProposalContext) -> RimFamily | None:
        """The family for this cloud, or None where it shows no open top (or ``rim_grasps`` is
        off). The camera is at ``cfg.view_point``, by default the scene's fixed one."""
        if not ctx.cfg.rim_grasps:
            return None
        view = ctx.cfg.view_point if ctx.cfg.view_point is not None else CameraConfig().pos
        top = detect_open_top(ctx.shape, len(ctx.points), view)
        return None if top is None else cls(ctx, top)

    def draw(self, M: int) -> FamilyDraw:
        c, rejected = rim_candidates(self.ctx, self.top, M, self.rng)
        return FamilyDraw(c, rejected, M)

"""The part family of the grasp heuristic: pinches of one convex part of a non-convex object.

The heuristic's shape estimate (:mod:`fpte.grasp.heuristic`) is one convex hull of the cloud
and its copy turned about the vertical axis. On an object made of parts side by side, a
hammer's head and handle, a dumbbell's weights and bar, an L-shaped stack, that estimate fails
twice: the turned copy puts a second head at the handle's end, and the hull bridges the space
between the parts, so every pinch either closes on air or is refused for hitting the bridge.

Here the *observed* cloud is first cut into parts by vertical planes (the objects stand on a
table): a set is cut where the two halves' hulls, each extruded down to the table, fill
clearly less volume than the set's hull (`SplitConfig.gain`), and the halves are cut again,
up to `SplitConfig.max_parts` parts. Each part is completed and hulled on its own (the turned
copy about the part's own centre), and the heuristic's pinches are drawn on it, as on a whole
object, with the collision checks against the union of all the parts' hulls and the
buried-fingertip check against all the parts' points. Where no cut pays (boxes, cylinders, a
mug, whose handle adds little to its hull) nothing of this runs, and the proposals are
bit-identical to those without it. (`_paying_cut` bounds each cut's volumes from below first
and builds its two hulls only where the bound pays; the exhaustive search it replaces is the
test oracle, ``tests/grasp/stages_reference.py``.)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt
from scipy.spatial import ConvexHull, QhullError, cKDTree

import fpte.grasp.surface as surface
from fpte.errors import FpteError
from fpte.grasp.config import HeuristicConfig, SplitConfig
from fpte.grasp.shape import Candidates, FamilyDraw, ProposalContext, Shape, estimate_shape

__all__ = ["PartFamily", "Parts", "SplitConfig", "part_candidates", "split_parts"]


def _extruded_volume(points: np.ndarray, floor_z: float) -> float:
    """Volume of the hull of the points and their shadow on the plane z = floor_z (inf where
    the points span no volume: such a part is never cut off)."""
    floor = points.copy()
    floor[:, 2] = floor_z
    try:
        vol = float(ConvexHull(np.concatenate([points, floor])).volume)
    except QhullError:
        return float("inf")
    return vol if vol > 0 else float("inf")


def _directions() -> np.ndarray:
    """Up, and 12 directions each around the horizon and 45 degrees above it [25, 3]."""
    a = np.arange(12) * (np.pi / 6)
    ring = np.stack([np.cos(a), np.sin(a), np.zeros(12)], axis=1)
    up = np.sqrt(0.5) * (ring + np.array([0.0, 0.0, 1.0]))
    return np.concatenate([[[0.0, 0.0, 1.0]], ring, up])


# the points of a side of a cut extreme in these bound its extruded hull from below (`_paying_cut`)
_BOUND_DIRECTIONS = _directions()


def _paying_cut(points: np.ndarray, floor_z: float, cfg: SplitConfig) -> tuple[np.ndarray, float] | None:
    """The vertical cut of ``points`` whose halves' extruded hulls fill the least volume, where
    it pays: (mask of one half, volume ratio to the whole's hull at most ``cfg.gain``), or None
    (no cut pays, or none keeps ``min_points`` on both sides). A cut is first bounded from below by
    the hulls of each side's points extreme in `_BOUND_DIRECTIONS` (a subset's hull lies
    inside the side's; on the library's objects within some 15 % of it), and the exact
    volumes, computed as there, are only built where that bound is at most ``cfg.gain``."""
    xy = points[:, :2] - points[:, :2].mean(axis=0)
    _, vecs = np.linalg.eigh(xy.T @ xy)
    whole = _extruded_volume(points, floor_z)
    if not np.isfinite(whole):
        return None
    best: tuple[np.ndarray, float] | None = None
    for axis in vecs.T:
        s = xy @ axis
        for c in np.quantile(s, np.linspace(0.1, 0.9, cfg.cuts)):
            left = s < c
            n_left = int(left.sum())
            if min(n_left, len(s) - n_left) < cfg.min_points:
                continue
            bound = 0.0
            for side in (points[left], points[~left]):
                v = _extruded_volume(side[np.unique(np.argmax(side @ _BOUND_DIRECTIONS.T, axis=0))], floor_z)
                bound += v if np.isfinite(v) else 0.0  # a flat subset bounds nothing
            if bound / whole > cfg.gain * (1.0 + 1e-9):  # (the margin: the hulls' round-off)
                continue
            ratio = (
                _extruded_volume(points[left], floor_z) + _extruded_volume(points[~left], floor_z)
            ) / whole
            if ratio <= cfg.gain and (best is None or ratio < best[1]):
                best = (left, ratio)
    return best


@dataclass(frozen=True, eq=False)
class Parts:
    """The observed cloud cut into parts (each an index array into the observed points) and
    the completed shape of each part; the union of their hulls is the occupancy."""

    indices: tuple[np.ndarray, ...]
    shapes: tuple[Shape, ...]

    def all_clear(self, x: np.ndarray, r: npt.ArrayLike) -> np.ndarray:
        """``clear_of(x, r).all(axis=-1)`` for rows of spheres x [M, S, 3], compiled
        (`ConvexRegion.all_clear`); a row that hits one part is not tested against the next."""
        r = np.broadcast_to(np.asarray(r, dtype=float), x.shape[:-1])
        out = np.ones(len(x), bool)
        rows = np.arange(len(x))
        for s in self.shapes:
            if not len(rows):
                break
            ok = s.region.all_clear(x[rows], r[rows])
            out[rows[~ok]] = False
            rows = rows[ok]
        return out

    @cached_property
    def tree(self) -> cKDTree:
        """Every part's completed points."""
        return cKDTree(np.concatenate([s.points for s in self.shapes]))


def split_parts(
    points: np.ndarray,
    heuristic: HeuristicConfig,
    table_z: float | None,
    cfg: SplitConfig | None = None,
) -> Parts | None:
    """Cut the observed cloud ``points`` [N, 3] (world) into parts, or None where no cut pays."""
    cfg = cfg or SplitConfig()
    floor_z = float(points[:, 2].min() if table_z is None else min(table_z, points[:, 2].min()))
    pieces = [np.arange(len(points))]
    while len(pieces) < cfg.max_parts:
        found = []
        for i, idx in enumerate(pieces):
            cut = _paying_cut(points[idx], floor_z, cfg)
            if cut is not None and cut[1] <= cfg.gain:
                found.append((cut[1], i, cut[0]))
        if not found:
            break
        _, i, left = min(found, key=lambda f: f[0])
        idx = pieces.pop(i)
        pieces[i:i] = [idx[left], idx[~left]]
    if len(pieces) == 1:
        return None
    shapes = []
    for idx in pieces:
        try:
            shapes.append(estimate_shape(points[idx], heuristic, table_z))
        except FpteError:  # a part too flat to bound: the cut is not trusted
            return None
    return Parts(indices=tuple(pieces), shapes=tuple(shapes))


def part_candidates(
    ctx: ProposalContext, parts: Parts, M: int, rng: np.random.Generator
) -> tuple[Candidates, dict[str, int]]:
    """About M candidates (shared among the parts, by their number of points) through every
    stage of `fpte.grasp.surface.candidates`, each part's pinches against all the parts."""
    sizes = np.array([len(i) for i in parts.indices], float)
    counts = np.maximum(np.round(M * sizes / sizes.sum()).astype(int), 1)
    outs: list[Candidates] = []
    rejected: dict[str, int] = {}
    for shape, m in zip(parts.shapes, counts, strict=True):
        c, rej = surface.candidates(ctx, shape, int(m), rng, parts, parts.tree)
        outs.append(c)
        for k, v in rej.items():
            key = f"part: {k}"
            rejected[key] = rejected.get(key, 0) + v
    merged = {k: np.concatenate([o[k] for o in outs]) for k in outs[0]}
    return merged, rejected


class PartFamily:
    """Pinches of one part at a time, where the cloud cuts into parts (`split_parts`)."""

    tag: str | None = "part"

    def __init__(self, ctx: ProposalContext, parts: Parts) -> None:
        self.ctx, self.parts = ctx, parts
        self.rng = np.random.default_rng([ctx.cfg.seed, 2])

    @classmethod
    def of(cls, ctx: ProposalContext) -> PartFamily | None:
        """The family for this cloud, or None where no cut pays (or ``part_grasps`` is off)."""
        if not ctx.cfg.part_grasps:
            return None
        parts = split_parts(ctx.points, ctx.cfg, ctx.table_z)
        return None if parts is None else cls(ctx, parts)

    def draw(self, M: int) -> FamilyDraw:
        c, rejected = part_candidates(self.ctx, self.parts, M, self.rng)
        return FamilyDraw(c, rejected, len(c["valid"]))

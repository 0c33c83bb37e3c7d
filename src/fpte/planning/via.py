"""Via poses in front of an overhead obstacle: the way into a shelf.

A reactive planner pulled straight at a palm target under a shelf board brings the palm to the
shelf's open side at the target's height, and there the wrist and the forearm, which would
have to come in horizontally, meet the board or its front edge (`benchmarks/shelf_reach.py`).
A via pose is the target's pose moved horizontally, towards the robot's base, until the palm
is out from under every box of the world, and raised into the room under the box: the planner
first goes there, in open space, with the hand already turned as the grasp needs, then slides
in above the target (the second via, where there is room for it) and comes down onto it, so
that the open fingers pass over the object rather than into its side.

`via_poses` gives one per target whose palm has a box above it (the box's footprint, widened
by ``clearance``, holds the palm's ``(x, y)`` and its bottom face is above the palm); targets
with nothing overhead (every target on an open table) get none, so planners that read them
plan exactly as they would without.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpte._validate import as_array
from fpte.errors import ConfigError


@dataclass(frozen=True)
class ViaConfig:
    """``clearance`` (m): how far beyond a box's footprint the via puts the palm;
    ``max_shift`` (m): the longest horizontal move from the target (targets deeper under a box
    get no via); ``step`` (m): the resolution of the move; ``switch_position`` (m) and
    ``switch_rotation`` (rad): how near the via the palm must come before the planner turns to
    the next pose (a copy that comes to rest short of a via turns to the next pose too);
    ``headroom`` (m): kept between a raised via and the box above it; ``max_raise`` (m): the
    most a via is raised above its target; ``extra_horizon_s`` (s): how much longer a rollout
    with vias may run (the way round is longer: on the `low-deep` shelf the 5 s horizon cut
    off copies that 8 s brought in)."""

    clearance: float = 0.10
    max_shift: float = 0.60
    step: float = 0.02
    switch_position: float = 0.03
    switch_rotation: float = 0.35
    headroom: float = 0.12
    max_raise: float = 0.08
    extra_horizon_s: float = 3.0

    def __post_init__(self) -> None:
        vals = (
            self.clearance, self.max_shift, self.step, self.switch_position, self.switch_rotation,
            self.headroom, self.max_raise, self.extra_horizon_s,
        )  # fmt: skip
        if not all(np.isfinite(v) and v > 0 for v in vals) or self.step > self.max_shift:
            raise ConfigError(f"ViaConfig: every field finite and > 0, step <= max_shift; got {self}")


def _overhead(
    p_world: np.ndarray, centers: np.ndarray, rotations: np.ndarray, halves: np.ndarray, clearance: float
) -> np.ndarray:
    """[N] the height (m) from the point p [N, 3] up to the lowest bottom face of a box above
    it whose footprint (its extent in the world's x and y, widened by ``clearance``) holds the
    point's (x, y); inf where no box is overhead."""
    if centers.shape[0] == 0:
        return np.full(p_world.shape[0], np.inf)
    ext = np.einsum("bij,bj->bi", np.abs(rotations), halves)  # [B, 3] world-axis half extents
    d = p_world[:, None, :] - centers[None]  # [N, B, 3]
    inside = np.all(np.abs(d[..., :2]) <= ext[None, :, :2] + clearance, axis=-1)
    gap = -d[..., 2] - ext[None, :, 2]  # [N, B] up from the point to the box's bottom face
    return np.where(inside & (gap > 0), gap, np.inf).min(axis=1)


def world_boxes(world: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A `WorldModel`'s boxes: centres [B, 3], rotations [B, 3, 3], half sizes [B, 3]."""
    c = np.asarray(getattr(world, "box_centers", np.zeros((0, 3))), dtype=float).reshape(-1, 3)
    R = np.asarray(getattr(world, "box_rotations", np.zeros((0, 3, 3))), dtype=float).reshape(-1, 3, 3)
    h = np.asarray(getattr(world, "box_half_sizes", np.zeros((0, 3))), dtype=float).reshape(-1, 3)
    return c, R, h


def overhead_room(points_world: np.ndarray, world: object, clearance: float = 0.0) -> np.ndarray:
    """[N] the height (m) from each point up to the lowest box of ``world`` above it (its
    footprint widened by ``clearance``); inf where nothing is overhead."""
    p = as_array(points_world, (None, 3), "points_world")
    return _overhead(p, *world_boxes(world), clearance)


def via_poses(
    Ts_world_palm: np.ndarray, world: object, T_world_base: np.ndarray, config: ViaConfig | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``(Ts_world_via [K, 2, 4, 4], n_via [K] int)`` for palm targets ``Ts_world_palm`` in
    ``world`` (a `WorldModel`: its boxes are what is overhead; the table, below every palm,
    never is). The vias keep their target's rotation. The first is the target moved
    horizontally towards the base's origin by the shortest multiple of ``step`` that leaves
    the palm out from under every box, and raised by ``min(max_raise, room - headroom)``
    (``room``: from the target up to the box above it); where that raise is at least 1 cm the
    second is the target raised by as much (``n_via`` 2), else there is one. Where no shift up
    to ``max_shift`` leaves the palm in the open, and where nothing is overhead, ``n_via`` is 0;
    unused entries hold the target itself."""
    cfg = config or ViaConfig()
    T = as_array(Ts_world_palm, (None, 4, 4), "Ts_world_palm")
    base = as_array(T_world_base, (4, 4), "T_world_base")
    c, R, h = world_boxes(world)
    K = T.shape[0]
    out = np.repeat(T[:, None], 2, axis=1)
    n_via = np.zeros(K, dtype=np.int64)
    p = T[:, :3, 3]
    room = _overhead(p, c, R, h, cfg.clearance)
    covered = np.isfinite(room)
    if not covered.any():
        return out, n_via
    raise_ = np.where(covered, np.clip(room - cfg.headroom, 0.0, cfg.max_raise), 0.0)
    raise_ = np.where(raise_ >= 0.01, raise_, 0.0)
    toward = base[:2, 3][None] - p[:, :2]  # [K, 2] horizontal direction to the base
    n = np.linalg.norm(toward, axis=1, keepdims=True)
    toward = np.where(n > 1e-9, toward / np.maximum(n, 1e-9), 0.0)
    todo = covered & (n[:, 0] > 1e-9)
    for s in np.arange(cfg.step, cfg.max_shift + 1e-9, cfg.step):
        if not todo.any():
            break
        q = p[todo].copy()
        q[:, :2] += s * toward[todo]
        free = ~np.isfinite(_overhead(q, c, R, h, cfg.clearance))
        rows = np.flatnonzero(todo)[free]
        out[rows, 0, :3, 3] = q[free]
        out[rows, :, 2, 3] += raise_[rows, None]
        out[rows, 1, :2, 3] = p[rows, :2]
        n_via[rows] = np.where(raise_[rows] > 0.0, 2, 1)
        todo[rows] = False
    out[n_via < 2, 1] = T[n_via < 2]
    return out, n_via

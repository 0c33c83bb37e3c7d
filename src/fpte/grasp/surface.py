"""The heuristic's own pinch family: approaches along surface normals and straight down.

Palm poses approach along ``-normal`` of sampled points of the completed cloud (palm normal =
-surface normal) or top-down (palm normal = world down), each with a roll about the approach
axis and a standoff from the surface, the pinch axis through (near) the object's centre, raised
toward the top for side approaches. The thumb's contact line passes the pinch centre along the
finger direction, the fingers' lines beside it (fewer, closer together, on narrow objects); the
fingers take the farthest cloud point near their line, the thumb the nearest, where the hull's
exit / entry point stands in for an unseen face. Then the shared stages (`fpte.grasp.shape.evaluate`).
The part family (`fpte.grasp.parts`) draws these pinches on each part (`candidates`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

import fpte.grasp.kernels as kernels
from fpte.grasp.config import HeuristicConfig
from fpte.grasp.geometry import ConvexRegion
from fpte.grasp.shape import (
    Candidates,
    Checks,
    FamilyDraw,
    Occupancy,
    ProposalContext,
    Shape,
    central_fingers,
    digits,
    evaluate,
    finger_offsets,
)

__all__ = ["SurfaceFamily", "candidates"]


def _frames_from_normals(n: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Palm rotations [M, 3, 3] with x = -n and the finger direction z rolled about x."""
    x = -n
    ref = np.where(np.abs(n[:, 2:3]) > 0.95, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 1.0]]))
    e1 = ref - np.sum(ref * x, axis=1, keepdims=True) * x
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(x, e1)
    z = np.cos(roll)[:, None] * e1 + np.sin(roll)[:, None] * e2
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2)


def _sample_approaches(
    shape: Shape, cfg: HeuristicConfig, M: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Approach normals n [M, 3] (palm normal = -n), rolls [M], top-down flags [M]."""
    n_top = int(round(M * cfg.top_down_fraction))
    cos_max = np.cos(np.deg2rad(cfg.max_approach_tilt_deg))
    allowed = shape.normals[:, 2] >= cos_max  # palm normal (-n) within the tilt of world down
    normals = np.zeros((M, 3))
    normals[:, 2] = 1.0
    top = np.zeros(M, bool)
    top[:n_top] = True
    if M > n_top:
        if not np.any(allowed):
            top[:] = True
        else:
            pick = rng.choice(np.flatnonzero(allowed), size=M - n_top, replace=True)
            normals[n_top:] = shape.normals[pick]
    phase = rng.uniform(0, 2 * np.pi, size=M)
    rolls = phase + 2 * np.pi * rng.integers(0, cfg.n_rolls, size=M) / cfg.n_rolls
    return normals, rolls, top


@dataclass(frozen=True)
class _PalmPoses:
    """M candidate palm poses (world) and where their contacts lie along the palm normal."""

    n: np.ndarray  # [M, 3] approach normal (palm normal = -n)
    R: np.ndarray  # [M, 3, 3] palm rotations
    p: np.ndarray  # [M, 3] palm-site positions
    x_c: np.ndarray  # [M] depth of the contact lines from the palm face, along the palm normal
    top: np.ndarray  # [M] top-down family
    hit: np.ndarray  # [M] the pinch axis meets the object
    deep_enough: np.ndarray  # [M] the contacts lie below the surface


def _palm_poses(
    shape: Shape,
    cfg: HeuristicConfig,
    M: int,
    rng: np.random.Generator,
    table_z: float | None,
    tip_radius: float,
) -> _PalmPoses:
    reg = shape.region
    n, roll, top = _sample_approaches(shape, cfg, M, rng)
    R = _frames_from_normals(n, roll)
    y_h, z_h = R[:, :, 1], R[:, :, 2]
    # the pinch axis: a line along -n through the object's centre, jittered sideways
    jit = rng.normal(0.0, cfg.center_jitter, size=(M, 2))
    q = reg.center + jit[:, :1] * y_h + jit[:, 1:] * z_h
    # side approaches pinch anywhere from the centre up to near the top: the palm is wider than
    # a short object is tall, so a pinch at half height can put the palm into the table
    up = np.array([0.0, 0.0, 1.0]) - n[:, 2:3] * n
    room = max(float(reg.upper[2] - reg.center[2]) - cfg.side_top_margin, 0.0)
    q += np.where(top, 0.0, rng.uniform(0.0, room, size=M))[:, None] * up
    far = 1.0  # start the axis outside the object
    hit, t_in, t_out, _, _ = reg.clip_lines(q + far * n, -n)
    thickness = np.where(hit, t_out - t_in, 0.0)
    surface = q + (far - np.where(hit, t_in, 0.0))[:, None] * n  # where the axis meets it
    standoff = rng.uniform(*cfg.standoff_range, size=M)
    depth = np.clip(cfg.contact_depth_fraction * thickness, *cfg.contact_depth_range)
    depth = np.minimum(depth, thickness - 0.005)
    if table_z is not None:  # low objects: keep the fingertips off the table (pinch higher up)
        above = surface[:, 2] - table_z - tip_radius - cfg.table_clearance - 0.002
        depth = np.where(n[:, 2] > 1e-3, np.minimum(depth, above / np.maximum(n[:, 2], 1e-3)), depth)
    x_c = np.clip(standoff + depth, *cfg.contact_x_range)
    # palm face `standoff` off the surface; the pinch centre (x_c, thumb_lateral, pinch_offset)
    # of the palm frame on the axis
    p = surface + standoff[:, None] * n - cfg.pinch_offset * z_h - cfg.thumb_lateral * y_h
    return _PalmPoses(n=n, R=R, p=p, x_c=x_c, top=top, hit=hit, deep_enough=x_c - standoff > 0.004)


def _contact_lines(
    reg: ConvexRegion, poses: _PalmPoses, fingers: list[int], F: int, thumb: int, cfg: HeuristicConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Origins [M, F, 3] (world) of the contact lines, which run along the palm's z, and which
    fingers take part [M, F]. The thumb's line passes the pinch centre; the fingers' lines are
    spread sideways as far as the object's width allows, fewer fingers on narrow objects."""
    M = len(poses.p)
    x_h, y_h, z_h = poses.R[:, :, 0], poses.R[:, :, 1], poses.R[:, :, 2]
    centre = poses.p + poses.x_c[:, None] * x_h + cfg.thumb_lateral * y_h + cfg.pinch_offset * z_h
    lhit, l_in, l_out, _, _ = reg.clip_lines(centre, y_h)
    half = np.where(lhit, np.minimum(-l_in, l_out), 0.0)  # to the nearer lateral side
    y_lines = np.zeros((M, F))
    active = np.zeros((M, F), bool)
    active[:, thumb] = True
    assigned = np.zeros(M, bool)
    margin = 0.004
    for count in range(len(fingers), 0, -1):
        if count > 1:  # narrower objects: the spacing shrinks down to min_finger_spacing
            sp = np.minimum(cfg.finger_spacing, (half - margin) / ((count - 1) / 2))
            fits = ~assigned & (sp >= cfg.min_finger_spacing)
        else:
            sp = np.zeros(M)
            fits = ~assigned & (half > margin)
        unit = finger_offsets(count, 1.0)
        for j, f in enumerate(central_fingers(fingers, count)):
            y_lines[fits, f] = unit[j] * sp[fits]
            active[fits, f] = True
        assigned |= fits
    return centre[:, None, :] + y_lines[:, :, None] * y_h[:, None, :], active


def candidates(
    ctx: ProposalContext,
    shape: Shape,
    M: int,
    rng: np.random.Generator,
    occupancy: Occupancy | None = None,
    tree: cKDTree | None = None,
) -> tuple[Candidates, dict[str, int]]:
    """Draw M candidates on ``shape`` and run every stage: (arrays of the last stage's candidates
    with their ``valid`` mask, rejections per check, each candidate counted at the first check
    it fails). Contacts come from ``shape``; the collision checks run against ``occupancy`` and
    the buried-fingertip check against ``tree`` (default: the shape's own hull and points; the
    part family passes every part's)."""
    cfg, hand = ctx.cfg, ctx.hand
    reg = shape.region
    F = hand.n_tips
    thumb, fingers, _ = digits(hand, ctx.theta0, cfg)
    check = Checks(M)
    # 1. palm poses
    poses = _palm_poses(shape, cfg, M, rng, ctx.table_z, hand.tip_radius)
    check("axis misses the object", poses.hit)
    check("contacts above the surface", poses.deep_enough)
    # 2. contacts: fingers where their lines leave the object, the thumb where its line enters
    a, active = _contact_lines(reg, poses, fingers, F, thumb, cfg)
    check("object too narrow for a finger", active[:, fingers].any(axis=1))
    # the expensive stages only see the candidates still in the running
    keep = check.keep()
    R, p_palm, n, top = poses.R[keep], poses.p[keep], poses.n[keep], poses.top[keep]
    a, active = a[keep], active[keep]
    z_h = R[:, :, 2]
    d = np.broadcast_to(z_h[:, None, :], a.shape)
    hit, t_in, t_out, n_in, n_out = reg.clip_lines(a, d)
    is_thumb = np.arange(F) == thumb
    t_c = np.where(hit, np.where(is_thumb[None], t_in, t_out), 0.0)
    contacts = a + t_c[..., None] * d
    c_normals = np.where(is_thumb[None, :, None], n_in, n_out)
    # where the (completed) cloud has points along a contact line, its extreme point there is
    # the contact: the hull bridges concavities (a bottle's neck) and would leave the fingers
    # closing on air; the hull stays the fallback where the cloud has no points (unseen faces)
    side = np.where(is_thumb, -1.0, 1.0)
    contacts, c_normals, from_cloud = kernels.cloud_contacts(
        shape.points, shape.normals, a, z_h, side, cfg.contact_tube_radius, contacts, c_normals
    )
    active &= hit | from_cloud
    check("contact line misses the object", active[:, thumb] & active[:, fingers].any(axis=1))
    occ = reg if occupancy is None else occupancy
    return evaluate(
        ctx, R, p_palm, n, top, contacts, c_normals, active, occ, shape.tree if tree is None else tree, check
    )


class SurfaceFamily:
    """The heuristic's own pinches on the whole object's shape, on the heuristic's generator."""

    tag: str | None = None

    def __init__(self, ctx: ProposalContext, rng: np.random.Generator) -> None:
        self.ctx, self.rng = ctx, rng

    def draw(self, M: int) -> FamilyDraw:
        c, rejected = candidates(self.ctx, self.ctx.shape, M, self.rng)
        return FamilyDraw(c, rejected, M)

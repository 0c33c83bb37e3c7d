"""The table pinch family: small objects lifted between the index and the thumb tips.

The heuristic's other families put their contacts 1.2-5 cm below the object's top and keep the
hand 8 mm above the table, so an object lying 1-3 cm tall gets no grasp at all
(`docs/models.md`). A person picks such a pebble up between two fingertips that
slide along the table. This family does that: the palm faces the table, its finger direction
(palm ``z``) along a horizontal pinch axis drawn at random; the index and thumb tips go to the
object's two extreme cloud points along that axis, at the height where the tip spheres clear
the table by ``pinch_table_clearance``; the other fingers stay open. The palm sits
``pinch_palm_height_range`` above the tips and ``pinch_palm_offset_range`` back along the axis
(the Allegro's thumb-index pinch lies ahead of and below the palm). Every candidate then goes
through the shared stages (`fpte.grasp.shape.evaluate`: fingertip IK, the buried-fingertip
check, the collision checks against the hull and the table) with the table clearance of this
family.

The contacts are where the pinch line leaves the piece (the band's extreme points near the
line; the extremes of the whole band along the axis are a long piece's corners, off the line).
theta_p keeps the tips ``pinch_table_clearance`` over the table (the planners pad the robot's
spheres by 5 mm against the world, the table included: a tip closer would make the target "in
collision" for every planner); theta_g then drops them to ``pinch_grasp_tip_height`` over it
(a few mm into it: fabrics ends about 3 mm above its targets) as it squeezes, and a candidate
whose theta_g cannot bring them within ``contact_tolerance`` of those targets is dropped. A tip
that stays at the pre-grasp height meets a piece under ~1.2 cm tall above the level of its top
edge, where the contact normal points down: it pushes the piece onto the table and lets go
when the hand lifts (docs/datagen.md, "the proposer on the new families").

It runs only where ``pinch_grasps`` is set and the observed object is at most
``pinch_max_height`` tall above the table and its cloud is at most ``pinch_max_width`` wide
across its narrowest horizontal direction (`narrowest_width`), so the proposals for every
other object are bit-identical to those without it. What it lifts through the data engine,
per family: docs/datagen.md.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fpte.grasp.config import HeuristicConfig
from fpte.grasp.shape import Candidates, Checks, FamilyDraw, ProposalContext, Shape, digits, evaluate

__all__ = ["PinchFamily", "applies", "narrowest_width", "pinch_candidates"]

# cloud points within this height of the tip centres count for the contacts' extreme points
_BAND_M = 0.01
# band points this close to the pinch line (across it) place the contacts
_LINE_TUBE_M = 0.004


# directions over which the narrowest horizontal width of a cloud is looked for (1 degree apart:
# it over-estimates the width of a 7 cm piece by at most 0.6 mm)
_WIDTH_DIRECTIONS = np.linspace(0.0, np.pi, 180, endpoint=False)


def narrowest_width(points_xy: np.ndarray) -> float:
    """The narrowest width of points [N, 2] in the plane: the least span over directions (a 6.7 x
    3.3 cm domino is 3.3 cm wide whatever its yaw; its world-axis bounding box is up to 7.4 cm
    wide at 30 degrees)."""
    u = np.stack([np.cos(_WIDTH_DIRECTIONS), np.sin(_WIDTH_DIRECTIONS)], axis=1)
    s = points_xy @ u.T  # [N, D]
    return float((s.max(axis=0) - s.min(axis=0)).min())


def applies(shape: Shape, cfg: HeuristicConfig, table_z: float | None) -> bool:
    """Whether the pinch family runs for this object: at most ``pinch_max_height`` tall over a
    known table and at most ``pinch_max_width`` wide across its narrowest horizontal direction
    (not its world-axis bounding box, which depends on how the object lies: before, a 6.7 cm
    domino got no pinch at most yaws and its scenes were redrawn)."""
    if not cfg.pinch_grasps or table_z is None:
        return False
    pts = shape.points
    if pts[:, 2].max() - table_z > cfg.pinch_max_height:
        return False
    return narrowest_width(pts[:, :2]) <= cfg.pinch_max_width


def pinch_candidates(
    ctx: ProposalContext, table_z: float, M: int, rng: np.random.Generator
) -> tuple[Candidates, dict[str, int]]:
    """M pinch candidates through the shared stages (what `fpte.grasp.surface.candidates` returns)."""
    shape, hand, cfg = ctx.shape, ctx.hand, ctx.cfg
    pts = shape.points
    F = hand.n_tips
    # the thumb, and the finger at the index side (+y) of the row, as the other families pick them
    thumb, fingers, _ = digits(hand, ctx.theta0, cfg)
    index = fingers[0]
    r = hand.tip_radius
    z_tip = table_z + r + cfg.pinch_table_clearance + 0.001  # 1 mm over the check's bound
    c_xy = 0.5 * (pts[:, :2].min(axis=0) + pts[:, :2].max(axis=0))
    band = pts[pts[:, 2] <= z_tip + _BAND_M]
    band = band if len(band) >= 3 else pts
    yaw = rng.uniform(*cfg.pinch_yaw_range, M)
    axis = np.stack([np.cos(yaw), np.sin(yaw), np.zeros(M)], axis=1)  # [M, 3]
    s = (band[:, :2] - c_xy) @ axis[:, :2].T  # [N, M] along each axis
    lat = np.stack([-axis[:, 1], axis[:, 0]], axis=1)  # in-plane perpendicular
    # the pinch line through the band's centre along the axis
    d = (band[:, :2] - c_xy) @ lat.T  # [N, M] across each axis
    off = d.mean(axis=0)
    mid = c_xy + off[:, None] * lat
    # the contacts where that line leaves the piece: the extreme points of the band near the
    # line (the extremes of the whole band along the axis are a long piece's corners, off the
    # line: the tips closed on air there)
    on_line = np.abs(d - off) <= _LINE_TUBE_M
    on_line[:, on_line.sum(axis=0) < 2] = True
    far = np.where(on_line, s, -np.inf).max(axis=0)
    near = np.where(on_line, s, np.inf).min(axis=0)
    contacts = np.repeat(np.r_[c_xy, z_tip][None, None], M, axis=0).repeat(F, axis=1)
    normals = np.zeros((M, F, 3))
    contacts[:, index, :2] = mid + far[:, None] * axis[:, :2]
    contacts[:, thumb, :2] = mid + near[:, None] * axis[:, :2]
    normals[:, index] = axis
    normals[:, thumb] = -axis
    active = np.zeros((M, F), bool)
    active[:, [index, thumb]] = True
    down = np.array([0.0, 0.0, -1.0])
    R = np.empty((M, 3, 3))
    R[:, :, 0] = down  # palm normal: the fingers curl toward the table
    R[:, :, 2] = axis  # finger direction along the pinch axis, index ahead, thumb behind
    R[:, :, 1] = np.cross(axis, down)
    h = rng.uniform(*cfg.pinch_palm_height_range, M)
    off = rng.uniform(*cfg.pinch_palm_offset_range, M)
    centre = 0.5 * (contacts[:, index] + contacts[:, thumb])
    p_palm = centre + off[:, None] * axis + h[:, None] * -down
    n = np.repeat(-down[None], M, axis=0)  # the approach's outward normal: backing off is up
    top = np.ones(M, bool)
    family_cfg = replace(
        cfg,
        table_clearance=cfg.pinch_table_clearance,
        pre_clearance=cfg.pinch_pre_clearance,
        squeeze=cfg.pinch_squeeze,
    )
    # closing, the tips also drop to pinch_grasp_tip_height over the table (a little into it:
    # fabrics ends a few mm above its targets), so that they meet the piece's sides as low as
    # they can; a tip above a flat piece's top edge presses it down instead of holding it.
    # A pinch whose tips cannot get there is dropped.
    shift = np.zeros((M, F, 3))
    shift[:, [index, thumb], 2] = (table_z + r + cfg.pinch_grasp_tip_height) - z_tip
    out, rejected = evaluate(
        ctx,
        R,
        p_palm,
        n,
        top,
        contacts,
        normals,
        active,
        shape.region,
        shape.tree,
        Checks(M),
        family_cfg,
        grasp_shift=shift,
        grasp_table_slack=max(-cfg.pinch_grasp_tip_height, 0.0) + 0.001,
        grasp_tolerance=cfg.contact_tolerance,
    )
    return out, {f"pinch: {k}": v for k, v in rejected.items()}


class PinchFamily:
    """Table pinches of a small object (`applies`), on a generator of their own."""

    tag: str | None = "pinch"

    def __init__(self, ctx: ProposalContext, table_z: float) -> None:
        self.ctx, self.table_z = ctx, table_z
        self.rng = np.random.default_rng([ctx.cfg.seed, 3])

    @classmethod
    def of(cls, ctx: ProposalContext) -> PinchFamily | None:
        """The family for this cloud, or None where it does not apply."""
        if ctx.table_z is None or not applies(ctx.shape, ctx.cfg, ctx.table_z):
            return None
        return cls(ctx, ctx.table_z)

    def draw(self, M: int) -> FamilyDraw:
        c, rejected = pinch_candidates(self.ctx, self.table_z, M, self.rng)
        return FamilyDraw(c, rejected, M)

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

It runs only where ``pinch_grasps`` is set and the observed object is at most
``pinch_max_height`` tall above the table and its cloud spans at most ``pinch_max_width``
across, so the proposals for every other object are bit-identical to those without it. The
tips keep 6 mm (+1 mm) from the table by default because the planners pad the robot's spheres
by 5 mm against the world, the table included: a tip closer would make the target "in
collision" for every planner.

Off by default (docs/experiments.md): at the pre-grasp pose itself, pinches
lift a 10 g box of 3.6 x 3 x 2.8 cm in 15 of 16 tries (`tests/grasp/test_pinch.py`) and the
random shapes 2.2-3.2 cm tall in some (`benchmarks/probe_small_pinch.py`); the flatter ones
slip out. Through the pipeline, on shapes under 5 cm, FPTE with the heuristic proposer
lifted 2 of 16 scenes with teleport and rrt (none without the family), none with fabrics and
trajopt, and a fabrics data job found 4 positives in 1,664 attempts: too few for the models
to learn from yet.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fpte.grasp.config import HeuristicConfig
from fpte.grasp.shape import Candidates, Checks, FamilyDraw, ProposalContext, Shape, digits, evaluate

__all__ = ["PinchFamily", "applies", "pinch_candidates"]

# cloud points within this height of the tip centres count for the contacts' extreme points
_BAND_M = 0.01


def applies(shape: Shape, cfg: HeuristicConfig, table_z: float | None) -> bool:
    """Whether the pinch family runs for this object (small, on a known table)."""
    if not cfg.pinch_grasps or table_z is None:
        return False
    pts = shape.points
    span = pts[:, :2].max(axis=0) - pts[:, :2].min(axis=0)
    return bool(pts[:, 2].max() - table_z <= cfg.pinch_max_height and span.max() <= cfg.pinch_max_width)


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
    far, near = s.max(axis=0), s.min(axis=0)
    lat = np.stack([-axis[:, 1], axis[:, 0]], axis=1)  # in-plane perpendicular
    # the pinch line through the band's centre across the axis
    mid = c_xy + ((band[:, :2] - c_xy) @ lat.T).mean(axis=0)[:, None] * lat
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
    out, rejected = evaluate(
        ctx, R, p_palm, n, top, contacts, normals, active, shape.region, shape.tree, Checks(M), family_cfg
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

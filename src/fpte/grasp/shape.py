"""What every family of the grasp heuristic shares: the shape estimate of a cloud (`Shape`), the
hand's digits and preshape, the checks a candidate passes (`Checks`, `evaluate`: fingertip IK,
reach, buried fingertips, the hand's self-collision, the object and the table), and the one
protocol the families are drawn through (`ProposalFamily`).

The families (`fpte.grasp.surface`, `fpte.grasp.rim`, `fpte.grasp.parts`, `fpte.grasp.pinch`)
build palm poses and contacts their own way and hand them to `evaluate`;
`fpte.grasp.heuristic` loops over them and selects the proposals.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

import fpte.grasp.kernels as kernels
from fpte._validate import as_array
from fpte.grasp.config import ALLEGRO_PRE_GRASP, HeuristicConfig
from fpte.grasp.geometry import ConvexRegion, estimate_normals
from fpte.robot.hand import HandKinematics
from fpte.robot.robot_model import RobotModel

__all__ = [
    "HAND_SELF_MARGIN",
    "Candidates",
    "Checks",
    "FamilyDraw",
    "Occupancy",
    "ProposalContext",
    "ProposalFamily",
    "Shape",
    "central_fingers",
    "digits",
    "estimate_shape",
    "evaluate",
    "finger_offsets",
    "preshape",
]

HAND_SELF_MARGIN = 0.001  # m between the hand's own spheres (the fabrics planner's self_margin)

# candidates of a family: arrays with one row per candidate (``valid`` [M], ``T`` [M, 4, 4],
# ``th_pre``, ``th_grasp``, ``th_touch`` [M, H], ``contacts`` [M, F, 3], ``active`` [M, F],
# ``resid`` [M, F], ``top`` [M]), world frame
Candidates = dict[str, np.ndarray]


# ================================================================== shape estimate
@dataclass(frozen=True, eq=False)
class Shape:
    """The completed cloud of an object and the convex region it occupies (world frame)."""

    points: np.ndarray  # completed cloud [N2, 3]: the observed points, then their turned copy
    normals: np.ndarray  # [N2, 3]
    region: ConvexRegion

    @cached_property
    def tree(self) -> cKDTree:
        return cKDTree(self.points)


def complete_cloud(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cloud plus its copy turned 180 degrees about the vertical axis through the centre
    of its horizontal bounding box (the unseen back of a centrally symmetric object)."""
    c = 0.5 * (points[:, :2].min(axis=0) + points[:, :2].max(axis=0))
    back = points.copy()
    back[:, :2] = 2 * c - points[:, :2]
    nb = normals.copy()
    nb[:, :2] *= -1.0
    return np.concatenate([points, back]), np.concatenate([normals, nb])


def estimate_shape(points: np.ndarray, cfg: HeuristicConfig, table_z: float | None) -> Shape:
    """The `Shape` of an observed cloud [N, 3]: PCA normals, the turned copy, and the hull of
    both extruded down to the table (or the cloud's lowest point)."""
    c_xy = 0.5 * (points[:, :2].min(axis=0) + points[:, :2].max(axis=0))
    center = np.array([c_xy[0], c_xy[1], points[:, 2].mean()])
    normals = estimate_normals(points, cfg.normal_k, center)
    full, full_n = complete_cloud(points, normals)
    floor = full.copy()
    floor[:, 2] = points[:, 2].min() if table_z is None else min(table_z, points[:, 2].min())
    region = ConvexRegion.from_points(np.concatenate([full, floor]))
    return Shape(points=full, normals=full_n, region=region)


# ================================================================== the hand's digits
def preshape(robot: RobotModel, cfg: HeuristicConfig) -> np.ndarray:
    """The nominal open hand [H] where the fingertip IK starts (see `HeuristicConfig.preshape`)."""
    if cfg.preshape is not None:
        th = as_array(cfg.preshape, (robot.n_hand,), "HeuristicConfig.preshape")
    elif robot.n_hand == len(ALLEGRO_PRE_GRASP):
        th = np.array(ALLEGRO_PRE_GRASP)
    else:
        th = robot.theta_open.copy()
    lo, hi = (lim[robot.n_arm :] for lim in robot.joint_limits)
    return np.clip(th, lo, hi)


def finger_offsets(n_fingers: int, spacing: float) -> np.ndarray:
    """Lateral offsets of the fingers' contact lines, first finger at +y."""
    return spacing * (np.arange(n_fingers)[::-1] - (n_fingers - 1) / 2)


def central_fingers(fingers: list[int], count: int) -> list[int]:
    """``count`` neighbouring fingers from the middle of the row (+y side first)."""
    start = (len(fingers) - count) // 2
    return fingers[start : start + count]


def digits(
    hand: HandKinematics, theta0: np.ndarray, cfg: HeuristicConfig
) -> tuple[int, list[int], np.ndarray]:
    """(the thumb's tip index, the other fingers in lateral order, +y (index side) first, as
    they sit in the preshape, the open hand within the joint limits)."""
    F = hand.n_tips
    thumb = cfg.thumb_site % F
    tips0, _ = hand.forward(theta0[None])
    lo, hi = (lim[hand.robot.n_arm :] for lim in hand.robot.joint_limits)
    theta_open = np.clip(hand.robot.theta_open, lo, hi)
    fingers = sorted((f for f in range(F) if f != thumb), key=lambda f: -tips0[0, f, 1])
    return thumb, fingers, theta_open


# ================================================================== families
@dataclass(frozen=True, eq=False)
class ProposalContext:
    """One cloud as every family sees it: the observed points [N, 3] and their `Shape`, the
    hand, the preshape ``theta0`` [H], the configuration and the table (world z, or None)."""

    points: np.ndarray
    shape: Shape
    hand: HandKinematics
    theta0: np.ndarray
    cfg: HeuristicConfig
    table_z: float | None


@dataclass(frozen=True)
class FamilyDraw:
    """A family's candidates of one round, its rejections per check (each candidate counted at
    the first check it failed) and how many candidates it counts as drawn."""

    candidates: Candidates
    rejected: dict[str, int]
    n_drawn: int


class ProposalFamily(Protocol):
    """A way of drawing grasp candidates for one cloud (built for a `ProposalContext`).

    ``tag``: the family's flag column of the proposals (``"rim"`` -> ``is_rim``), None for the
    heuristic's own pinches."""

    tag: str | None

    def draw(self, M: int) -> FamilyDraw:
        """About M candidates through every stage, from the family's own random generator."""
        ...


# ================================================================== checks
class Checks:
    """The candidates still valid and, per check, how many it rejected (each candidate counted
    at the first check it fails)."""

    def __init__(self, M: int) -> None:
        self.valid = np.ones(M, bool)
        self.rejected: dict[str, int] = {}

    def __call__(self, stage: str, ok: npt.ArrayLike) -> None:
        ok = np.asarray(ok, bool)
        self.rejected[stage] = self.rejected.get(stage, 0) + int(np.count_nonzero(self.valid & ~ok))
        self.valid &= ok

    def keep(self) -> np.ndarray:
        """Indices of the valid candidates; from here on, only they are checked."""
        keep = np.flatnonzero(self.valid)
        self.valid = np.ones(len(keep), bool)
        return keep


class Occupancy(Protocol):
    """What the collision checks ask of an object: rows of spheres x [M, S, 3] of radii r
    (broadcasting to [M, S]) -> [M] every sphere of the row clear of the object."""

    def all_clear(self, x: np.ndarray, r: npt.ArrayLike) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class _Poses:
    """Candidates between the stages of `evaluate` (world frame; palm-frame IK targets)."""

    R: np.ndarray  # [M, 3, 3] palm rotations
    p: np.ndarray  # [M, 3] palm positions
    n: np.ndarray  # [M, 3] approach normal (backing off is along +n)
    top: np.ndarray  # [M]
    contacts: np.ndarray  # [M, F, 3]
    active: np.ndarray  # [M, F]
    touch: np.ndarray  # [M, F, 3] fingertip targets touching the contacts (palm frame)
    n_palm: np.ndarray  # [M, F, 3] contact normals (palm frame)
    shift: np.ndarray  # [M, F, 3] theta_g's targets moved by this beyond the squeeze (palm frame)

    def take(self, keep: np.ndarray) -> _Poses:
        return _Poses(*(getattr(self, f)[keep] for f in self.__dataclass_fields__))


class _HandIk:
    """The fingertip IK of `evaluate` with the configuration's settings; `world` places points
    of palm frames in the world."""

    def __init__(self, hand: HandKinematics, cfg: HeuristicConfig) -> None:
        self.kern = hand.kernels
        self.cfg = cfg
        self.lo, self.hi = (lim[hand.robot.n_arm :] for lim in hand.robot.joint_limits)

    def __call__(
        self, start: np.ndarray, targets: np.ndarray, act: np.ndarray, spheres: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(thetas, residuals, with ``spheres`` the hand's spheres there in the palm frame)"""
        c = self.cfg
        return self.kern.ik(
            start,
            targets,
            act,
            c.ik_iterations,
            c.ik_damping,
            c.ik_step_limit,
            None,
            0.2,
            self.lo,
            self.hi,
            spheres,
        )

    @staticmethod
    def world(R: np.ndarray, p: np.ndarray, x: np.ndarray) -> np.ndarray:
        """points x [M, S, 3] of palm frames (R, p) [M] in the world"""
        return kernels.rigid(R, p, x)


def evaluate(
    ctx: ProposalContext,
    R: np.ndarray,
    p_palm: np.ndarray,
    n: np.ndarray,
    top: np.ndarray,
    contacts: np.ndarray,
    c_normals: np.ndarray,
    active: np.ndarray,
    occupancy: Occupancy,
    tree: cKDTree,
    check: Checks,
    cfg: HeuristicConfig | None = None,
    grasp_shift: np.ndarray | None = None,
    grasp_table_slack: float = 0.0,
    grasp_tolerance: float | None = None,
) -> tuple[Candidates, dict[str, int]]:
    """The stages every family shares, for palm poses (R [M, 3, 3], p_palm [M, 3], approach
    normals n [M, 3], top-down flags [M]) with their contacts and contact normals [M, F, 3]
    (world), ``active`` [M, F]: fingertip IK touching the contacts, the reach and the
    buried-fingertip check against the cloud ``tree``; theta_p backed off and its self, object
    (``occupancy``) and table checks; theta_g pushed in, solved only for the candidates still
    in the running (the others keep theta_touch and are invalid). ``cfg`` (default
    ``ctx.cfg``) is the family's; ``grasp_shift`` [M, F, 3] (world), where given, moves
    theta_g's fingertip targets beyond the squeeze (the table pinch presses its tips down
    onto the table as it closes), and theta_g's spheres may then dip ``grasp_table_slack``
    below the table top (position-controlled fingers that press on it); with
    ``grasp_tolerance``, theta_g must also bring the active fingertips within it of their
    targets (a pinch whose tips cannot close on the piece closes on air). Returns (candidates
    with their ``valid`` mask, rejections)."""
    cfg = ctx.cfg if cfg is None else cfg
    hand = ctx.hand
    Rt = np.swapaxes(R, 1, 2)
    c_palm = np.einsum("mij,mfj->mfi", Rt, contacts - p_palm[:, None, :])
    n_palm = np.einsum("mij,mfj->mfi", Rt, c_normals)
    touch = c_palm + hand.tip_radius * n_palm
    shift = np.zeros_like(touch) if grasp_shift is None else np.einsum("mij,mfj->mfi", Rt, grasp_shift)
    poses = _Poses(R, p_palm, n, top, contacts, active, touch, n_palm, shift)
    ik = _HandIk(hand, cfg)
    poses, th_touch, resid = _touch(ctx, cfg, ik, poses, tree, check)
    th_pre = _pre_grasp(ctx, cfg, ik, poses, th_touch, occupancy, check)
    th_grasp = _grasp(ctx, cfg, ik, poses, th_touch, check, grasp_table_slack, grasp_tolerance)
    T = np.zeros((len(poses.R), 4, 4))
    T[:, :3, :3] = poses.R
    T[:, :3, 3] = poses.p
    T[:, 3, 3] = 1.0
    out = dict(
        valid=check.valid,
        T=T,
        th_pre=th_pre,
        th_grasp=th_grasp,
        th_touch=th_touch,
        contacts=poses.contacts,
        active=poses.active,
        resid=resid,
        top=poses.top,
    )
    return out, check.rejected


def _touch(
    ctx: ProposalContext, cfg: HeuristicConfig, ik: _HandIk, poses: _Poses, tree: cKDTree, check: Checks
) -> tuple[_Poses, np.ndarray, np.ndarray]:
    """The fingertips onto the contacts: each contact within reach, and no fingertip touching
    its contact buried in another part of the object. Returns the candidates that pass, with
    their thetas [M', H] and residuals [M', F]."""
    hand = ctx.hand
    # fingers out of contact stay open, out of the way (the preshape curls them toward the table)
    _, _, theta_open = digits(hand, ctx.theta0, cfg)
    idle = (hand.tip_joint_mask[None] & ~poses.active[:, :, None]).any(axis=1)  # [M, H]
    start = np.where(idle, theta_open[None], ctx.theta0[None])
    th_touch, resid, sph_t = ik(start, poses.touch, poses.active)
    assert sph_t is not None
    check("contact out of the fingers' reach", np.all(resid <= cfg.contact_tolerance, axis=1))
    which = hand.tip_sphere_index
    sph_tw = ik.world(poses.R, poses.p, sph_t[:, which])
    dist, _ = tree.query(sph_tw.reshape(-1, 3))
    buried = dist.reshape(sph_tw.shape[:2]) < hand.sphere_radii[which] - cfg.touch_penetration
    check("fingers buried in the object when touching", ~buried.any(axis=1))
    keep = check.keep()
    return poses.take(keep), th_touch[keep], resid[keep]


def _pre_grasp(
    ctx: ProposalContext,
    cfg: HeuristicConfig,
    ik: _HandIk,
    poses: _Poses,
    th_touch: np.ndarray,
    occupancy: Occupancy,
    check: Checks,
) -> np.ndarray:
    """theta_p [M, H], backed off ``pre_clearance`` from the contacts, and its checks: the
    fingers clear one another; the hand clears the object and the table at the pose and
    backed off along the approach axis (only the candidates still valid are looked at)."""
    hand, table_z = ctx.hand, ctx.table_z
    th_pre, _, sph = ik(th_touch, poses.touch + cfg.pre_clearance * poses.n_palm, poses.active)
    assert sph is not None
    radii = hand.sphere_radii[None]
    if cfg.hand_self_check:
        gap = ik.kern.self_clearance(sph, HAND_SELF_MARGIN)
        check("theta_p self-collides", gap > HAND_SELF_MARGIN)
    sph_w = ik.world(poses.R, poses.p, sph)
    for off in (0.0, *cfg.approach_sweep):
        pts = sph_w + off * poses.n[:, None, :]
        clear = check.valid.copy()
        clear[clear] = occupancy.all_clear(pts[clear], radii + cfg.collision_margin)
        check("theta_p hits the object", clear)
        if table_z is not None:
            check("theta_p hits the table", np.all(pts[..., 2] - radii > table_z + cfg.table_clearance, 1))
    return th_pre


def _grasp(
    ctx: ProposalContext,
    cfg: HeuristicConfig,
    ik: _HandIk,
    poses: _Poses,
    th_touch: np.ndarray,
    check: Checks,
    table_slack: float = 0.0,
    tolerance: float | None = None,
) -> np.ndarray:
    """theta_g [M, H], pushed ``squeeze`` past the contacts, for the candidates still valid (the
    others keep theta_touch), and closing must not drive the hand into the table."""
    table_z = ctx.table_z
    g = np.flatnonzero(check.valid)
    th_grasp = th_touch.copy()
    targets = (poses.touch - cfg.squeeze * poses.n_palm + poses.shift)[g]
    th_grasp[g], resid_g, sph_g = ik(th_touch[g], targets, poses.active[g], table_z is not None)
    if tolerance is not None:
        near = np.zeros(len(poses.R), bool)
        near[g] = np.all(np.where(poses.active[g], resid_g, 0.0) <= tolerance, axis=1)
        check("theta_g does not reach its targets", near)
    if table_z is not None:
        assert sph_g is not None
        radii = ctx.hand.sphere_radii[None]
        sph_gw = ik.world(poses.R[g], poses.p[g], sph_g)
        above = np.zeros(len(poses.R), bool)
        above[g] = np.all(sph_gw[..., 2] - radii > table_z - table_slack, axis=1)
        check("theta_g goes below the table", above)
    return th_grasp

"""Heuristic precision-grasp proposals from a single-view point cloud.

The data-generation heuristic of the paper (after Matak et al., precision grasps): palm poses
are sampled around the observed object, the open pre-grasp ``theta_p`` is checked for collision
against the cloud, and the grasp ``theta_g`` puts the fingertips onto the surface by fingertip
IK, the thumb opposite the fingers, with targets pushed past the surface so that the position
actuators squeeze when the hand closes.

Pipeline of :func:`propose_grasps` (world frame inside, object frame out):

1. *Shape estimate.* Normals of the observed cloud by PCA over the ``normal_k`` nearest
   neighbours, oriented away from the object's centre. The unseen back is filled in by turning
   the cloud 180 degrees about the vertical axis through the centre of its horizontal bounding
   box (exact for boxes and cylinders, a guess for everything else); the cloud and its copy,
   extruded down to the table, give a convex hull: the *occupied region* used for contacts and
   collision checks.
2. *Palm poses.* Two families: approaches along ``-normal`` of sampled points of the
   completed cloud (palm normal = -surface normal, the palm faces the surface), and top-down
   approaches (palm normal = world down) since the table blocks the bottom. Each gets a roll
   about the approach axis and a standoff from the surface; the palm's pinch axis passes (near)
   the object's centre, raised toward the top for side approaches. Approaches from below
   (``max_approach_tilt_deg``) are rejected.
3. *Contacts.* In the palm frame the fingers close toward the palm normal and the thumb
   opposes them along the finger direction ``z``. One line along ``z`` per finger at the
   contact depth (fewer fingers, closer together, on narrow objects): the fingers take the
   farthest cloud point near their line, the thumb the nearest, counting only points whose
   normal faces the finger; where the cloud has none (an unseen face) the hull's exit / entry
   point and facet normal stand in.
4. *Fingertip IK* (damped least squares per finger, position only, all candidates at once) to
   the touching positions, then to targets backed off ``pre_clearance`` along the contact
   normals (``theta_p``) and pushed ``squeeze`` past the surface (``theta_g``). Fingers
   without a contact stay at the robot's ``theta_open``.
5. *Checks.* Every contact is reached within ``contact_tolerance``, and no fingertip touching
   its contact is buried elsewhere in the cloud; the hand's collision spheres at ``theta_p``,
   at the grasp pose and backed off along the approach axis (``approach_sweep``), stay outside
   the hull and above ``table_z + table_clearance``; at ``theta_g`` above the table.
6. *Selection.* K of the valid candidates at random (oversampled in rounds).

*Rim family* (:mod:`fpte.grasp.rim`; ``rim_grasps``). The hull fills a bowl's hollow, so the
pinches above find no room on bowls (nor on much of a cup). Where the cloud shows an open,
concave top (observed points well below the top, inside the rim's outline and deep in the
hull, their normals turned toward the camera ``view_point`` facing the axis), rim pinches are
drawn as well, from a generator of their own: the pinch axis across the wall at a rim point,
the palm roughly top-down over the opening (thumb inside, fingers outside) or outside the rim
(fingers inside), contacts on the wall's points (the inner face observed, the outer face
mostly unseen and estimated as the inner one moved out by the rim's width), and collision
checks against a concave occupancy: the hull less the cavity above the inner face, so a digit
may be in the bowl but not in its wall. Both families' valid candidates go into the one
selection. Where no open top is detected nothing of this runs and the proposals are
bit-identical to those without it.

*Families.* Each way of drawing candidates is a `fpte.grasp.shape.ProposalFamily` built for
the cloud (or None where it does not apply): the pinches above (:mod:`fpte.grasp.surface`), rim
pinches (:mod:`fpte.grasp.rim`), part pinches (:mod:`fpte.grasp.parts`) and table pinches
(:mod:`fpte.grasp.pinch`). Every round draws from each, in that order; the configuration is
`fpte.grasp.config.HeuristicConfig`, the shared stages (4, 5) are `fpte.grasp.shape.evaluate`,
the compiled kernels `fpte.grasp.kernels` and `fpte.robot.hand_kernels`.

Hand-frame convention (see :mod:`fpte.grasp.grasp`): the palm site frame, ``x`` = palm normal
(the fingers curl toward ``+x``), ``z`` = finger direction, ``y`` toward the index finger.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fpte.errors import ConfigError, PerceptionError, PlanningError, ShapeError
from fpte.grasp.config import HeuristicConfig
from fpte.grasp.frames import as_transform, invert_transform
from fpte.grasp.geometry import ConvexRegion, estimate_normals
from fpte.grasp.grasp import Grasps
from fpte.grasp.parts import PartFamily
from fpte.grasp.pinch import PinchFamily
from fpte.grasp.rim import RimFamily
from fpte.grasp.shape import Candidates, ProposalContext, ProposalFamily, estimate_shape, preshape
from fpte.grasp.surface import SurfaceFamily
from fpte.robot.hand import HandKinematics, fingertip_ik
from fpte.robot.robot_model import RobotModel
from fpte.robot.rotations import geodesic_angle
from fpte.scene.pointcloud import drop_invalid, validate_cloud

__all__ = [
    "DISTINCT_TOL",
    "ConvexRegion",
    "HandKinematics",
    "HeuristicConfig",
    "HeuristicProposals",
    "estimate_normals",
    "fingertip_ik",
    "propose_grasps",
    "propose_grasps_detailed",
]


# ================================================================== proposals
@dataclass(frozen=True)
class HeuristicProposals:
    """Proposals with the intermediate quantities (world frame), for tests and diagnostics.

    Attributes:
        grasps: the K proposals in the object frame.
        Ts_world_hand: [K, 4, 4] palm-site poses in the world.
        contacts_world: [K, F, 3] contact points on the estimated surface.
        contact_active: [K, F] fingers in contact (the others keep theta_p).
        thetas_touch: [K, H] fingertips touching the contacts.
        touch_residual: [K, F] fingertip-to-touching-position IK residual (m).
        is_top_down: [K] the approach family.
        is_rim: [K] rim (wall-pinch) grasps of an open top (:mod:`fpte.grasp.rim`).
        is_part: [K] pinches of one part of an object cut into parts (:mod:`fpte.grasp.parts`).
        is_pinch: [K] table pinches of a small object (:mod:`fpte.grasp.pinch`).
        n_candidates, n_valid: how many candidates were drawn and passed every check.
        n_distinct: how many proposals are returned: distinct valid ones (`DISTINCT_TOL`),
            at most K; fewer than K when the heuristic found fewer (never repeated).
        rejected: candidates rejected per check (each at the first check it failed).
    """

    grasps: Grasps
    Ts_world_hand: np.ndarray
    contacts_world: np.ndarray
    contact_active: np.ndarray
    thetas_touch: np.ndarray
    touch_residual: np.ndarray
    is_top_down: np.ndarray
    is_rim: np.ndarray
    is_part: np.ndarray
    is_pinch: np.ndarray
    n_candidates: int
    n_distinct: int
    n_valid: int
    rejected: dict[str, int]


# two proposals closer than this in every respect are the same grasp: palm position (m), palm
# rotation (rad), grasp joints (rad, max over joints)
DISTINCT_TOL = (0.005, np.deg2rad(5.0), 0.05)


def _distinct(Ts: np.ndarray, thetas: np.ndarray, order: np.ndarray, K: int) -> np.ndarray:
    """The first (at most) K indices of ``order`` that differ from every earlier pick by more
    than `DISTINCT_TOL` in palm position, palm rotation or grasp joints."""
    tp, tr, tj = DISTINCT_TOL
    picked: list[int] = []
    for i in order.tolist():
        if picked:
            j = np.array(picked)
            dp = np.linalg.norm(Ts[j, :3, 3] - Ts[i, :3, 3], axis=1)
            dr = geodesic_angle(Ts[j, :3, :3], Ts[i, :3, :3])
            dj = np.abs(thetas[j] - thetas[i]).max(axis=1)
            if np.any((dp <= tp) & (dr <= tr) & (dj <= tj)):
                continue
        picked.append(i)
        if len(picked) == K:
            break
    return np.array(picked, dtype=int)


_LAST_HAND: list[HandKinematics] = []  # the last robot's (a hand refers to its robot: not weak)


def _hand_of(robot: RobotModel) -> HandKinematics:
    """A `HandKinematics` of ``robot``, the last one's again when it is the same robot (callers
    that pass none, e.g. one proposer call per decision, pay for the hand and its kernels' tables
    once, not every call)."""
    if not _LAST_HAND or _LAST_HAND[0].robot is not robot:
        _LAST_HAND[:] = [HandKinematics(robot)]
    return _LAST_HAND[0]


_TAGS = ("rim", "part", "pinch")  # the tagged families beside the heuristic's own pinches


def _tagged(c: Candidates, tag: str | None) -> Candidates:
    """Candidates ``c`` with a boolean column per tag in `_TAGS`, True for ``tag``."""
    n = len(c["valid"])
    return {**c, **{f: np.full(n, f == tag) for f in _TAGS}}


def _families(ctx: ProposalContext, rng: np.random.Generator) -> list[ProposalFamily]:
    """The families that apply to this cloud, in the order their candidates are concatenated:
    the heuristic's own pinches (on ``rng``), rim, part and table pinches (each on its own
    generator, so that a family that does not apply changes nothing of the others)."""
    found = (RimFamily.of(ctx), PartFamily.of(ctx), PinchFamily.of(ctx))
    return [SurfaceFamily(ctx, rng), *(f for f in found if f is not None)]


def _validated(
    points_world: npt.ArrayLike,
    T_world_object: npt.ArrayLike,
    robot: RobotModel,
    cfg: HeuristicConfig,
    table_z: float | None,
    hand: HandKinematics | None,
) -> tuple[np.ndarray, np.ndarray, HandKinematics]:
    """(the cloud without invalid rows, T_world_object [4, 4], the hand), or a clear error."""
    pts = drop_invalid(validate_cloud(points_world, "points_world"))
    if pts.shape[0] < max(cfg.normal_k, 4):
        raise PerceptionError(
            f"points_world: {pts.shape[0]} points are too few to propose grasps "
            f"(need at least {max(cfg.normal_k, 4)}); is the object visible?"
        )
    T_wo = as_transform(T_world_object, "T_world_object")
    if T_wo.shape != (4, 4):
        raise ShapeError(f"T_world_object: expected shape (4, 4), got {T_wo.shape}")
    if table_z is not None and not np.isfinite(table_z):
        raise ConfigError(f"table_z must be finite or None, got {table_z}")
    hand = hand if hand is not None else _hand_of(robot)
    if hand.robot is not robot and hand.robot.mjcf != robot.mjcf:
        raise ConfigError("hand: HandKinematics was built for another RobotModel")
    return pts, T_wo, hand


def propose_grasps_detailed(
    points_world: npt.ArrayLike,
    T_world_object: npt.ArrayLike,
    robot: RobotModel,
    cfg: HeuristicConfig | None = None,
    table_z: float | None = None,
    hand: HandKinematics | None = None,
) -> HeuristicProposals:
    """:func:`propose_grasps` with the contacts and intermediate results (see the module doc).

    ``hand`` may be passed to reuse a `HandKinematics` across calls.
    """
    cfg = cfg or HeuristicConfig()
    pts, T_wo, hand = _validated(points_world, T_world_object, robot, cfg, table_z, hand)
    rng = np.random.default_rng(cfg.seed)
    ctx = ProposalContext(pts, estimate_shape(pts, cfg, table_z), hand, preshape(robot, cfg), cfg, table_z)
    families = _families(ctx, rng)
    K = cfg.n_grasps
    M = K * cfg.oversample
    keep: list[Candidates] = []
    n_cand = n_valid = 0
    rejected: dict[str, int] = {}
    for _ in range(cfg.max_rounds):
        draws = [f.draw(M) for f in families]
        tagged = [_tagged(d.candidates, f.tag) for f, d in zip(families, draws, strict=True)]
        c = {k: np.concatenate([t[k] for t in tagged]) for k in tagged[0]}
        for d in draws:
            n_cand += d.n_drawn
            for k_, v_ in d.rejected.items():
                rejected[k_] = rejected.get(k_, 0) + v_
        v = np.flatnonzero(c["valid"])
        n_valid += len(v)
        keep.append({k: val[v] for k, val in c.items()})
        if n_valid >= K:
            break
    if n_valid == 0:
        raise PlanningError(
            f"no heuristic grasp passed the checks among {n_cand} candidates; the object may be "
            "too large or too small for the hand, or the cloud too sparse (try more points, a "
            "wider standoff_range or a larger max_approach_tilt_deg)"
        )
    return _select(keep, rng, robot, T_wo, n_cand, n_valid, rejected, K)


def _select(
    keep: list[Candidates],
    rng: np.random.Generator,
    robot: RobotModel,
    T_wo: np.ndarray,
    n_cand: int,
    n_valid: int,
    rejected: dict[str, int],
    K: int,
) -> HeuristicProposals:
    """Up to K distinct valid candidates of ``keep`` (the rounds' valid ones), families mixed
    as drawn, never repeated to fill K; in the object frame ``T_wo``."""
    allc = {k: np.concatenate([p[k] for p in keep]) for k in keep[0]}
    pick = _distinct(allc["T"], allc["th_grasp"], rng.permutation(n_valid), K)
    sel = {k: val[pick] for k, val in allc.items()}
    lo, hi = (lim[robot.n_arm :] for lim in robot.joint_limits)
    Ts_oh = invert_transform(T_wo) @ sel["T"]
    grasps = Grasps.create(Ts_oh, np.clip(sel["th_pre"], lo, hi), np.clip(sel["th_grasp"], lo, hi))
    return HeuristicProposals(
        grasps=grasps,
        Ts_world_hand=sel["T"],
        contacts_world=sel["contacts"],
        contact_active=sel["active"],
        thetas_touch=sel["th_touch"],
        touch_residual=sel["resid"],
        is_top_down=sel["top"],
        is_rim=sel["rim"],
        is_part=sel["part"],
        is_pinch=sel["pinch"],
        n_candidates=n_cand,
        n_distinct=len(pick),
        n_valid=n_valid,
        rejected=rejected,
    )


def propose_grasps(
    points_world: npt.ArrayLike,
    T_world_object: npt.ArrayLike,
    robot: RobotModel,
    cfg: HeuristicConfig | None = None,
    table_z: float | None = None,
) -> Grasps:
    """K heuristic precision grasps of the object seen as ``points_world`` [N, 3].

    Returns `Grasps` in the frame ``T_world_object`` [4, 4] (e.g.
    :func:`fpte.scene.pointcloud.object_frame_from_cloud`): palm-site poses, collision-checked
    open pre-grasps ``theta_p`` and squeezing grasps ``theta_g``. ``table_z`` (world z of the
    table top) enables the table checks. Rows of the cloud with NaN are ignored. If fewer than K
    candidates pass every check within ``cfg.max_rounds``, or fewer are distinct, fewer than K
    are returned, never copies (`propose_grasps_detailed` reports ``n_valid`` and
    ``n_distinct``). Deterministic for a given ``cfg.seed``.
    Raises PerceptionError for an unusable cloud, PlanningError if no candidate passes.
    """
    return propose_grasps_detailed(points_world, T_world_object, robot, cfg, table_z).grasps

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

Hand-frame convention (see :mod:`fpte.grasp.grasp`): the palm site frame, ``x`` = palm normal
(the fingers curl toward ``+x``), ``z`` = finger direction, ``y`` toward the index finger.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fpte.errors import ConfigError, PerceptionError, PlanningError, ShapeError
from fpte.grasp.frames import as_transform, invert_transform
from fpte.grasp.geometry import ConvexRegion, estimate_normals
from fpte.grasp.grasp import Grasps
from fpte.grasp.stages import (  # noqa: F401  (the shared stages, re-exported for the tests)
    HAND_SELF_MARGIN,
    _candidates,
    _central_fingers,
    _Checks,
    _digits,
    _estimate_shape,
    _evaluate,
    _finger_offsets,
    _preshape,
    _Shape,
    fingertip_ik,
)
from fpte.robot.hand import HandKinematics
from fpte.robot.robot_model import RobotModel
from fpte.robot.rotations import geodesic_angle
from fpte.scene.pointcloud import drop_invalid, validate_cloud

__all__ = [
    "ConvexRegion",
    "HandKinematics",
    "HeuristicConfig",
    "HeuristicProposals",
    "estimate_normals",
    "fingertip_ik",
    "propose_grasps",
    "propose_grasps_detailed",
]


@dataclass(frozen=True)
class HeuristicConfig:
    """Parameters of the heuristic (metres, radians unless named ``_deg``).

    Attributes:
        n_grasps: K, the number of proposals returned.
        standoff_range: palm-face distance from the surface along the approach axis, sampled.
        n_rolls: discrete rolls about the approach axis (evenly spaced, random phase per pose).
        top_down_fraction: share of candidates approaching straight down; the rest approach
            along sampled surface normals.
        max_approach_tilt_deg: largest angle between the approach direction (palm normal) and
            world down; above 90 allows side approaches, below 180 rejects those from under.
        normal_k: neighbours of the PCA normal estimate.
        pinch_offset: where along the finger direction (palm ``z``) the pinch centre sits.
        thumb_lateral: palm ``y`` of the thumb's contact line (the pinch centre's ``y``).
        finger_spacing: lateral distance between neighbouring fingers' contact lines.
        min_finger_spacing: fingers closer than this (narrow objects) are left out of contact.
        contact_depth_fraction: contact depth below the surface point, as a fraction of the
            object's thickness along the approach axis, limited to ``contact_depth_range``.
        contact_x_range: reach of the contacts along the palm normal, from the palm face.
        center_jitter: std of the pinch axis' offset from the object's centre.
        side_top_margin: side approaches raise the pinch axis by up to the object's half height
            less this (uniformly sampled).
        touch_penetration: with the fingertips touching their contacts, no fingertip sphere may
            be deeper than this in the cloud elsewhere (e.g. a bottle's shoulder under its neck).
        contact_tube_radius: cloud points this close to a contact line count as on it.
        pre_clearance: theta_p keeps each fingertip this far out of its contact.
        squeeze: theta_g pushes each fingertip this far past the surface.
        collision_margin: extra clearance of the hand spheres from the hull.
        table_clearance: every hand sphere of theta_p stays this far above the table.
        approach_sweep: theta_p is also checked backed off by these distances along the axis.
        contact_tolerance: a contact counts as reached within this IK residual.
        oversample: candidates drawn per requested grasp and round.
        max_rounds: rounds of sampling before giving up on finding K valid grasps.
        pinch_grasps: add the table pinch family (:mod:`fpte.grasp.pinch`) for objects at most
            ``pinch_max_height`` tall and ``pinch_max_width`` across: index and thumb tips
            ``pinch_table_clearance`` above the table, the palm ``pinch_palm_height_range``
            above the tips and ``pinch_palm_offset_range`` back along the pinch axis, with
            ``pinch_pre_clearance`` and ``pinch_squeeze`` in place of the others'; the pinch
            axis' world yaw drawn from ``pinch_yaw_range``.
        ik_iterations, ik_damping, ik_step_limit: fingertip damped least squares.
        preshape: nominal open hand [H] where the fingertip IK starts; None: the Allegro
            pinch pre-grasp for a 16-joint hand, else the robot's ``theta_open``.
        thumb_site: index of the thumb in ``RobotModel.fingertip_sites`` (-1: the last).
        rim_grasps: add the rim family (:mod:`fpte.grasp.rim`) where the cloud shows an open top.
        hand_self_check: reject a ``theta_p`` whose fingers touch one another (the planners'
            self-collision pairs of the hand, at `HAND_SELF_MARGIN`): no collision-free
            trajectory can end there.
        part_grasps: add the part family (:mod:`fpte.grasp.parts`) where the cloud cuts into
            convex parts side by side (a hammer's head and handle).
        view_point: the camera's position (world), which the rim family needs to tell the inner
            face of a wall from the outer; None: the scene's fixed camera (`CameraConfig`).
        seed: the random generator's seed (the proposals are a function of the inputs and it).
    """

    n_grasps: int = 32
    standoff_range: tuple[float, float] = (0.02, 0.06)
    n_rolls: int = 8
    top_down_fraction: float = 0.5
    max_approach_tilt_deg: float = 100.0
    normal_k: int = 16
    pinch_offset: float = 0.06
    thumb_lateral: float = 0.01
    finger_spacing: float = 0.03
    min_finger_spacing: float = 0.025
    contact_depth_fraction: float = 0.5
    contact_depth_range: tuple[float, float] = (0.012, 0.05)
    contact_x_range: tuple[float, float] = (0.045, 0.105)
    center_jitter: float = 0.008
    side_top_margin: float = 0.02
    touch_penetration: float = 0.004
    contact_tube_radius: float = 0.006
    pre_clearance: float = 0.025
    squeeze: float = 0.015
    collision_margin: float = 0.003
    table_clearance: float = 0.008
    approach_sweep: tuple[float, ...] = (0.03, 0.06, 0.09, 0.12)
    contact_tolerance: float = 0.008
    oversample: int = 8
    max_rounds: int = 4
    ik_iterations: int = 40
    ik_damping: float = 0.01
    ik_step_limit: float = 0.25
    preshape: tuple[float, ...] | None = None
    thumb_site: int = -1
    rim_grasps: bool = True
    part_grasps: bool = True
    pinch_grasps: bool = False  # off: it seldom lifts through a planner (docs/experiments.md, session 18)
    pinch_max_height: float = 0.045
    pinch_max_width: float = 0.07
    pinch_table_clearance: float = 0.006
    pinch_palm_height_range: tuple[float, float] = (0.07, 0.11)
    pinch_palm_offset_range: tuple[float, float] = (-0.07, -0.04)
    pinch_pre_clearance: float = 0.015
    pinch_squeeze: float = 0.01
    pinch_yaw_range: tuple[float, float] = (0.0, float(np.pi))  # world yaw of the pinch axis (rad)
    hand_self_check: bool = True
    view_point: tuple[float, float, float] | None = None
    seed: int = 0
    # the compiled kernels of `fpte.grasp.fused` where numba is installed (False: the numpy
    # stages, as data jobs made before them)
    compiled: bool = True
    # with `compiled`, also the second round (`fpte.grasp.fused_stages`: compiled checks and
    # contacts, candidates dropped at their first failed check, bounded part cuts); the same
    # proposals up to float64 round-off at a threshold (False: as data jobs made before it)
    compiled_stages2: bool = True

    def __post_init__(self) -> None:
        def positive(name: str) -> None:
            if not getattr(self, name) > 0:
                raise ConfigError(f"HeuristicConfig.{name} must be > 0, got {getattr(self, name)}")

        for name in ("n_grasps", "n_rolls", "normal_k", "oversample", "max_rounds", "ik_iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise ConfigError(f"HeuristicConfig.{name} must be an int >= 1, got {v!r}")
        if self.normal_k < 3:
            raise ConfigError(f"HeuristicConfig.normal_k must be >= 3 for a PCA normal, got {self.normal_k}")
        for name in ("standoff_range", "contact_depth_range", "contact_x_range", "pinch_palm_height_range"):
            lo, hi = getattr(self, name)
            if not (0 <= lo <= hi):
                raise ConfigError(f"HeuristicConfig.{name} must be 0 <= lo <= hi, got {(lo, hi)}")
        if self.standoff_range[0] <= 0:
            raise ConfigError("HeuristicConfig.standoff_range must start above 0 (palm off the surface)")
        if not 0.0 <= self.top_down_fraction <= 1.0:
            raise ConfigError(
                f"HeuristicConfig.top_down_fraction must be in [0, 1], got {self.top_down_fraction}"
            )
        if not 0.0 < self.max_approach_tilt_deg <= 180.0:
            raise ConfigError(
                f"HeuristicConfig.max_approach_tilt_deg must be in (0, 180], got {self.max_approach_tilt_deg}"
            )
        for name in (
            "finger_spacing",
            "min_finger_spacing",
            "contact_tolerance",
            "ik_damping",
            "ik_step_limit",
            "contact_tube_radius",
        ):
            positive(name)
        for name in (
            "pre_clearance",
            "squeeze",
            "collision_margin",
            "table_clearance",
            "center_jitter",
            "side_top_margin",
            "touch_penetration",
            "pinch_max_height",
            "pinch_max_width",
            "pinch_table_clearance",
            "pinch_pre_clearance",
            "pinch_squeeze",
        ):
            if getattr(self, name) < 0:
                raise ConfigError(f"HeuristicConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 < self.contact_depth_fraction <= 1.0:
            raise ConfigError(
                f"HeuristicConfig.contact_depth_fraction must be in (0, 1], got {self.contact_depth_fraction}"
            )
        if self.view_point is not None and not (
            len(self.view_point) == 3 and np.all(np.isfinite(np.asarray(self.view_point, dtype=float)))
        ):
            raise ConfigError(
                f"HeuristicConfig.view_point must be 3 finite numbers or None, got {self.view_point}"
            )
        for rng_name in ("pinch_palm_offset_range", "pinch_yaw_range"):
            lo, hi = getattr(self, rng_name)
            if not lo <= hi:
                raise ConfigError(f"HeuristicConfig.{rng_name} must be lo <= hi, got {(lo, hi)}")
        if any(d < 0 for d in self.approach_sweep):
            raise ConfigError("HeuristicConfig.approach_sweep distances must be >= 0")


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


_FAMILIES = ("rim", "part", "pinch")  # the tagged families beside the heuristic's own pinches


def _tagged(c: dict[str, np.ndarray], family: str | None) -> dict[str, np.ndarray]:
    """Candidates ``c`` with a boolean column per family in `_FAMILIES`, True for ``family``."""
    n = len(c["valid"])
    return {**c, **{f: np.full(n, f == family) for f in _FAMILIES}}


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
    rng = np.random.default_rng(cfg.seed)
    shape = _estimate_shape(pts, cfg, table_z)
    open_top = None
    if cfg.rim_grasps:  # bowls, cups: the rim family, on a generator of its own
        from fpte.grasp import rim
        from fpte.scene.scene_config import CameraConfig

        view = cfg.view_point if cfg.view_point is not None else CameraConfig().pos
        open_top = rim.detect_open_top(shape, len(pts), view)
        rim_rng = np.random.default_rng([cfg.seed, 1])
    parts = None
    if cfg.part_grasps:  # hammers, dumbbells, L-shapes: pinches of one part at a time
        from fpte.grasp import parts as part_family

        parts = part_family.split_parts(pts, cfg, table_z)
        part_rng = np.random.default_rng([cfg.seed, 2])
    from fpte.grasp import pinch

    small = pinch.applies(shape, cfg, table_z)  # small objects: the table pinch family
    pinch_rng = np.random.default_rng([cfg.seed, 3])
    theta0 = _preshape(robot, cfg)
    K = cfg.n_grasps
    M = K * cfg.oversample
    keep: list[dict[str, np.ndarray]] = []
    n_cand = n_valid = 0
    rejected: dict[str, int] = {}
    for _ in range(cfg.max_rounds):
        c, rej = _candidates(shape, hand, theta0, cfg, table_z, M, rng)
        c = _tagged(c, None)
        if open_top is not None:
            c2, rej2 = rim.rim_candidates(open_top, shape, hand, theta0, cfg, table_z, M, rim_rng)
            c = {k: np.concatenate([c[k], v]) for k, v in _tagged(c2, "rim").items()}
            rej = {**rej, **rej2}
            n_cand += M
        if parts is not None:
            c3, rej3 = part_family.part_candidates(parts, hand, theta0, cfg, table_z, M, part_rng)
            c = {k: np.concatenate([c[k], v]) for k, v in _tagged(c3, "part").items()}
            rej = {**rej, **rej3}
            n_cand += len(c3["valid"])
        if small:
            assert table_z is not None
            c4, rej4 = pinch.pinch_candidates(shape, hand, theta0, cfg, table_z, M, pinch_rng)
            c = {k: np.concatenate([c[k], v]) for k, v in _tagged(c4, "pinch").items()}
            rej = {**rej, **rej4}
            n_cand += M
        for k_, v_ in rej.items():
            rejected[k_] = rejected.get(k_, 0) + v_
        n_cand += M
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
    allc = {k: np.concatenate([p[k] for p in keep]) for k in keep[0]}
    # up to K distinct valid candidates, families mixed as drawn; never repeated to fill K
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

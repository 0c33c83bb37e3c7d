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
from functools import cached_property
from typing import Protocol

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from fpte._validate import as_array
from fpte.errors import ConfigError, PerceptionError, PlanningError, ShapeError
from fpte.grasp.frames import as_transform, invert_transform
from fpte.grasp.geometry import ConvexRegion, estimate_normals
from fpte.grasp.grasp import Grasps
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

# The Allegro pre-grasp that the scripted top-down pinch uses: fingers half curled, thumb opposed.
_ALLEGRO_PRESHAPE = (0.0, 0.7, 0.4, 0.2) * 3 + (1.396, 0.1, 0.2, 0.3)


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
    hand_self_check: bool = True
    view_point: tuple[float, float, float] | None = None
    seed: int = 0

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
        for name in ("standoff_range", "contact_depth_range", "contact_x_range"):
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
        if any(d < 0 for d in self.approach_sweep):
            raise ConfigError("HeuristicConfig.approach_sweep distances must be >= 0")


# ================================================================== geometry
def _complete_cloud(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cloud plus its copy turned 180 degrees about the vertical axis through the centre
    of its horizontal bounding box (the unseen back of a centrally symmetric object)."""
    c = 0.5 * (points[:, :2].min(axis=0) + points[:, :2].max(axis=0))
    back = points.copy()
    back[:, :2] = 2 * c - points[:, :2]
    nb = normals.copy()
    nb[:, :2] *= -1.0
    return np.concatenate([points, back]), np.concatenate([normals, nb])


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


def fingertip_ik(
    hand: HandKinematics,
    thetas_start: npt.ArrayLike,
    targets_palm: npt.ArrayLike,
    active: npt.ArrayLike | None = None,
    iterations: int = 40,
    damping: float = 0.01,
    step_limit: float = 0.25,
    theta_rest: npt.ArrayLike | None = None,
    rest_gain: float = 0.2,
) -> tuple[np.ndarray, np.ndarray]:
    """Damped-least-squares fingertip IK, every finger on its own joints, B problems at once.

    thetas_start [B, H]; targets_palm [B, F, 3] fingertip-site targets in the palm frame;
    active [B, F] (default all): inactive fingers keep their start joints. A finger has more
    joints than its tip has coordinates: ``theta_rest`` ([H] or [B, H]) picks the posture, by
    pulling the joints toward it (``rest_gain`` per iteration) in the Jacobian's null space.
    Returns (thetas [B, H] within the joint limits, residual [B, F] m; 0 where inactive).
    """
    robot = hand.robot
    th = as_array(thetas_start, (None, robot.n_hand), "thetas_start").copy()
    B, F = th.shape[0], hand.n_tips
    tg = as_array(targets_palm, (B, F, 3), "targets_palm")
    act = np.ones((B, F), bool) if active is None else np.asarray(active, bool)
    if act.shape != (B, F):
        raise ShapeError(f"active: expected shape ({B}, {F}), got {act.shape}")
    lo, hi = (lim[robot.n_arm :] for lim in robot.joint_limits)
    mask = hand.tip_joint_mask[None] & act[:, :, None]  # [B, F, H]
    lam2 = damping**2
    rest = None
    if theta_rest is not None:
        rest = np.broadcast_to(np.asarray(theta_rest, dtype=float), th.shape)
    moving = mask.any(axis=1)  # [B, H] joints of active fingers
    for it in range(iterations):
        tips, jac = hand.jacobians(th)
        e = np.where(act[..., None], tg - tips, 0.0)
        Jm = jac * mask[:, :, None, :]  # [B, F, 3, H]
        JJt = Jm @ np.swapaxes(Jm, -1, -2) + lam2 * np.eye(3)
        W = np.linalg.solve(JJt, Jm)  # [B, F, 3, H] = (J J^T + l^2)^-1 J
        dq = np.einsum("bfih,bfi->bh", W, e)
        if rest is not None and it < iterations - iterations // 4:  # the last quarter converges
            r = np.where(moving, rest - th, 0.0) * rest_gain
            # (I - J^+ J) r, finger by finger (their joints are disjoint)
            dq += r - np.einsum("bfih,bfij,bj->bh", Jm, W, r)
        th = np.clip(th + np.clip(dq, -step_limit, step_limit), lo, hi)
    tips, _ = hand.forward(th)
    resid = np.where(act, np.linalg.norm(tg - tips, axis=-1), 0.0)
    return th, resid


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
    n_candidates: int
    n_distinct: int
    n_valid: int
    rejected: dict[str, int]


@dataclass(frozen=True, eq=False)
class _Shape:
    points: np.ndarray  # completed cloud [N2, 3]
    normals: np.ndarray  # [N2, 3]
    region: ConvexRegion

    @cached_property
    def tree(self) -> cKDTree:
        return cKDTree(self.points)


def _estimate_shape(points: np.ndarray, cfg: HeuristicConfig, table_z: float | None) -> _Shape:
    c_xy = 0.5 * (points[:, :2].min(axis=0) + points[:, :2].max(axis=0))
    center = np.array([c_xy[0], c_xy[1], points[:, 2].mean()])
    normals = estimate_normals(points, cfg.normal_k, center)
    full, full_n = _complete_cloud(points, normals)
    floor = full.copy()
    floor[:, 2] = points[:, 2].min() if table_z is None else min(table_z, points[:, 2].min())
    region = ConvexRegion.from_points(np.concatenate([full, floor]))
    return _Shape(points=full, normals=full_n, region=region)


def _preshape(robot: RobotModel, cfg: HeuristicConfig) -> np.ndarray:
    if cfg.preshape is not None:
        th = as_array(cfg.preshape, (robot.n_hand,), "HeuristicConfig.preshape")
    elif robot.n_hand == len(_ALLEGRO_PRESHAPE):
        th = np.array(_ALLEGRO_PRESHAPE)
    else:
        th = robot.theta_open.copy()
    lo, hi = (lim[robot.n_arm :] for lim in robot.joint_limits)
    return np.clip(th, lo, hi)


def _finger_offsets(n_fingers: int, spacing: float) -> np.ndarray:
    """Lateral offsets of the fingers' contact lines, first finger at +y."""
    return spacing * (np.arange(n_fingers)[::-1] - (n_fingers - 1) / 2)


def _sample_candidates(
    shape: _Shape, cfg: HeuristicConfig, M: int, rng: np.random.Generator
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
    shape: _Shape,
    cfg: HeuristicConfig,
    M: int,
    rng: np.random.Generator,
    table_z: float | None,
    tip_radius: float,
) -> _PalmPoses:
    reg = shape.region
    n, roll, top = _sample_candidates(shape, cfg, M, rng)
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
        unit = _finger_offsets(count, 1.0)
        for j, f in enumerate(_central_fingers(fingers, count)):
            y_lines[fits, f] = unit[j] * sp[fits]
            active[fits, f] = True
        assigned |= fits
    return centre[:, None, :] + y_lines[:, :, None] * y_h[:, None, :], active


def _digits(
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


def _candidates(
    shape: _Shape,
    hand: HandKinematics,
    theta0: np.ndarray,
    cfg: HeuristicConfig,
    table_z: float | None,
    M: int,
    rng: np.random.Generator,
    occupancy: _Occupancy | None = None,
    tree: cKDTree | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Draw M candidates and run every stage: (arrays of the last stage's candidates with their
    ``valid`` mask, rejections per check, each candidate counted at the first check it fails).
    Contacts come from ``shape``; the collision checks run against ``occupancy`` and the
    buried-fingertip check against ``tree`` (default: the shape's own hull and points; the
    part family passes every part's)."""
    reg = shape.region
    F = hand.n_tips
    thumb, fingers, theta_open = _digits(hand, theta0, cfg)
    check = _Checks(M)
    # 1. palm poses
    poses = _palm_poses(shape, cfg, M, rng, table_z, hand.tip_radius)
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
    contacts, c_normals, from_cloud = _cloud_contacts(
        shape, a, z_h, side, cfg.contact_tube_radius, contacts, c_normals
    )
    active &= hit | from_cloud
    check("contact line misses the object", active[:, thumb] & active[:, fingers].any(axis=1))
    return _evaluate(
        hand,
        theta0,
        theta_open,
        cfg,
        table_z,
        R,
        p_palm,
        n,
        top,
        contacts,
        c_normals,
        active,
        reg if occupancy is None else occupancy,
        shape.tree if tree is None else tree,
        check,
    )


class _Checks:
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


class _Occupancy(Protocol):
    def clear_of(self, x: np.ndarray, r: npt.ArrayLike) -> np.ndarray: ...


def _evaluate(
    hand: HandKinematics,
    theta0: np.ndarray,
    theta_open: np.ndarray,
    cfg: HeuristicConfig,
    table_z: float | None,
    R: np.ndarray,
    p_palm: np.ndarray,
    n: np.ndarray,
    top: np.ndarray,
    contacts: np.ndarray,
    c_normals: np.ndarray,
    active: np.ndarray,
    occupancy: _Occupancy,
    tree: cKDTree,
    check: _Checks,
) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """The stages every family shares, for palm poses (R [M, 3, 3], p_palm [M, 3], approach
    normals n [M, 3]) with their contacts and contact normals [M, F, 3] (world), ``active``
    [M, F]: fingertip IK, the buried-fingertip check against the cloud ``tree`` and the
    collision checks against ``occupancy`` and the table. Returns what `_candidates` returns."""
    # 3. fingertip IK in the palm frame: touching, backed off (theta_p), pushed in (theta_g)
    Rt = np.swapaxes(R, 1, 2)
    c_palm = np.einsum("mij,mfj->mfi", Rt, contacts - p_palm[:, None, :])
    n_palm = np.einsum("mij,mfj->mfi", Rt, c_normals)
    touch = c_palm + hand.tip_radius * n_palm

    def ik(start: np.ndarray, targets: np.ndarray, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return fingertip_ik(hand, start, targets, act, cfg.ik_iterations, cfg.ik_damping, cfg.ik_step_limit)

    # fingers out of contact stay open, out of the way (the preshape curls them toward the table)
    idle = (hand.tip_joint_mask[None] & ~active[:, :, None]).any(axis=1)  # [M, H]
    start = np.where(idle, theta_open[None], theta0[None])
    th_touch, resid = ik(start, touch, active)
    check("contact out of the fingers' reach", np.all(resid <= cfg.contact_tolerance, axis=1))
    # touching its contact, a fingertip must not be buried in another part of the object
    _, sph_t = hand.forward(th_touch)
    which = hand.tip_sphere_index
    sph_tw = np.einsum("mij,msj->msi", R, sph_t[:, which]) + p_palm[:, None, :]
    dist, _ = tree.query(sph_tw.reshape(-1, 3))
    buried = dist.reshape(len(R), -1) < hand.sphere_radii[which] - cfg.touch_penetration
    check("fingers buried in the object when touching", ~buried.any(axis=1))
    keep = check.keep()
    R, p_palm, n, top, active = R[keep], p_palm[keep], n[keep], top[keep], active[keep]
    contacts, touch, n_palm = contacts[keep], touch[keep], n_palm[keep]
    th_touch, resid = th_touch[keep], resid[keep]
    th_pre, _ = ik(th_touch, touch + cfg.pre_clearance * n_palm, active)
    th_grasp, _ = ik(th_touch, touch - cfg.squeeze * n_palm, active)
    # 4. theta_p clears the object and the table at the pose and backed off along the axis
    radii = hand.sphere_radii[None]
    _, sph = hand.forward(th_pre)
    if cfg.hand_self_check:  # and the fingers clear one another
        i, j = _hand_self_pairs(hand)
        gap = np.linalg.norm(sph[:, i] - sph[:, j], axis=-1) - hand.sphere_radii[i] - hand.sphere_radii[j]
        check("theta_p self-collides", np.all(gap > HAND_SELF_MARGIN, axis=1))
    sph_w = np.einsum("mij,msj->msi", R, sph) + p_palm[:, None, :]
    for off in (0.0, *cfg.approach_sweep):
        pts = sph_w + off * n[:, None, :]
        check("theta_p hits the object", occupancy.clear_of(pts, radii + cfg.collision_margin).all(axis=1))
        if table_z is not None:
            check("theta_p hits the table", np.all(pts[..., 2] - radii > table_z + cfg.table_clearance, 1))
    if table_z is not None:  # closing must not drive the hand into the table either
        _, sph_g = hand.forward(th_grasp)
        sph_gw = np.einsum("mij,msj->msi", R, sph_g) + p_palm[:, None, :]
        check("theta_g goes below the table", np.all(sph_gw[..., 2] - radii > table_z, axis=1))
    T = np.zeros((len(R), 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = p_palm
    T[:, 3, 3] = 1.0
    out = dict(
        valid=check.valid,
        T=T,
        th_pre=th_pre,
        th_grasp=th_grasp,
        th_touch=th_touch,
        contacts=contacts,
        active=active,
        resid=resid,
        top=top,
    )
    return out, check.rejected


HAND_SELF_MARGIN = 0.001  # m between the hand's own spheres (the fabrics planner's self_margin)


def _hand_self_pairs(hand: HandKinematics) -> tuple[np.ndarray, np.ndarray]:
    """The planners' self-collision pairs among the hand's spheres, as indices into
    ``hand.forward``'s spheres."""
    from fpte.planning.collision import allowed_self_pairs

    pairs = allowed_self_pairs(hand.robot)
    local = np.full(len(hand.robot.collision_spheres), -1)
    local[hand.sphere_index] = np.arange(len(hand.sphere_index))
    li, lj = local[pairs[:, 0]], local[pairs[:, 1]]
    both = (li >= 0) & (lj >= 0)
    return li[both], lj[both]


def _cloud_contacts(
    shape: _Shape,
    a: np.ndarray,
    z_dir: np.ndarray,
    side: np.ndarray,
    radius: float,
    contacts: np.ndarray,
    normals: np.ndarray,
    min_facing: float = 0.5,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contacts from the cloud: along each line ``a[m, f] + t z_dir[m]``, the cloud point within
    ``radius`` of it with the largest ``side[f] * t`` among those whose normal faces the finger
    (``side[f] * n . z_dir > min_facing``). Lines without such points keep the given
    ``contacts`` / ``normals`` [M, F, 3]. Returns (contacts, normals, found [M, F])."""
    pts, nrm = shape.points, shape.normals
    contacts, normals = contacts.copy(), normals.copy()
    found = np.zeros(a.shape[:2], bool)
    pp = np.einsum("ni,ni->n", pts, pts)
    F = a.shape[1]
    chunk = max(1, 4_000_000 // max(len(pts) * F, 1))
    for s0 in range(0, a.shape[0], chunk):
        sl = slice(s0, s0 + chunk)
        am, zm = a[sl], z_dir[sl]
        m = am.shape[0]
        # t along the line and squared distance to it, through matrix products
        pa = (am.reshape(-1, 3) @ pts.T).reshape(m, F, -1)  # [m, F, N]
        az = np.einsum("mfi,mi->mf", am, zm)
        t = (zm @ pts.T)[:, None, :] - az[..., None]
        perp2 = pp - 2 * pa + np.einsum("mfi,mfi->mf", am, am)[..., None] - t * t
        # only surface that faces the finger: a face the line grazes says nothing about
        # where the line leaves the object
        facing = side[None, :, None] * (zm @ nrm.T)[:, None, :]  # [m, F, N]
        near = (perp2 < radius**2) & (facing > min_facing)
        score = np.where(near, side[None, :, None] * t, -np.inf)
        best = np.argmax(score, axis=-1)  # [m, F]
        ok = np.isfinite(np.take_along_axis(score, best[..., None], -1)[..., 0])
        t_best = np.take_along_axis(t, best[..., None], -1)[..., 0]
        c = am + t_best[..., None] * zm[:, None, :]
        contacts[sl] = np.where(ok[..., None], c, contacts[sl])
        normals[sl] = np.where(ok[..., None], nrm[best], normals[sl])
        found[sl] = ok
    return contacts, normals, found


def _central_fingers(fingers: list[int], count: int) -> list[int]:
    """``count`` neighbouring fingers from the middle of the row (+y side first)."""
    start = (len(fingers) - count) // 2
    return fingers[start : start + count]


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
    hand = hand if hand is not None else HandKinematics(robot)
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
    theta0 = _preshape(robot, cfg)
    K = cfg.n_grasps
    M = K * cfg.oversample
    keep: list[dict[str, np.ndarray]] = []
    n_cand = n_valid = 0
    rejected: dict[str, int] = {}
    for _ in range(cfg.max_rounds):
        c, rej = _candidates(shape, hand, theta0, cfg, table_z, M, rng)
        c["rim"] = np.zeros(len(c["valid"]), bool)
        c["part"] = np.zeros(len(c["valid"]), bool)
        if open_top is not None:
            c2, rej2 = rim.rim_candidates(open_top, shape, hand, theta0, cfg, table_z, M, rim_rng)
            c2["rim"] = np.ones(len(c2["valid"]), bool)
            c2["part"] = np.zeros(len(c2["valid"]), bool)
            c = {k: np.concatenate([c[k], c2[k]]) for k in c}
            rej = {**rej, **rej2}
            n_cand += M
        if parts is not None:
            c3, rej3 = part_family.part_candidates(parts, hand, theta0, cfg, table_z, M, part_rng)
            c3["rim"] = np.zeros(len(c3["valid"]), bool)
            c3["part"] = np.ones(len(c3["valid"]), bool)
            c = {k: np.concatenate([c[k], c3[k]]) for k in c}
            rej = {**rej, **rej3}
            n_cand += len(c3["valid"])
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

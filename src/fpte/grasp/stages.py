"""The stages every family of the grasp heuristic shares (`fpte.grasp.heuristic`, the rim
family `fpte.grasp.rim`, the part family `fpte.grasp.parts`): the shape estimate of a cloud,
palm poses and contact lines of the pinch families, fingertip IK, and the checks (reach,
buried fingertips, the hand's self-collision, the object and the table) that every candidate
passes. `fpte.grasp.heuristic` holds the configuration and the selection of the proposals.
The hot stages have compiled twins in `fpte.grasp.fused` (``HeuristicConfig.compiled``) and a
second round in `fpte.grasp.fused_stages` (``HeuristicConfig.compiled_stages2``).

Size: over 500 lines because the stages share private types (`_Shape`, `_PalmPoses`,
`_Checks`) and each keeps its numpy form beside the switches to its compiled twins.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Protocol

import numpy as np
import numpy.typing as npt
import torch
from scipy.spatial import cKDTree

from fpte._validate import as_array
from fpte.errors import ShapeError
from fpte.grasp import fused_stages
from fpte.grasp.fused import cloud_contacts
from fpte.grasp.geometry import ConvexRegion, estimate_normals
from fpte.robot.hand import HandKinematics
from fpte.robot.numba_kinematics import HAVE_NUMBA
from fpte.robot.robot_model import RobotModel

if TYPE_CHECKING:
    from fpte.grasp.heuristic import HeuristicConfig

# The Allegro pre-grasp that the scripted top-down pinch uses: fingers half curled, thumb opposed.
_ALLEGRO_PRESHAPE = (0.0, 0.7, 0.4, 0.2) * 3 + (1.396, 0.1, 0.2, 0.3)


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
    compiled: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Damped-least-squares fingertip IK, every finger on its own joints, B problems at once.

    thetas_start [B, H]; targets_palm [B, F, 3] fingertip-site targets in the palm frame;
    active [B, F] (default all): inactive fingers keep their start joints. A finger has more
    joints than its tip has coordinates: ``theta_rest`` ([H] or [B, H]) picks the posture, by
    pulling the joints toward it (``rest_gain`` per iteration) in the Jacobian's null space.
    Returns (thetas [B, H] within the joint limits, residual [B, F] m; 0 where inactive).
    ``compiled``: the same iteration in `fpte.grasp.fused` (where numba is installed).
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
    if compiled and HAVE_NUMBA and B:
        return hand.compiled.ik(  # type: ignore[attr-defined, no-any-return]
            th, tg, act, iterations, damping, step_limit, rest, rest_gain, lo, hi
        )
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
    hit, t_in, t_out, _, _ = reg.clip_lines(q + far * n, -n, compiled=cfg.compiled)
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
    lhit, l_in, l_out, _, _ = reg.clip_lines(centre, y_h, compiled=cfg.compiled)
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
    hit, t_in, t_out, n_in, n_out = reg.clip_lines(a, d, compiled=cfg.compiled)
    is_thumb = np.arange(F) == thumb
    t_c = np.where(hit, np.where(is_thumb[None], t_in, t_out), 0.0)
    contacts = a + t_c[..., None] * d
    c_normals = np.where(is_thumb[None, :, None], n_in, n_out)
    # where the (completed) cloud has points along a contact line, its extreme point there is
    # the contact: the hull bridges concavities (a bottle's neck) and would leave the fingers
    # closing on air; the hull stays the fallback where the cloud has no points (unseen faces)
    side = np.where(is_thumb, -1.0, 1.0)
    if cfg.compiled and HAVE_NUMBA:
        compiled = fused_stages.cloud_contacts if fused_stages.enabled(cfg) else cloud_contacts
        contacts, c_normals, from_cloud = compiled(
            shape.points, shape.normals, a, z_h, side, cfg.contact_tube_radius, contacts, c_normals
        )
    else:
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

    def all_clear(self, x: np.ndarray, r: npt.ArrayLike) -> np.ndarray: ...  # compiled, per row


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

    kern = fused_stages.kernels_of(hand) if fused_stages.enabled(cfg) else None
    lo, hi = (lim[hand.robot.n_arm :] for lim in hand.robot.joint_limits)

    def ik(start: np.ndarray, targets: np.ndarray, act: np.ndarray, spheres: bool = True) -> tuple:  # type: ignore[type-arg]
        """(thetas, residuals, with ``spheres`` the hand's spheres there in the palm frame)"""
        it, lam, step = cfg.ik_iterations, cfg.ik_damping, cfg.ik_step_limit
        if kern is not None:
            return kern.ik(start, targets, act, it, lam, step, None, 0.2, lo, hi, spheres)
        th, res = fingertip_ik(hand, start, targets, act, it, lam, step, compiled=cfg.compiled)
        return th, res, hand.forward(th)[1] if spheres else None

    def world(R: np.ndarray, p: np.ndarray, x: np.ndarray) -> np.ndarray:
        """points x [M, S, 3] of palm frames (R, p) [M] in the world"""
        return (
            np.einsum("mij,msj->msi", R, x) + p[:, None, :] if kern is None else fused_stages.rigid(R, p, x)
        )

    # fingers out of contact stay open, out of the way (the preshape curls them toward the table)
    idle = (hand.tip_joint_mask[None] & ~active[:, :, None]).any(axis=1)  # [M, H]
    start = np.where(idle, theta_open[None], theta0[None])
    th_touch, resid, sph_t = ik(start, touch, active)
    check("contact out of the fingers' reach", np.all(resid <= cfg.contact_tolerance, axis=1))
    # touching its contact, a fingertip must not be buried in another part of the object
    which = hand.tip_sphere_index
    sph_tw = world(R, p_palm, sph_t[:, which])
    dist, _ = tree.query(sph_tw.reshape(-1, 3))
    buried = dist.reshape(sph_tw.shape[:2]) < hand.sphere_radii[which] - cfg.touch_penetration
    check("fingers buried in the object when touching", ~buried.any(axis=1))
    keep = check.keep()
    R, p_palm, n, top, active = R[keep], p_palm[keep], n[keep], top[keep], active[keep]
    contacts, touch, n_palm = contacts[keep], touch[keep], n_palm[keep]
    th_touch, resid = th_touch[keep], resid[keep]
    th_pre, _, sph = ik(th_touch, touch + cfg.pre_clearance * n_palm, active)
    # compiled: the object checked only for the candidates still in the running, theta_g solved
    # only for those that pass theta_p's checks (the others keep theta_touch: never picked)
    g: slice | np.ndarray = slice(None)
    if kern is None:
        th_grasp, _, sph_g = ik(th_touch, touch - cfg.squeeze * n_palm, active, table_z is not None)
    # 4. theta_p clears the object and the table at the pose and backed off along the axis
    radii = hand.sphere_radii[None]
    if cfg.hand_self_check:  # and the fingers clear one another
        gap = hand_self_clearance(hand, sph) if kern is None else kern.self_clearance(sph, HAND_SELF_MARGIN)
        check("theta_p self-collides", gap > HAND_SELF_MARGIN)
    sph_w = world(R, p_palm, sph)
    for off in (0.0, *cfg.approach_sweep):
        pts = sph_w + off * n[:, None, :]
        if kern is None:
            clear = occupancy.clear_of(pts, radii + cfg.collision_margin).all(axis=1)
        else:
            clear = check.valid.copy()
            clear[clear] = occupancy.all_clear(pts[clear], radii + cfg.collision_margin)
        check("theta_p hits the object", clear)
        if table_z is not None:
            check("theta_p hits the table", np.all(pts[..., 2] - radii > table_z + cfg.table_clearance, 1))
    if kern is not None:
        g = np.flatnonzero(check.valid)
        th_grasp = th_touch.copy()
        th_grasp[g], _, sph_g = ik(
            th_touch[g], (touch - cfg.squeeze * n_palm)[g], active[g], table_z is not None
        )
    if table_z is not None:  # closing must not drive the hand into the table either
        sph_gw = world(R[g], p_palm[g], sph_g)
        above = np.zeros(len(R), bool)
        above[g] = np.all(sph_gw[..., 2] - radii > table_z, axis=1)
        check("theta_g goes below the table", above)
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


def hand_self_clearance(hand: HandKinematics, spheres_palm: np.ndarray) -> np.ndarray:
    """Hand sphere centres [M, S, 3] (``hand.forward``) -> [M]: the smallest gap between two
    of the hand's spheres that may not touch, exact where it is below `HAND_SELF_MARGIN` and
    a lower bound above it (body pairs whose anchor bound clears the margin are skipped)."""
    x = torch.from_numpy(np.ascontiguousarray(spheres_palm, dtype=np.float64))
    with torch.inference_mode():
        return hand.self_pair_table.min_below(x, HAND_SELF_MARGIN).numpy()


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

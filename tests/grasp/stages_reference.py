"""Numpy references of the grasp heuristic's compiled kernels, used by the tests only as oracles.

Each function computes what a kernel of `fpte.grasp.kernels`, `fpte.robot.hand_kernels` or a
check of `fpte.grasp.geometry` / `fpte.grasp.rim` / `fpte.grasp.parts` computes, the plain way:
[candidates x fingers x points] tables through matrix products, the fingertip IK through
`HandKinematics.jacobians` and `numpy.linalg.solve`, the self clearance through the planners'
`SelfPairTable`, every cut of the part family tried with its two hulls.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import torch

from fpte._validate import as_array
from fpte.grasp.config import SplitConfig
from fpte.grasp.geometry import ConvexRegion
from fpte.grasp.parts import Parts, _extruded_volume
from fpte.grasp.rim import MIN_FACING, WINDOW, ConcaveOccupancy, OpenTop
from fpte.robot.hand import HandKinematics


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
    """`fpte.robot.hand.fingertip_ik` in numpy: all problems at once, per iteration the
    fingertip Jacobians and one 3 x 3 solve per finger."""
    robot = hand.robot
    th = as_array(thetas_start, (None, robot.n_hand), "thetas_start").copy()
    B, F = th.shape[0], hand.n_tips
    tg = as_array(targets_palm, (B, F, 3), "targets_palm")
    act = np.ones((B, F), bool) if active is None else np.asarray(active, bool)
    lo, hi = (lim[robot.n_arm :] for lim in robot.joint_limits)
    mask = hand.tip_joint_mask[None] & act[:, :, None]  # [B, F, H]
    lam2 = damping**2
    rest = None if theta_rest is None else np.broadcast_to(np.asarray(theta_rest, dtype=float), th.shape)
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
            dq += r - np.einsum("bfih,bfij,bj->bh", Jm, W, r)  # (I - J^+ J) r, finger by finger
        th = np.clip(th + np.clip(dq, -step_limit, step_limit), lo, hi)
    tips, _ = hand.forward(th)
    resid = np.where(act, np.linalg.norm(tg - tips, axis=-1), 0.0)
    return th, resid


def hand_self_clearance(hand: HandKinematics, spheres_palm: np.ndarray, tau: float) -> np.ndarray:
    """`HandKernels.self_clearance` through the planners' `SelfPairTable.min_below` (torch)."""
    x = torch.from_numpy(np.ascontiguousarray(spheres_palm, dtype=np.float64))
    with torch.inference_mode():
        return hand.self_pair_table.min_below(x, tau).numpy()


def cloud_contacts(
    pts: np.ndarray,
    nrm: np.ndarray,
    a: np.ndarray,
    z_dir: np.ndarray,
    side: np.ndarray,
    radius: float,
    contacts: np.ndarray,
    normals: np.ndarray,
    min_facing: float = 0.5,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`fpte.grasp.kernels.cloud_contacts` through [M, F, N] tables."""
    contacts, normals = contacts.copy(), normals.copy()
    found = np.zeros(a.shape[:2], bool)
    pp = np.einsum("ni,ni->n", pts, pts)
    F = a.shape[1]
    chunk = max(1, 4_000_000 // max(len(pts) * F, 1))
    for s0 in range(0, a.shape[0], chunk):
        sl = slice(s0, s0 + chunk)
        am, zm = a[sl], z_dir[sl]
        m = am.shape[0]
        pa = (am.reshape(-1, 3) @ pts.T).reshape(m, F, -1)  # [m, F, N]
        az = np.einsum("mfi,mi->mf", am, zm)
        t = (zm @ pts.T)[:, None, :] - az[..., None]
        perp2 = pp - 2 * pa + np.einsum("mfi,mfi->mf", am, am)[..., None] - t * t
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


def wall_contacts(
    points: np.ndarray,
    nrm: np.ndarray,
    inner: np.ndarray,
    outer: np.ndarray,
    a: np.ndarray,
    z_dir: np.ndarray,
    score_sign: np.ndarray,
    side: np.ndarray,
    digit_inner: np.ndarray,
    radius: float,
    window: float = WINDOW,
    min_facing: float = MIN_FACING,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`fpte.grasp.kernels.wall_contacts` through [M, F, N] tables."""
    pts = points
    M, F = a.shape[:2]
    contacts = np.zeros((M, F, 3))
    normals = np.zeros((M, F, 3))
    found = np.zeros((M, F), bool)
    pp = np.einsum("ni,ni->n", pts, pts)
    chunk = max(1, 4_000_000 // max(len(pts) * F, 1))
    for s0 in range(0, M, chunk):
        sl = slice(s0, s0 + chunk)
        am, zm = a[sl], z_dir[sl]
        m = am.shape[0]
        pa = (am.reshape(-1, 3) @ pts.T).reshape(m, F, -1)
        az = np.einsum("mfi,mi->mf", am, zm)
        t = (zm @ pts.T)[:, None, :] - az[..., None]
        perp2 = pp - 2 * pa + np.einsum("mfi,mfi->mf", am, am)[..., None] - t * t
        facing = side[None, :, None] * (zm @ nrm.T)[:, None, :]
        same = np.where(digit_inner[sl][..., None], inner[None, None, :], outer[None, None, :])
        near = (perp2 < radius**2) & (np.abs(t) < window) & (facing > min_facing) & same
        score = np.where(near, score_sign[sl, None, None] * t, -np.inf)
        best = np.argmax(score, axis=-1)
        ok = np.isfinite(np.take_along_axis(score, best[..., None], -1)[..., 0])
        contacts[sl] = pts[best]
        normals[sl] = nrm[best]
        found[sl] = ok
    return contacts, normals, found


def rim_wall_contacts(
    top: OpenTop,
    a: np.ndarray,
    z_dir: np.ndarray,
    score_sign: np.ndarray,
    side: np.ndarray,
    digit_inner: np.ndarray,
    radius: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`wall_contacts` on an open top's points."""
    return wall_contacts(
        top.points, top.normals, top.inner, top.outer, a, z_dir, score_sign, side, digit_inner, radius
    )


def clip_lines(region: ConvexRegion, a: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, ...]:
    """`ConvexRegion.clip_lines` through [lines x facets] tables."""
    num = -(a @ region.A.T + region.b)  # [..., M]: A(a + t d) + b <= 0  <=>  t (A d) <= num
    den = d @ region.A.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / den
    enter = den < -1e-12
    leave = den > 1e-12
    parallel_out = (~enter & ~leave) & (num < 0)
    t_in_all = np.where(enter, t, -np.inf)
    t_out_all = np.where(leave, t, np.inf)
    i_in = np.argmax(t_in_all, axis=-1)
    i_out = np.argmin(t_out_all, axis=-1)
    t_in = np.take_along_axis(t_in_all, i_in[..., None], -1)[..., 0]
    t_out = np.take_along_axis(t_out_all, i_out[..., None], -1)[..., 0]
    hit = (t_in <= t_out) & ~np.any(parallel_out, axis=-1) & np.isfinite(t_in) & np.isfinite(t_out)
    return hit, t_in, t_out, region.A[i_in], region.A[i_out]


def region_clear_of(region: ConvexRegion, x: np.ndarray, r: npt.ArrayLike) -> np.ndarray:
    """`ConvexRegion.clear_of` as ``signed_distance > r`` for the spheres near the region."""
    r = np.broadcast_to(np.asarray(r, dtype=float), x.shape[:-1])
    out = np.ones(x.shape[:-1], bool)
    radius = float(np.max(np.linalg.norm(region.surface - region.center, axis=1)))
    near = np.linalg.norm(x - region.center, axis=-1) <= radius + r
    if np.any(near):
        out[near] = region.signed_distance(x[near]) > r[near]
    return out


def concave_clear_of(occ: ConcaveOccupancy, x: np.ndarray, r: npt.ArrayLike) -> np.ndarray:
    """Per sphere, what `ConcaveOccupancy.all_clear` asks of a row: outside the hull, or
    centred in the cavity and at least r from every cloud point."""
    r = np.broadcast_to(np.asarray(r, dtype=float), x.shape[:-1])
    out = region_clear_of(occ.hull, x, r)
    rest = ~out
    if np.any(rest):
        xs, rs = x[rest], r[rest]
        ok = occ.in_cavity(xs)
        if np.any(ok):
            dist, _ = occ.tree.query(xs[ok])
            ok[ok] = dist > rs[ok]
        out[rest] = ok
    return out


def parts_clear_of(parts: Parts, x: np.ndarray, r: npt.ArrayLike) -> np.ndarray:
    """Per sphere, clear of every part's hull (what `Parts.all_clear` asks of a row)."""
    out = np.ones(x.shape[:-1], bool)
    for s in parts.shapes:
        out &= region_clear_of(s.region, x, r)
    return out


def best_cut(points: np.ndarray, floor_z: float, cfg: SplitConfig) -> tuple[np.ndarray, float] | None:
    """The vertical cut whose halves' extruded hulls fill the least volume, every cut tried
    with both hulls: (mask of one half, volume ratio to the whole's hull), or None if no cut
    keeps ``min_points`` on both sides (`fpte.grasp.parts._paying_cut` where that pays)."""
    xy = points[:, :2] - points[:, :2].mean(axis=0)
    _, vecs = np.linalg.eigh(xy.T @ xy)
    whole = _extruded_volume(points, floor_z)
    if not np.isfinite(whole):
        return None
    best: tuple[np.ndarray, float] | None = None
    for axis in vecs.T:  # the minor and the major horizontal axis
        s = xy @ axis
        for c in np.quantile(s, np.linspace(0.1, 0.9, cfg.cuts)):
            left = s < c
            n_left = int(left.sum())
            if min(n_left, len(s) - n_left) < cfg.min_points:
                continue
            ratio = (
                _extruded_volume(points[left], floor_z) + _extruded_volume(points[~left], floor_z)
            ) / whole
            if best is None or ratio < best[1]:
                best = (left, ratio)
    return best

"""The fabrics rollout's CPU backend: one compiled kernel (numba), every copy integrated to
rest in a loop of its own, the copies spread over the CPU's cores.

The policy is the package's (`fpte.planning.fabrics`), float64. What differs from the tensor
backend (`fabrics.torch`) is only where work is skipped, never what a step computes:

* a distance leaf beyond both the push and the brake range adds exactly nothing, so a copy
  builds only its own near leaves (the tensor step builds those that *any* copy has near);
* a body's spheres are compared with a box or with the object only when the body's bounding
  sphere comes within ``reach`` of it, and an arm sphere with a partner body only when that
  body's bound is nearer than both the leaf range and the nearest partner found so far: the
  distances that steer (within ``reach``) are exact, the others are lower bounds that no leaf
  reads (the clearance only asks whether a copy came within 1 mm);
* a Jacobian row has entries only for the joints that move its body.

The tensor backend runs on CUDA; the two agree step for step to float64 round-off
(`tests/planning/test_fused_core.py`).
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch

from fpte.planning.collision.checker import CollisionChecker
from fpte.planning.collision.cpu import (
    PackedWorld,
    arm_run_near,
    body_centers,
    body_near_world,
    nearest_partner,
    sphere_world,
)
from fpte.planning.collision.torch import SelfPairs
from fpte.planning.fabrics.config import FabricsConfig
from fpte.planning.planner import PlanTargets
from fpte.robot.core import RobotCore
from fpte.robot.numba_kinematics import (
    HAVE_NUMBA,
    body_frames,
    joint_frames,
    njit,
    palm_frame,
    sphere_centers,
)
from fpte.robot.numba_kinematics import cholesky_solve as _cholesky_solve
from fpte.robot.numba_kinematics import rotvec as _rotvec

if HAVE_NUMBA:
    from numba import prange
else:  # pragma: no cover
    prange = range  # type: ignore[misc,assignment]

# indices into the kernel's config vector
(
    C_DT, C_PGAIN, C_RGAIN, C_PSAT, C_RSAT, C_TDAMP, C_OMARGIN, C_SMARGIN, C_PUSH, C_SPUSH, C_PUSHGAIN,
    C_VAPP, C_BRANGE, C_BGAIN, C_DMET, C_LMARGIN, C_LGAIN, C_LMET, C_HGAIN, C_HDAMP, C_POSTGAIN,
    C_DAMP, C_SPEEDFRAC, C_SPEEDDAMP, C_RESTV, C_RESTA, C_RESTPALM, C_RESTTURN, C_RESTHAND,
    C_REACH, C_MARGIN, C_ARRP, C_ARRR, C_ARRV, C_ARRH, C_FREEK, C_FREEPALM, C_FREECLR, C_VIAP, C_VIAR,
) = range(40)  # fmt: skip
N_CFG = 40


def config_vector(c: FabricsConfig, reach: float, margin: float) -> np.ndarray:
    """A `FabricsConfig`'s gains in the kernel's order (``reach``: distances are exact below
    it; ``margin``: the checker's)."""
    v = np.zeros(N_CFG)
    v[C_DT], v[C_PGAIN], v[C_RGAIN] = c.dt, c.position_gain, c.rotation_gain
    v[C_PSAT], v[C_RSAT] = c.position_saturation, c.rotation_saturation
    v[C_TDAMP], v[C_OMARGIN], v[C_SMARGIN] = c.task_damping, c.obstacle_margin, c.self_margin
    v[C_PUSH], v[C_SPUSH], v[C_PUSHGAIN] = c.push_range, c.self_push_range, c.push_gain
    v[C_VAPP], v[C_BRANGE], v[C_BGAIN] = c.approach_speed, c.brake_range, c.brake_gain
    v[C_DMET], v[C_LMARGIN], v[C_LGAIN] = c.distance_metric, c.limit_margin, c.limit_gain
    v[C_LMET], v[C_HGAIN], v[C_HDAMP] = c.limit_metric, c.hand_gain, c.hand_damping
    v[C_POSTGAIN], v[C_DAMP] = c.posture_gain, c.damping
    v[C_SPEEDFRAC], v[C_SPEEDDAMP] = c.speed_fraction, c.speed_damping
    v[C_RESTV], v[C_RESTA] = c.rest_velocity, c.rest_acceleration
    v[C_RESTPALM], v[C_RESTTURN] = c.rest_palm_speed, c.rest_palm_angular_speed
    v[C_RESTHAND] = c.rest_hand_velocity
    v[C_REACH], v[C_MARGIN] = reach, margin
    v[C_ARRP], v[C_ARRR] = c.arrive_position, c.arrive_rotation
    v[C_ARRV], v[C_ARRH] = c.arrive_palm_speed, c.arrive_hand
    v[C_FREEK], v[C_FREEPALM], v[C_FREECLR] = c.free_step_factor, c.free_palm_distance, c.free_clearance
    if c.via is not None:
        v[C_VIAP], v[C_VIAR] = c.via.switch_position, c.via.switch_rotation
    return v


# ---------------------------------------------------------------------- small kernels
@njit(cache=True, inline="always")
def _add_leaf(M, f, row, cols, nc, qd, x, inv_range, cfg, clr):  # type: ignore[no-untyped-def]
    """One 1-D distance leaf (x > 0 apart, Jacobian row[cols[:nc]], cols ascending) into M's
    lower triangle (the Cholesky solve reads no other) and f; keeps in
    clr[2] the least ``x / 2 + 4 dt min(xdot, 0)`` of the leaves (> 0: none closes half its gap
    within 4 steps at its speed) and in clr[3] the least x (the free step's tests)."""
    xdot = 0.0
    for a in range(nc):
        xdot += row[cols[a]] * qd[cols[a]]
    clr[2] = min(clr[2], 0.5 * x + 4.0 * cfg[C_DT] * min(xdot, 0.0))
    clr[3] = min(clr[3], x)
    x = max(x, 1e-3)
    va = cfg[C_VAPP]
    approaching = 0.5 * (1.0 - np.tanh((xdot + va) / (0.5 * va)))
    inv_push = max(1.0 / x - inv_range, 0.0)
    inv_brake = max(1.0 / x - 1.0 / cfg[C_BRANGE], 0.0)
    brake = approaching * xdot * xdot / x if x < cfg[C_BRANGE] else 0.0
    accel = cfg[C_PUSHGAIN] * inv_push + cfg[C_BGAIN] * brake
    g = min(cfg[C_DMET] * (inv_push + approaching * inv_brake), 1e3)
    if g == 0.0:
        return
    for a in range(nc):  # M's lower triangle only (cols ascending): all the solve reads
        ca = cols[a]
        ga = g * row[ca]
        f[ca] += ga * accel
        for b in range(a + 1):
            M[ca, cols[b]] += ga * row[cols[b]]


@njit(cache=True, inline="always")
def _point_row(row, cols, nc, ax_w, a_x_p, c0, c1, c2, n0, n1, n2, sign):  # type: ignore[no-untyped-def]
    """row[cols] += sign * d(n . c)/dq for a point c moved by the joints cols[:nc]:
    a . (c x n) - n . (a x p)."""
    cx0, cx1, cx2 = c1 * n2 - c2 * n1, c2 * n0 - c0 * n2, c0 * n1 - c1 * n0
    for a in range(nc):
        j = cols[a]
        v = ax_w[j, 0] * cx0 + ax_w[j, 1] * cx1 + ax_w[j, 2] * cx2
        v -= n0 * a_x_p[j, 0] + n1 * a_x_p[j, 1] + n2 * a_x_p[j, 2]
        row[j] += sign * v


# ---------------------------------------------------------------------- one step
@njit(cache=True, inline="always")
def _palm_leaf(  # type: ignore[no-untyped-def]
    qd, tp, tR, moves, n_moves, palm_body, palm_R, palm_p, task_w, cfg, R, p, ax_w, p_w, M, f, palm_out,
    Rerr, att, Jp,
):  # fmt: skip
    """The palm attractor: fills palm_out [4, 4] with the palm pose and adds the task-space
    leaf (6 x J Jacobian over the joints that move the palm, metric ``J^T W J``) to M and f."""
    pb = palm_body
    palm_frame(R, p, pb, palm_R, palm_p, palm_out)
    pp0, pp1, pp2 = palm_out[0, 3], palm_out[1, 3], palm_out[2, 3]
    e0, e1, e2 = tp[0] - pp0, tp[1] - pp1, tp[2] - pp2
    # R_err = tR @ R_palm^T
    for i in range(3):
        for j in range(3):
            Rerr[i, j] = tR[i, 0] * palm_out[j, 0] + tR[i, 1] * palm_out[j, 1] + tR[i, 2] * palm_out[j, 2]
    r0, r1, r2 = _rotvec(Rerr)
    n_pos = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    n_rot = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    sat_p = cfg[C_PSAT] / max(n_pos, cfg[C_PSAT])
    sat_r = cfg[C_RSAT] / max(n_rot, cfg[C_RSAT])
    att[0], att[1], att[2] = cfg[C_PGAIN] * sat_p * e0, cfg[C_PGAIN] * sat_p * e1, cfg[C_PGAIN] * sat_p * e2
    att[3], att[4], att[5] = cfg[C_RGAIN] * sat_r * r0, cfg[C_RGAIN] * sat_r * r1, cfg[C_RGAIN] * sat_r * r2
    npc = n_moves[pb]
    for a in range(npc):
        j = moves[pb, a]
        dx, dy, dz = pp0 - p_w[j, 0], pp1 - p_w[j, 1], pp2 - p_w[j, 2]
        Jp[0, a] = ax_w[j, 1] * dz - ax_w[j, 2] * dy
        Jp[1, a] = ax_w[j, 2] * dx - ax_w[j, 0] * dz
        Jp[2, a] = ax_w[j, 0] * dy - ax_w[j, 1] * dx
        Jp[3, a], Jp[4, a], Jp[5, a] = ax_w[j, 0], ax_w[j, 1], ax_w[j, 2]
    for r in range(6):
        v = 0.0
        for a in range(npc):
            v += Jp[r, a] * qd[moves[pb, a]]
        att[r] -= cfg[C_TDAMP] * v
    for a in range(npc):
        ja = moves[pb, a]
        s = 0.0
        for r in range(6):
            s += Jp[r, a] * task_w[r] * att[r]
        f[ja] += s
        for b in range(a + 1):  # the lower triangle (moves ascending), as `_add_leaf`
            s = 0.0
            for r in range(6):
                s += Jp[r, a] * task_w[r] * Jp[r, b]
            M[ja, moves[pb, b]] += s


@njit(cache=True, inline="always")
def _world_leaves(  # type: ignore[no-untyped-def]
    qd, moves, n_moves, sphere_radius,
    box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
    body_radius, body_sph_start, body_sph, cfg, x, ax_w, a_x_p, M, f, row, cols, box_ok, cb, dws, clr,
):  # fmt: skip
    """One leaf per robot sphere within range of the world, body by body (a body whose bound
    is beyond ``reach`` of everything is skipped whole); returns the world clearance and fills
    dws [S] with each sphere's (margin included): exact below ``reach`` minus the margin, a
    lower bound (at most ``reach``) elsewhere (the final path check reads them)."""
    reach, margin = cfg[C_REACH], cfg[C_MARGIN]
    leaf_range = max(cfg[C_BRANGE], cfg[C_PUSH])
    inv_push = 1.0 / cfg[C_PUSH]
    clearance = 1e3
    nobj = obj_c.shape[0]
    for b in range(body_radius.shape[0]):
        if body_radius[b] < 0:
            continue
        any_near, obj_near = body_near_world(
            cb[b, 0], cb[b, 1], cb[b, 2], body_radius[b], box_c, box_R, box_h, obj_bc, obj_br, nobj,
            reach + margin, box_ok, grid_f, grid_i,
        )  # fmt: skip
        if not (any_near or obj_near):  # every sphere of the body is farther than reach from everything
            for k in range(body_sph_start[b], body_sph_start[b + 1]):
                dws[body_sph[k]] = reach
            continue
        nc = n_moves[b]
        for k in range(body_sph_start[b], body_sph_start[b + 1]):
            s = body_sph[k]
            x0, x1, x2 = x[s, 0], x[s, 1], x[s, 2]
            d, n0, n1, n2 = sphere_world(
                x0, x1, x2, sphere_radius[s], obj_checked[s], box_c, box_R, box_h, box_ok,
                obj_c, obj_r, obj_bc, obj_br, obj_near, reach, obj_equal, grid_f, grid_i,
            )  # fmt: skip
            d -= margin
            clearance = min(clearance, d)
            dws[s] = min(d, reach)  # a box or the object beyond reach + margin was not looked at
            xw = d - cfg[C_OMARGIN]
            if xw < leaf_range:
                for a in range(nc):
                    cols[a] = moves[b, a]
                    row[cols[a]] = 0.0
                _point_row(row, cols, nc, ax_w, a_x_p, x0, x1, x2, n0, n1, n2, 1.0)
                _add_leaf(M, f, row, cols, nc, qd, xw, inv_push, cfg, clr)
    return clearance


@njit(cache=True, inline="always")
def _self_leaves(  # type: ignore[no-untyped-def]
    qd, moves, n_moves, sphere_body, sphere_radius, body_radius,
    arm, arm_seg_start, seg_body, seg_start, seg_sph, seg_off, arm_run_start, run_partner_start, run_partner,
    cfg, x, ax_w, a_x_p, M, f, row, cols, cb, clr,
):  # fmt: skip
    """One leaf per arm sphere and its nearest allowed partner; returns the self clearance. A
    run of arm spheres whose body is beyond the cut from all its partners by the bodies' bounds
    (`arm_run_near`) is skipped whole: none of its spheres would find a partner or add a leaf."""
    J = qd.shape[0]
    self_range = max(cfg[C_BRANGE], cfg[C_SPUSH])
    cut = self_range + cfg[C_SMARGIN]
    inv_spush = 1.0 / cfg[C_SPUSH]
    clearance = 1e3
    for r in range(arm_run_start.shape[0] - 1):
        if not arm_run_near(
            r, cb, body_radius, sphere_body[arm[arm_run_start[r]]], run_partner_start, run_partner, cut
        ):
            continue
        for i in range(arm_run_start[r], arm_run_start[r + 1]):
            sa = arm[i]
            best, partner = nearest_partner(
                i, x, cb, body_radius, sphere_radius, arm, arm_seg_start, seg_body, seg_start, seg_sph,
                seg_off, cut,
            )  # fmt: skip
            dself = min(best, 1e3)
            clearance = min(clearance, dself)
            xs = dself - cfg[C_SMARGIN]
            if partner < 0 or xs >= self_range:
                continue
            sb = partner
            xa0, xa1, xa2 = x[sa, 0], x[sa, 1], x[sa, 2]
            ex, ey, ez = xa0 - x[sb, 0], xa1 - x[sb, 1], xa2 - x[sb, 2]
            nn = max(np.sqrt(ex * ex + ey * ey + ez * ez), 1e-9)
            n0, n1, n2 = ex / nn, ey / nn, ez / nn
            for j in range(J):
                row[j] = 0.0
            ba, bb = sphere_body[sa], sphere_body[sb]
            nc = n_moves[ba]
            for a in range(nc):
                cols[a] = moves[ba, a]
            _point_row(row, cols, nc, ax_w, a_x_p, xa0, xa1, xa2, n0, n1, n2, 1.0)
            for a in range(n_moves[bb]):
                cols[a] = moves[bb, a]
            _point_row(row, cols, n_moves[bb], ax_w, a_x_p, x[sb, 0], x[sb, 1], x[sb, 2], n0, n1, n2, -1.0)
            nc = 0
            for j in range(J):
                if row[j] != 0.0:
                    cols[nc] = j
                    nc += 1
            _add_leaf(M, f, row, cols, nc, qd, xs, inv_spush, cfg, clr)
    return clearance


@njit(cache=True, inline="always")
def _joint_leaves_and_solve(q, qd, theta_p, q_rest, lo, hi, vmax, reg, n_arm, cfg, M, f, L, qdd):  # type: ignore[no-untyped-def]
    """Joint limits, the hand spring, the arm posture, the solve and the speed damping: qdd."""
    J = q.shape[0]
    inv_m = 1.0 / cfg[C_LMARGIN]
    c2 = 2.0 * np.sqrt(cfg[C_POSTGAIN])
    for j in range(J):
        x_lo = max(q[j] - lo[j], 1e-3)
        x_hi = max(hi[j] - q[j], 1e-3)
        b_lo = max(1.0 / x_lo - inv_m, 0.0)
        b_hi = max(1.0 / x_hi - inv_m, 0.0)
        th = np.tanh(qd[j] / 0.05)
        g_lo = cfg[C_LMET] * b_lo * (1.5 - 0.5 * th)
        g_hi = cfg[C_LMET] * b_hi * (1.5 + 0.5 * th)
        a_lo = cfg[C_LGAIN] * b_lo + min(qd[j], 0.0) ** 2 / x_lo
        a_hi = cfg[C_LGAIN] * b_hi + max(qd[j], 0.0) ** 2 / x_hi
        f[j] += g_lo * a_lo - g_hi * a_hi
        if j < n_arm:
            a_j = cfg[C_POSTGAIN] * (q_rest[j] - q[j]) - c2 * qd[j]
        else:
            a_j = cfg[C_HGAIN] * (theta_p[j - n_arm] - q[j]) - cfg[C_HDAMP] * qd[j]
        f[j] += reg[j] * a_j
        M[j, j] += g_lo + g_hi + reg[j]
    _cholesky_solve(M, f, L, qdd)
    excess = 0.0
    for j in range(J):
        excess = max(excess, abs(qd[j]) / vmax[j])
    beta = cfg[C_DAMP] + cfg[C_SPEEDDAMP] * max(excess - cfg[C_SPEEDFRAC], 0.0)
    for j in range(n_arm):
        qdd[j] -= beta * qd[j]


@njit(cache=True)
def _accel(  # type: ignore[no-untyped-def]
    q, qd, tp, tR, theta_p, q_rest,
    parent, R_local, p_local, joint_col, q0, axis, anchor, moves, n_moves, palm_body, palm_R, palm_p,
    sphere_body, sphere_local, sphere_radius,
    box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
    body_center, body_radius, body_sph_start, body_sph,
    arm, arm_seg_start, seg_body, seg_start, seg_sph, seg_off, arm_run_start, run_partner_start, run_partner,
    lo, hi, vmax, reg, task_w, n_arm, cfg,
    R, p, x, ax_w, p_w, a_x_p, M, f, row, cols, L, qdd, palm_out, box_ok, cb, Rerr, att, Jp, dws, clr,
):  # fmt: skip
    """qdd [J] at (q, qd); returns the clearance (world and arm-self minimum, margins in) and
    fills palm_out [4, 4] with the palm pose, x [S, 3] with the sphere centres, dws [S]
    with the spheres' world clearances (`_world_leaves`) and clr [4] with the world and the
    arm-self clearance and the leaves' tests of a free step (`_add_leaf`). The array
    arguments after cfg are scratch (allocated once per copy by the caller: an allocation per
    step is a reference count that both threads of the parallel rollout update)."""
    J = q.shape[0]
    body_frames(q, parent, R_local, p_local, joint_col, q0, axis, anchor, R, p)
    sphere_centers(R, p, sphere_body, sphere_local, x)
    joint_frames(R, p, joint_col, axis, anchor, J, ax_w, p_w)
    for j in range(J):
        a_x_p[j, 0] = ax_w[j, 1] * p_w[j, 2] - ax_w[j, 2] * p_w[j, 1]
        a_x_p[j, 1] = ax_w[j, 2] * p_w[j, 0] - ax_w[j, 0] * p_w[j, 2]
        a_x_p[j, 2] = ax_w[j, 0] * p_w[j, 1] - ax_w[j, 1] * p_w[j, 0]
    for i in range(J):
        f[i] = 0.0
        for j in range(i + 1):  # the lower triangle: the leaves add to it alone
            M[i, j] = 0.0
    _palm_leaf(qd, tp, tR, moves, n_moves, palm_body, palm_R, palm_p, task_w, cfg, R, p, ax_w, p_w, M, f,
               palm_out, Rerr, att, Jp)  # fmt: skip
    body_centers(R, p, body_center, body_radius, cb)
    clr[2], clr[3] = 1e3, 1e3
    clearance = _world_leaves(
        qd, moves, n_moves, sphere_radius,
        box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
        body_radius, body_sph_start, body_sph, cfg, x, ax_w, a_x_p, M, f, row, cols, box_ok, cb, dws, clr,
    )  # fmt: skip
    clear_self = _self_leaves(
        qd, moves, n_moves, sphere_body, sphere_radius, body_radius,
        arm, arm_seg_start, seg_body, seg_start, seg_sph, seg_off, arm_run_start, run_partner_start, run_partner,
        cfg, x, ax_w, a_x_p, M, f, row, cols, cb, clr,
    )  # fmt: skip
    _joint_leaves_and_solve(q, qd, theta_p, q_rest, lo, hi, vmax, reg, n_arm, cfg, M, f, L, qdd)
    clr[0], clr[1] = clearance, clear_self
    return min(clearance, clear_self)


@njit(cache=True, inline="always")
def _check_rest(  # type: ignore[no-untyped-def]
    step, min_steps, window, q, qdd, vmax_seen, hand_v, tp_k, tR_k, th_k, n_arm, cfg, palm, prev, Rd, Rerr,
):  # fmt: skip
    """At a rest check: whether the copy has come to rest (still, parked, or arrived at its
    target; `FabricsConfig`); moves the palm pose ``palm`` into ``prev``."""
    J = q.shape[0]
    moved2 = 0.0
    for i in range(3):
        moved2 += (palm[i, 3] - prev[i, 3]) ** 2
    for i in range(3):
        for j in range(3):
            Rd[i, j] = palm[i, 0] * prev[j, 0] + palm[i, 1] * prev[j, 1] + palm[i, 2] * prev[j, 2]
    for i in range(4):
        for j in range(4):
            prev[i, j] = palm[i, j]
    if step < min_steps:
        return False
    amax = 0.0
    for j in range(J):
        amax = max(amax, abs(qdd[j]))
    still = vmax_seen < cfg[C_RESTV] and amax < cfg[C_RESTA]
    t0, t1, t2 = _rotvec(Rd)
    parked = np.sqrt(moved2) < cfg[C_RESTPALM] * window
    parked = parked and np.sqrt(t0 * t0 + t1 * t1 + t2 * t2) < cfg[C_RESTTURN] * window
    parked = parked and hand_v < cfg[C_RESTHAND]
    if not (still or parked):  # arrived (FabricsConfig.arrive_position)
        e0, e1, e2 = tp_k[0] - palm[0, 3], tp_k[1] - palm[1, 3], tp_k[2] - palm[2, 3]
        for i in range(3):
            for j in range(3):
                Rerr[i, j] = tR_k[i, 0] * palm[j, 0] + tR_k[i, 1] * palm[j, 1] + tR_k[i, 2] * palm[j, 2]
        a0, a1, a2 = _rotvec(Rerr)
        e_hand = 0.0
        for j in range(n_arm, J):
            e_hand = max(e_hand, abs(q[j] - th_k[j - n_arm]))
        parked = (
            np.sqrt(e0 * e0 + e1 * e1 + e2 * e2) < cfg[C_ARRP]
            and np.sqrt(a0 * a0 + a1 * a1 + a2 * a2) < cfg[C_ARRR]
            and np.sqrt(moved2) < cfg[C_ARRV] * window
            and e_hand < cfg[C_ARRH]
        )
    return still or parked


# ---------------------------------------------------------------------- the rollout
@njit(cache=True, parallel=True)
def rollout(  # type: ignore[no-untyped-def]
    q_start, tps, tRs, theta_ps, vps, vRs, n_via,
    parent, R_local, p_local, joint_col, q0, axis, anchor, moves, n_moves, palm_body, palm_R, palm_p,
    sphere_body, sphere_local, sphere_radius,
    box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
    body_center, body_radius, body_sph_start, body_sph,
    arm, arm_seg_start, seg_body, seg_start, seg_sph, seg_off, arm_run_start, run_partner_start, run_partner,
    lo, hi, vmax, reg, task_w, n_arm, cfg, n_steps, min_steps, check_every,
    states, end_step, touched, clear_w, evals,
):  # fmt: skip
    """Integrate every copy k (targets tps [K, 3], tRs [K, 3, 3], theta_ps [K, H]) from
    q_start [J] until it rests or n_steps pass; a copy is pulled to its n_via [K] via poses
    (vps [K, V, 3], vRs [K, V, 3, 3]) in turn, each until its palm is within the config's
    switch distance and angle of it or it comes to rest short of it, then to its target.
    Fills states [K, n_steps + 1, J] and clear_w [K, n_steps + 1, S] (float32, each state's
    per-sphere world clearances, `_world_leaves`) up to each copy's end_step [K] (the rest is
    left to the caller), touched [K] (came within 1 mm) and evals [K] (how many times its
    policy was evaluated: fewer than its steps where it took free steps,
    `FabricsConfig.free_step_factor`)."""
    K, J = tps.shape[0], q_start.shape[0]
    nb, S, nbox = parent.shape[0], sphere_body.shape[0], box_c.shape[0]
    dt = cfg[C_DT]
    free_k = int(cfg[C_FREEK])
    reach, free_palm2, free_clr = cfg[C_REACH], cfg[C_FREEPALM] ** 2, cfg[C_FREECLR]
    for k in prange(K):
        R = np.empty((nb, 3, 3))
        p = np.empty((nb, 3))
        x = np.empty((S, 3))
        x_mid = np.empty((S, 3))
        ax_w = np.zeros((J, 3))
        p_w = np.zeros((J, 3))
        a_x_p = np.empty((J, 3))
        M = np.empty((J, J))
        f = np.empty(J)
        row = np.zeros(J)
        cols = np.empty(J, dtype=np.int64)
        L = np.zeros((J, J))
        qdd = np.empty(J)
        palm = np.zeros((4, 4))
        prev = np.zeros((4, 4))
        box_ok = np.zeros(max(nbox, 1), dtype=np.bool_)
        cb = np.zeros((nb, 3))
        q = q_start.copy()
        qd = np.zeros(J)
        qd_new = np.empty(J)
        q_mid = np.empty(J)
        Rerr = np.empty((3, 3))
        att = np.empty(6)
        Jp = np.empty((6, J))
        Rd = np.empty((3, 3))
        dws = np.empty(S)
        clr = np.empty(4)
        vi = 0
        on_via = n_via[k] > 0
        tp_k, tR_k = (vps[k, 0], vRs[k, 0]) if on_via else (tps[k], tRs[k])  # views, made once per phase
        th_k = theta_ps[k]
        for j in range(J):
            states[k, 0, j] = q[j]
        # the palm at the start
        body_frames(q, parent, R_local, p_local, joint_col, q0, axis, anchor, R, p)
        palm_frame(R, p, palm_body, palm_R, palm_p, prev)
        hit = False
        end = n_steps
        step, n_eval, last_check, next_check = 0, 0, 0, check_every
        while step < n_steps:
            clearance = _accel(
                q, qd, tp_k, tR_k, th_k, q_start,
                parent, R_local, p_local, joint_col, q0, axis, anchor, moves, n_moves, palm_body, palm_R, palm_p,
                sphere_body, sphere_local, sphere_radius,
                box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
                body_center, body_radius, body_sph_start, body_sph,
                arm, arm_seg_start, seg_body, seg_start, seg_sph, seg_off, arm_run_start, run_partner_start, run_partner,
                lo, hi, vmax, reg, task_w, n_arm, cfg,
                R, p, x, ax_w, p_w, a_x_p, M, f, row, cols, L, qdd, palm, box_ok, cb, Rerr, att, Jp, dws, clr,
            )  # fmt: skip
            n_eval += 1
            if on_via:  # near enough its via: on to the next pose (this step's pull was the via's)
                e0, e1, e2 = tp_k[0] - palm[0, 3], tp_k[1] - palm[1, 3], tp_k[2] - palm[2, 3]
                if e0 * e0 + e1 * e1 + e2 * e2 < cfg[C_VIAP] ** 2:
                    for i in range(3):
                        for j in range(3):
                            Rerr[i, j] = (
                                tR_k[i, 0] * palm[j, 0] + tR_k[i, 1] * palm[j, 1] + tR_k[i, 2] * palm[j, 2]
                            )
                    a0, a1, a2 = _rotvec(Rerr)
                    if a0 * a0 + a1 * a1 + a2 * a2 < cfg[C_VIAR] ** 2:
                        vi += 1
                        on_via = vi < n_via[k]
                        tp_k, tR_k = (vps[k, vi], vRs[k, vi]) if on_via else (tps[k], tRs[k])
            for i in range(S):
                clear_w[k, step, i] = dws[i]
            if clearance < 1e-3:
                hit = True
            # a free step (FabricsConfig.free_step_factor): two steps on one evaluation, where
            # no leaf but the attractors acts and the palm is still far from its target
            m = 1
            if free_k == 2 and step + 2 <= n_steps and clr[2] > 0.0 and clr[3] > free_clr:
                e0, e1, e2 = tp_k[0] - palm[0, 3], tp_k[1] - palm[1, 3], tp_k[2] - palm[2, 3]
                if e0 * e0 + e1 * e1 + e2 * e2 > free_palm2:
                    m = 2
            while True:
                h = m * dt
                over = 1.0
                for j in range(J):
                    qd_new[j] = qd[j] + qdd[j] * h
                    over = max(over, abs(qd_new[j]) / vmax[j])
                if m == 1:
                    break
                # taken only if no joint comes within its limit barrier and every sphere's
                # world clearance less its motion to the midpoint is still positive, so that
                # the midpoint's clearance row holds lower bounds that are verdicts too
                ok = True
                for j in range(J):
                    qd_new[j] /= over
                    q_mid[j] = q[j] + qd_new[j] * dt
                    q_end = q[j] + qd_new[j] * h
                    ok = ok and lo[j] + cfg[C_LMARGIN] < q_end < hi[j] - cfg[C_LMARGIN]
                if ok:
                    body_frames(q_mid, parent, R_local, p_local, joint_col, q0, axis, anchor, R, p)
                    sphere_centers(R, p, sphere_body, sphere_local, x_mid)
                    for i in range(S):
                        d0, d1, d2 = x_mid[i, 0] - x[i, 0], x_mid[i, 1] - x[i, 1], x_mid[i, 2] - x[i, 2]
                        x_mid[i, 0] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)  # sphere i's motion
                        ok = ok and dws[i] - x_mid[i, 0] > 1e-3
                if ok:
                    break
                m = 1
            vmax_seen, hand_v = 0.0, 0.0
            if m == 2:
                for j in range(J):
                    qd[j] = qd_new[j]
                    q[j] = q[j] + qd[j] * h
                    states[k, step + 1, j] = q_mid[j]
                    states[k, step + 2, j] = q[j]
                    vmax_seen = max(vmax_seen, abs(qd[j]))
                    if j >= n_arm:
                        hand_v = max(hand_v, abs(qd[j]))
                for i in range(S):  # the midpoint's lower bounds (a sphere's clearance is 1-Lipschitz)
                    clear_w[k, step + 1, i] = min(dws[i] - x_mid[i, 0], reach)
            else:
                for j in range(J):
                    qd[j] = qd_new[j] / over
                    qn = q[j] + qd[j] * dt
                    qc = min(max(qn, lo[j]), hi[j])
                    if qc != qn:
                        qd[j] = 0.0
                    q[j] = qc
                    states[k, step + 1, j] = qc
                    vmax_seen = max(vmax_seen, abs(qd[j]))
                    if j >= n_arm:
                        hand_v = max(hand_v, abs(qd[j]))
            step += m
            if step >= next_check:
                at_rest = _check_rest(
                    step, min_steps, (step - last_check) * dt, q, qdd, vmax_seen, hand_v, tp_k, tR_k, th_k,
                    n_arm, cfg, palm, prev, Rd, Rerr,
                )  # fmt: skip
                last_check = step
                next_check = step - step % check_every + check_every
                if at_rest and on_via:  # stalled short of a via: on to the next pose
                    vi += 1
                    on_via = vi < n_via[k]
                    tp_k, tR_k = (vps[k, vi], vRs[k, vi]) if on_via else (tps[k], tRs[k])
                elif at_rest:
                    end = step
                    break
        # the last state's clearances (its step was not computed; qdd, palm: scratch now)
        _accel(
            q, qd, tp_k, tR_k, th_k, q_start,
            parent, R_local, p_local, joint_col, q0, axis, anchor, moves, n_moves, palm_body, palm_R, palm_p,
            sphere_body, sphere_local, sphere_radius,
            box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
            body_center, body_radius, body_sph_start, body_sph,
            arm, arm_seg_start, seg_body, seg_start, seg_sph, seg_off, arm_run_start, run_partner_start, run_partner,
            lo, hi, vmax, reg, task_w, n_arm, cfg,
            R, p, x, ax_w, p_w, a_x_p, M, f, row, cols, L, qdd, palm, box_ok, cb, Rerr, att, Jp, dws, clr,
        )  # fmt: skip
        for i in range(S):
            clear_w[k, end, i] = dws[i]
        end_step[k] = end
        touched[k] = hit
        evals[k] = n_eval


# ---------------------------------------------------------------------- the caller
def rollout_cpu(
    core: RobotCore,
    c: FabricsConfig,
    q_start: np.ndarray,
    targets: PlanTargets,
    checker: CollisionChecker,
    vias: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, dict[str, float], np.ndarray]:
    """The compiled rollout: (states [K, steps + 1, J], touched [K], timings, the states'
    per-sphere world clearances [K, steps + 1, S] float32, margin included: exact below the
    kernel's reach minus the margin, lower bounds elsewhere). ``vias``: (Ts_world_via
    [K, V, 4, 4], n_via [K]) of `fpte.planning.via.via_poses`, or None for none."""
    t_setup = time.perf_counter()
    robot, tree = core.robot, core.packed
    K, J, A = len(targets), robot.n_joints, robot.n_arm
    lo, hi = robot.joint_limits
    pairs = SelfPairs.from_checker(checker, torch.float64, torch.device("cpu"))
    pw = PackedWorld.from_checker(checker, tree, pairs)
    cfg = config_vector(c, reach=c.distance_reach, margin=checker.margin)
    # copies going through vias travel farther: the horizon grows by the via config's extra
    horizon = c.horizon_s + (c.via.extra_horizon_s if vias is not None and c.via is not None else 0.0)
    n_steps = int(math.ceil(horizon / c.dt))
    min_steps = int(math.ceil(c.min_time_s / c.dt))
    states = np.empty((K, n_steps + 1, J))
    end = np.zeros(K, dtype=np.int64)
    touched = np.zeros(K, dtype=np.bool_)
    evals = np.zeros(K, dtype=np.int64)
    clear_w = np.empty((K, n_steps + 1, len(tree.sphere_body)), dtype=np.float32)
    f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    T = targets.Ts_world_palm
    V, n_via = (T[:, None], np.zeros(K, dtype=np.int64)) if vias is None else vias
    reg = np.where(np.arange(J) < A, c.posture_metric, 1.0)
    task_w = np.array([1.0, 1.0, 1.0] + [c.rotation_weight] * 3)
    t0 = time.perf_counter()
    rollout(  # type: ignore[call-arg]
        f64(q_start), f64(T[:, :3, 3]), f64(T[:, :3, :3]),
        f64(np.clip(targets.thetas_pre, lo[A:], hi[A:])),
        f64(V[:, :, :3, 3]), f64(V[:, :, :3, :3]), np.ascontiguousarray(n_via, dtype=np.int64),
        *tree.kernel_args,
        *pw.kernel_args,
        *pw.arm_runs,
        f64(lo), f64(hi), f64(robot.velocity_limits * c.velocity_scale), reg, task_w, A, cfg,
        n_steps, min_steps, c.check_every, states, end, touched, clear_w, evals,
    )  # fmt: skip
    t1 = time.perf_counter()
    steps = int(end.max()) if K else 0
    for k in range(K):  # a copy that came to rest holds its state
        states[k, end[k] + 1 : steps + 1] = states[k, end[k]]
        clear_w[k, end[k] + 1 : steps + 1] = clear_w[k, end[k]]
    timings = {
        "setup_s": t0 - t_setup,
        "rollout_s": t1 - t0,
        "steps": float(steps),
        "copy_steps": float(end.sum()),
        "copy_evaluations": float(evals.sum()),
    }
    return states[:, : steps + 1], touched, timings, clear_w[:, : steps + 1]

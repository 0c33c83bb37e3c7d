"""Trajopt's CPU backend: the optimization loop as one compiled kernel (numba), each goal's
seeds optimized by Adam in a loop of their own, the goals spread over the CPU's cores.

The cost of the package (`fpte.planning.trajopt`, its docstring has the terms), with its
gradient written out instead of taken by autograd: a sphere's distance moves along its surface
normal, so the collision hinge pulls the waypoints through the sphere's Jacobian rows (a
midpoint sphere through both waypoints' rows, half each); the terminal pose through the palm's
rows; the smoothness, hand and limit terms are quadratic in the waypoints. The same records,
stopping rules (per goal: a free and reached seed, or a stall) and Adam update. Distances are
exact wherever a hinge or the clearance test reads them (`collision.cpu` culls the rest by
body bounds). Float64; it agrees with the autograd loop (`trajopt.torch`) to round-off
(`tests/planning/test_fused_core.py`).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from fpte.planning.collision.checker import CollisionChecker
from fpte.planning.collision.cpu import (
    PackedWorld,
    body_centers,
    body_near_world,
    nearest_partner,
    sphere_world,
)
from fpte.planning.collision.torch import SelfPairs
from fpte.planning.planner import PlanTargets, ReachThreshold
from fpte.planning.trajopt.config import TrajOptConfig, activation_profile
from fpte.robot.core import RobotCore
from fpte.robot.numba_kinematics import (
    HAVE_NUMBA,
    body_frames,
    joint_frames,
    njit,
    palm_frame,
    sphere_centers,
)

if HAVE_NUMBA:
    from numba import prange
else:  # pragma: no cover
    prange = range  # type: ignore[misc,assignment]

(
    T_WPOS, T_WROT, T_WHAND, T_WVEL, T_WACC, T_WCOLL, T_WLIM, T_ACTW, T_ACTS, T_FINAL, T_TAPER,
    T_LMARGIN, T_LR, T_STALL, T_TOLP, T_TOLR, T_REACH, T_MARGIN, T_SUSPECT,
) = range(19)  # fmt: skip
N_TCFG = 19


def trajopt_config_vector(c: TrajOptConfig, tol_p: float, tol_r: float, reach: float, margin: float) -> np.ndarray:
    """A `TrajOptConfig`'s weights in the kernel's order."""
    v = np.zeros(N_TCFG)
    v[T_WPOS], v[T_WROT], v[T_WHAND] = c.goal_position_weight, c.goal_rotation_weight, c.hand_weight
    v[T_WVEL], v[T_WACC] = c.velocity_weight, c.acceleration_weight
    v[T_WCOLL], v[T_WLIM] = c.collision_weight, c.limit_weight
    v[T_ACTW], v[T_ACTS] = c.activation_distance, c.self_activation_distance
    v[T_FINAL], v[T_TAPER], v[T_LMARGIN] = c.final_activation_fraction, c.taper, c.limit_margin
    v[T_LR], v[T_STALL], v[T_SUSPECT] = c.lr, c.stall_tolerance, c.suspect_clearance
    v[T_TOLP], v[T_TOLR], v[T_REACH], v[T_MARGIN] = tol_p, tol_r, reach, margin
    return v


@njit(cache=True)
def _add_point_grad(grad, t, b, g0, g1, g2, moves, n_moves, AX, PW, X, s, w):  # type: ignore[no-untyped-def]
    """grad[t - 1, j] += w * g . (a_j x (x_s - p_j)) at waypoint t (t >= 1) for the joints
    that move body b."""
    x0, x1, x2 = X[t, s, 0], X[t, s, 1], X[t, s, 2]
    for a in range(n_moves[b]):
        j = moves[b, a]
        d0, d1, d2 = x0 - PW[t, j, 0], x1 - PW[t, j, 1], x2 - PW[t, j, 2]
        c0 = AX[t, j, 1] * d2 - AX[t, j, 2] * d1
        c1 = AX[t, j, 2] * d0 - AX[t, j, 0] * d2
        c2 = AX[t, j, 0] * d1 - AX[t, j, 1] * d0
        grad[t - 1, j] += w * (g0 * c0 + g1 * c1 + g2 * c2)


@njit(cache=True, inline="always")
def _path_frames(  # type: ignore[no-untyped-def]
    xk, q0, parent, R_local, p_local, joint_col, q0b, axis, anchor, palm_body, palm_R, palm_p,
    sphere_body, sphere_local, body_center, body_radius, R, p, X, CB, AX, PW, palm,
):  # fmt: skip
    """Spheres X, body centres CB, joint axes AX and anchors PW of waypoints 0..T1 (0 = q0),
    and the terminal palm pose in palm [4, 4]."""
    T1, J = xk.shape
    for t in range(T1 + 1):
        q = q0 if t == 0 else xk[t - 1]
        body_frames(q, parent, R_local, p_local, joint_col, q0b, axis, anchor, R, p)
        sphere_centers(R, p, sphere_body, sphere_local, X[t])
        body_centers(R, p, body_center, body_radius, CB[t])
        joint_frames(R, p, joint_col, axis, anchor, J, AX[t], PW[t])
    palm_frame(R, p, palm_body, palm_R, palm_p, palm)


@njit(cache=True, inline="always")
def _point_set(ps, T1, X, CB, xs, cbs):  # type: ignore[no-untyped-def]
    """Fill xs [S, 3] and cbs [nb, 3] with point set ps: waypoint ps + 1 (ps < T1) or the
    midpoint before waypoint ps - T1 + 1; returns (that waypoint t, whether a midpoint)."""
    mid = ps >= T1
    t = ps - T1 + 1 if mid else ps + 1
    S, nb = xs.shape[0], cbs.shape[0]
    if mid:
        for s in range(S):
            for i in range(3):
                xs[s, i] = 0.5 * (X[t, s, i] + X[t - 1, s, i])
        for b in range(nb):
            for i in range(3):
                cbs[b, i] = 0.5 * (CB[t, b, i] + CB[t - 1, b, i])
    else:
        for s in range(S):
            for i in range(3):
                xs[s, i] = X[t, s, i]
        for b in range(nb):
            for i in range(3):
                cbs[b, i] = CB[t, b, i]
    return t, mid


@njit(cache=True, inline="always")
def _world_hinges(  # type: ignore[no-untyped-def]
    t, mid, eta_w, coll, clear, moves, n_moves, sphere_radius,
    box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
    body_radius, body_sph_start, body_sph, cfg, xs, cbs, box_ok, AX, PW, X, grad,
):  # fmt: skip
    """The world hinges of one point set into coll and grad; returns (coll, clearance)."""
    reach, margin = cfg[T_REACH], cfg[T_MARGIN]
    wc = cfg[T_WCOLL]
    nobj = obj_c.shape[0]
    w_half = 0.5 if mid else 1.0
    for b in range(body_radius.shape[0]):
        rb = body_radius[b]
        if rb < 0:
            continue
        any_near, obj_near = body_near_world(
            cbs[b, 0], cbs[b, 1], cbs[b, 2], rb, box_c, box_R, box_h, obj_bc, obj_br, nobj, reach + margin,
            box_ok, grid_f, grid_i,
        )  # fmt: skip
        if not (any_near or obj_near):
            continue
        for k in range(body_sph_start[b], body_sph_start[b + 1]):
            s = body_sph[k]
            d, n0, n1, n2 = sphere_world(
                xs[s, 0], xs[s, 1], xs[s, 2], sphere_radius[s], obj_checked[s], box_c, box_R, box_h, box_ok,
                obj_c, obj_r, obj_bc, obj_br, obj_near, reach, obj_equal, grid_f, grid_i,
            )  # fmt: skip
            d -= margin
            clear = min(clear, d)
            h = eta_w - d
            if h > 0.0:
                coll += h * h
                f = -2.0 * wc * h
                _add_point_grad(grad, t, b, f * n0, f * n1, f * n2, moves, n_moves, AX, PW, X, s, w_half)
                if mid and t - 1 >= 1:
                    _add_point_grad(grad, t - 1, b, f * n0, f * n1, f * n2, moves, n_moves, AX, PW, X, s, 0.5)
    return coll, clear


@njit(cache=True, inline="always")
def _self_hinges(  # type: ignore[no-untyped-def]
    t, mid, eta_s, coll, clear, moves, n_moves, sphere_body, sphere_radius, body_radius,
    arm, arm_seg_start, seg_body, seg_start, seg_sph, seg_off, cfg, xs, cbs, AX, PW, X, grad,
):  # fmt: skip
    """The self hinges (each arm sphere and its nearest allowed partner) of one point set;
    returns (coll, clearance)."""
    wc = cfg[T_WCOLL]
    w_half = 0.5 if mid else 1.0
    cut = max(eta_s, cfg[T_SUSPECT]) + 1e-9
    for i in range(arm.shape[0]):
        best, sb = nearest_partner(
            i, xs, cbs, body_radius, sphere_radius, arm, arm_seg_start, seg_body, seg_start, seg_sph,
            seg_off, cut,
        )  # fmt: skip
        ds = min(best, 1e3)
        clear = min(clear, ds)
        h = eta_s - ds
        if h <= 0.0 or sb < 0:
            continue
        coll += h * h
        sa = arm[i]
        e0, e1, e2 = xs[sa, 0] - xs[sb, 0], xs[sa, 1] - xs[sb, 1], xs[sa, 2] - xs[sb, 2]
        nn = max(np.sqrt(e0 * e0 + e1 * e1 + e2 * e2), 1e-9)
        f = -2.0 * wc * h / nn
        g0, g1, g2 = f * e0, f * e1, f * e2  # on the arm sphere; minus this on its partner
        ba, bb = sphere_body[sa], sphere_body[sb]
        _add_point_grad(grad, t, ba, g0, g1, g2, moves, n_moves, AX, PW, X, sa, w_half)
        _add_point_grad(grad, t, bb, -g0, -g1, -g2, moves, n_moves, AX, PW, X, sb, w_half)
        if mid and t - 1 >= 1:
            _add_point_grad(grad, t - 1, ba, g0, g1, g2, moves, n_moves, AX, PW, X, sa, 0.5)
            _add_point_grad(grad, t - 1, bb, -g0, -g1, -g2, moves, n_moves, AX, PW, X, sb, 0.5)
    return coll, clear


@njit(cache=True, inline="always")
def _goal_terms(total, xk, goal_p, goal_R, theta_p, moves, n_moves, palm_body, n_arm, cfg, palm, AX, PW, grad):  # type: ignore[no-untyped-def]  # noqa: E501
    """The terminal palm pose and hand joints into total and grad; returns (total, position
    error, geodesic rotation error)."""
    T1, J = xk.shape
    e0, e1, e2 = palm[0, 3] - goal_p[0], palm[1, 3] - goal_p[1], palm[2, 3] - goal_p[2]
    wp, wr = cfg[T_WPOS], cfg[T_WROT]
    total += wp * (e0 * e0 + e1 * e1 + e2 * e2)
    tr = 0.0
    for i in range(3):
        for k in range(3):
            tr += goal_R[i, k] * palm[i, k]
    cos_term = 3.0 - tr
    total += wr * cos_term
    pb = palm_body
    for a in range(n_moves[pb]):
        j = moves[pb, a]
        ax0, ax1, ax2 = AX[T1, j, 0], AX[T1, j, 1], AX[T1, j, 2]
        d0, d1, d2 = palm[0, 3] - PW[T1, j, 0], palm[1, 3] - PW[T1, j, 1], palm[2, 3] - PW[T1, j, 2]
        v0, v1, v2 = ax1 * d2 - ax2 * d1, ax2 * d0 - ax0 * d2, ax0 * d1 - ax1 * d0
        gpos = 2.0 * wp * (e0 * v0 + e1 * v1 + e2 * v2)
        grot = 0.0
        for k in range(3):  # d tr / dq_j = sum_k G[:, k] . (a x R[:, k])
            r0, r1, r2 = palm[0, k], palm[1, k], palm[2, k]
            grot += (
                goal_R[0, k] * (ax1 * r2 - ax2 * r1)
                + goal_R[1, k] * (ax2 * r0 - ax0 * r2)
                + goal_R[2, k] * (ax0 * r1 - ax1 * r0)
            )
        grad[T1 - 1, j] += gpos - wr * grot
    pos_err = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    rot_err = np.arccos(min(max(1.0 - 0.5 * cos_term, -1.0), 1.0))
    wh = cfg[T_WHAND]
    for h in range(J - n_arm):
        eh = xk[T1 - 1, n_arm + h] - theta_p[h]
        total += wh * eh * eh
        grad[T1 - 1, n_arm + h] += 2.0 * wh * eh
    return total, pos_err, rot_err


@njit(cache=True, inline="always")
def _smooth_and_limit_terms(total, xk, q0, lo, hi, cfg, grad):  # type: ignore[no-untyped-def]
    """Smoothness (velocities, and accelerations with the path at rest at both ends) and the
    joint limits shrunk by the margin, into total and grad; returns total."""
    T1, J = xk.shape
    wv, wa = cfg[T_WVEL], cfg[T_WACC]
    for j in range(J):
        for t in range(1, T1 + 1):
            qt = xk[t - 1, j]
            qp = q0[j] if t == 1 else xk[t - 2, j]
            v = qt - qp
            total += wv * v * v
            grad[t - 1, j] += 2.0 * wv * v
            if t >= 2:
                grad[t - 2, j] -= 2.0 * wv * v
        # padded P[0..T1+2] = q0, q0, q1..qT1, qT1; P[m] for m in 1..T1+1 is waypoint m - 1
        for i in range(T1 + 1):
            m0, m1, m2 = i, i + 1, i + 2
            a0 = q0[j] if m0 <= 1 else xk[min(m0 - 1, T1) - 1, j]
            a1 = q0[j] if m1 <= 1 else xk[min(m1 - 1, T1) - 1, j]
            a2 = q0[j] if m2 <= 1 else xk[min(m2 - 1, T1) - 1, j]
            acc = a2 - 2.0 * a1 + a0
            total += wa * acc * acc
            g = 2.0 * wa * acc
            for m, c in ((m0, 1.0), (m1, -2.0), (m2, 1.0)):
                if m >= 2:
                    grad[min(m - 1, T1) - 1, j] += c * g
    wl, lm = cfg[T_WLIM], cfg[T_LMARGIN]
    for t in range(T1):
        for j in range(J):
            lo_e = lo[j] + lm - xk[t, j]
            hi_e = xk[t, j] - (hi[j] - lm)
            if lo_e > 0.0:
                total += wl * lo_e * lo_e
                grad[t, j] -= 2.0 * wl * lo_e
            if hi_e > 0.0:
                total += wl * hi_e * hi_e
                grad[t, j] += 2.0 * wl * hi_e
    return total


@njit(cache=True)
def _path_cost(  # type: ignore[no-untyped-def]
    xk, q0, goal_p, goal_R, theta_p, scale,
    parent, R_local, p_local, joint_col, q0b, axis, anchor, moves, n_moves, palm_body, palm_R, palm_p,
    sphere_body, sphere_local, sphere_radius,
    box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
    body_center, body_radius, body_sph_start, body_sph,
    arm, arm_seg_start, seg_body, seg_start, seg_sph, seg_off,
    lo, hi, n_arm, cfg,
    R, p, X, CB, AX, PW, xs, cbs, box_ok, grad,
):  # fmt: skip
    """Cost of one path (free waypoints xk [T1, J]); fills grad [T1, J]; returns (cost,
    clearance, terminal position error, terminal rotation error). X, CB, AX, PW hold the
    spheres, body centres, joint axes and anchors of waypoints 0..T1 (0 = q0, filled here)."""
    T1, J = xk.shape
    for t in range(T1):
        for j in range(J):
            grad[t, j] = 0.0
    palm = np.empty((4, 4))
    _path_frames(
        xk, q0, parent, R_local, p_local, joint_col, q0b, axis, anchor, palm_body, palm_R, palm_p,
        sphere_body, sphere_local, body_center, body_radius, R, p, X, CB, AX, PW, palm,
    )  # fmt: skip
    coll = 0.0
    clear = 1e30
    for ps in range(2 * T1):
        t, mid = _point_set(ps, T1, X, CB, xs, cbs)
        coll, clear = _world_hinges(
            t, mid, cfg[T_ACTW] * scale[ps], coll, clear, moves, n_moves, sphere_radius,
            box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
            body_radius, body_sph_start, body_sph, cfg, xs, cbs, box_ok, AX, PW, X, grad,
        )  # fmt: skip
        coll, clear = _self_hinges(
            t, mid, cfg[T_ACTS] * scale[ps], coll, clear, moves, n_moves, sphere_body, sphere_radius, body_radius,
            arm, arm_seg_start, seg_body, seg_start, seg_sph, seg_off, cfg, xs, cbs, AX, PW, X, grad,
        )  # fmt: skip
    total = cfg[T_WCOLL] * coll
    total, pos_err, rot_err = _goal_terms(
        total, xk, goal_p, goal_R, theta_p, moves, n_moves, palm_body, n_arm, cfg, palm, AX, PW, grad
    )
    total = _smooth_and_limit_terms(total, xk, q0, lo, hi, cfg, grad)
    return total, clear, pos_err, rot_err


@njit(cache=True, parallel=True)
def optimize(  # type: ignore[no-untyped-def]
    x_all, q0, goal_p, goal_R, theta_p, aims, scale, n_seeds, iterations, check_every, min_iterations,
    parent, R_local, p_local, joint_col, q0b, axis, anchor, moves, n_moves, palm_body, palm_R, palm_p,
    sphere_body, sphere_local, sphere_radius,
    box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
    body_center, body_radius, body_sph_start, body_sph,
    arm, arm_seg_start, seg_body, seg_start, seg_sph, seg_off,
    lo, hi, n_arm, cfg,
    best_x, best_key, best_clear, it_end, evaluated,
):  # fmt: skip
    """Optimize every goal's ``n_seeds`` paths (x_all [K * n_seeds, T1, J], updated in place);
    fills the best record per path (best_x, best_key, best_clear), each goal's last iteration
    (it_end [K]) and its path evaluations (evaluated [K])."""
    B, T1, J = x_all.shape
    K = B // n_seeds
    S, nb = sphere_body.shape[0], parent.shape[0]
    b1, b2, eps = 0.9, 0.999, 1e-8
    for k in prange(K):
        R = np.empty((nb, 3, 3))
        p = np.empty((nb, 3))
        X = np.empty((T1 + 1, S, 3))
        CB = np.zeros((T1 + 1, nb, 3))
        AX = np.zeros((T1 + 1, J, 3))
        PW = np.zeros((T1 + 1, J, 3))
        xs = np.empty((S, 3))
        cbs = np.zeros((nb, 3))
        box_ok = np.zeros(max(box_c.shape[0], 1), dtype=np.bool_)
        grads = np.zeros((n_seeds, T1, J))
        m1 = np.zeros((n_seeds, T1, J))
        m2 = np.zeros((n_seeds, T1, J))
        active = np.ones(n_seeds, dtype=np.bool_)
        best_free = np.zeros(n_seeds, dtype=np.bool_)
        best_ok = np.zeros(n_seeds, dtype=np.bool_)
        last_cost = np.full(n_seeds, np.inf)
        totals = np.zeros(n_seeds)
        clears = np.zeros(n_seeds)
        perr = np.zeros(n_seeds)
        rerr = np.zeros(n_seeds)
        keep = np.zeros(n_seeds, dtype=np.bool_)
        for s in range(n_seeds):
            best_key[k * n_seeds + s] = np.inf
            best_clear[k * n_seeds + s] = -np.inf
            for t in range(T1):
                for j in range(J):
                    best_x[k * n_seeds + s, t, j] = x_all[k * n_seeds + s, t, j]
        n_eval = 0
        it_last = 0
        for it in range(iterations + 1):
            it_last = it
            for s in range(n_seeds):
                if not active[s]:
                    continue
                r = k * n_seeds + s
                totals[s], clears[s], perr[s], rerr[s] = _path_cost(
                    x_all[r], q0, goal_p[k], goal_R[k], theta_p[k], scale,
                    parent, R_local, p_local, joint_col, q0b, axis, anchor, moves, n_moves, palm_body, palm_R, palm_p,
                    sphere_body, sphere_local, sphere_radius,
                    box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
                    body_center, body_radius, body_sph_start, body_sph,
                    arm, arm_seg_start, seg_body, seg_start, seg_sph, seg_off,
                    lo, hi, n_arm, cfg,
                    R, p, X, CB, AX, PW, xs, cbs, box_ok, grads[s],
                )  # fmt: skip
                n_eval += 1
            if it % check_every == 0 or it == iterations:
                for s in range(n_seeds):
                    if not active[s]:
                        continue
                    r = k * n_seeds + s
                    free = clears[s] > 0.0
                    key = perr[s] + 0.1 * rerr[s] + (0.0 if free else 1e3)
                    if key < best_key[r]:
                        best_key[r] = key
                        best_free[s] = free
                        best_clear[r] = clears[s]
                        for t in range(T1):
                            for j in range(J):
                                best_x[r, t, j] = x_all[r, t, j]
                    if free and perr[s] <= cfg[T_TOLP] and rerr[s] <= cfg[T_TOLR]:
                        best_ok[s] = True
                done = False
                for s in range(n_seeds):
                    done = done or best_ok[s] or (best_free[s] and not aims[k])
                any_keep = False
                for s in range(n_seeds):
                    if not active[s]:
                        keep[s] = False
                        continue
                    stalled = totals[s] > (1.0 - cfg[T_STALL]) * last_cost[s] and it >= min_iterations
                    last_cost[s] = totals[s]
                    keep[s] = not done and not stalled
                    any_keep = any_keep or keep[s]
                if it == iterations or not any_keep:
                    break
            else:
                for s in range(n_seeds):
                    keep[s] = active[s]
            step = it + 1
            c1, c2 = 1.0 - b1**step, 1.0 - b2**step
            for s in range(n_seeds):
                if not keep[s]:
                    active[s] = False
                    continue
                r = k * n_seeds + s
                for t in range(T1):
                    for j in range(J):
                        g = grads[s, t, j]
                        m1[s, t, j] = b1 * m1[s, t, j] + (1 - b1) * g
                        m2[s, t, j] = b2 * m2[s, t, j] + (1 - b2) * g * g
                        upd = (m1[s, t, j] / c1) / (np.sqrt(m2[s, t, j] / c2) + eps)
                        x_all[r, t, j] = min(max(x_all[r, t, j] - cfg[T_LR] * upd, lo[j]), hi[j])
        it_end[k] = it_last
        evaluated[k] = n_eval


# ---------------------------------------------------------------------- the caller
def optimize_cpu(
    core: RobotCore,
    c: TrajOptConfig,
    threshold: ReachThreshold,
    q_start: np.ndarray,
    targets: PlanTargets,
    paths: np.ndarray,
    ik_converged: np.ndarray,
    checker: CollisionChecker,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """The compiled loop: (best waypoints [B, T-1, J], their keys [B], clearances [B], the last
    iteration, path evaluations); B = K * seeds."""
    robot, tree = core.robot, core.packed
    K, J, A = len(targets), robot.n_joints, robot.n_arm
    S, T = c.seeds, c.n_waypoints
    lo, hi = robot.joint_limits
    pairs = SelfPairs.from_checker(checker, torch.float64, torch.device("cpu"))
    pw = PackedWorld.from_checker(checker, tree, pairs)
    cfg = trajopt_config_vector(
        c,
        threshold.position_m,
        math.radians(threshold.rotation_deg_per_axis),
        c.activation_distance + 0.02,
        checker.margin,
    )
    scale = activation_profile(c, T - 1)
    f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    x = f64(paths.reshape(K * S, T, J)[:, 1:])
    best_x = np.empty_like(x)
    best_key = np.empty(K * S)
    best_clear = np.empty(K * S)
    it_end = np.zeros(K, dtype=np.int64)
    evaluated = np.zeros(K, dtype=np.int64)
    Tw = targets.Ts_world_palm
    optimize(  # type: ignore[call-arg]
        x, f64(q_start), f64(Tw[:, :3, 3]), f64(Tw[:, :3, :3]),
        f64(np.clip(targets.thetas_pre, lo[A:], hi[A:])),
        np.ascontiguousarray(ik_converged, dtype=np.bool_), scale, S, c.iterations, c.check_every,
        c.min_iterations,
        *tree.kernel_args,
        *pw.kernel_args,
        f64(lo), f64(hi), A, cfg, best_x, best_key, best_clear, it_end, evaluated,
    )  # fmt: skip
    return best_x, best_key, best_clear, int(it_end.max()) if K else 0, int(evaluated.sum())

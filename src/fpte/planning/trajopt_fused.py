"""Trajopt's optimization loop as one compiled kernel (numba): each goal's seeds optimized by
Adam in a loop of their own, the goals spread over the CPU's cores.

The same cost as `fpte.planning.trajopt` (its module docstring has the terms) with its
gradient written out instead of taken by autograd: a sphere's distance moves along its surface
normal, so the collision hinge pulls the waypoints through the sphere's Jacobian rows (a
midpoint sphere through both waypoints' rows, half each); the terminal pose through the palm's
rows; the smoothness, hand and limit terms are quadratic in the waypoints. The same records,
stopping rules (per goal: a free and reached seed, or a stall) and Adam update. Distances are
exact wherever a hinge or the clearance test reads them (`collision_fused` culls the rest by
body bounds). `TrajOptConfig.backend` picks it (float64) or the tensor loop (CUDA, float32);
the two agree to round-off (`tests/planning/test_fused_core.py`).
"""

from __future__ import annotations

import numpy as np

from fpte.planning.collision_fused import body_centers, body_near_world, nearest_partner, sphere_world
from fpte.robot.numba_kinematics import HAVE_NUMBA, body_frames, joint_frames, njit, sphere_centers

if HAVE_NUMBA:
    from numba import prange
else:  # pragma: no cover
    prange = range  # type: ignore[misc,assignment]

(
    T_WPOS, T_WROT, T_WHAND, T_WVEL, T_WACC, T_WCOLL, T_WLIM, T_ACTW, T_ACTS, T_FINAL, T_TAPER,
    T_LMARGIN, T_LR, T_STALL, T_TOLP, T_TOLR, T_REACH, T_MARGIN, T_SUSPECT,
) = range(19)  # fmt: skip
N_TCFG = 19


def trajopt_config_vector(c: object, tol_p: float, tol_r: float, reach: float, margin: float) -> np.ndarray:
    """A `TrajOptConfig`'s weights in the kernel's order."""
    v = np.zeros(N_TCFG)
    v[T_WPOS], v[T_WROT], v[T_WHAND] = c.goal_position_weight, c.goal_rotation_weight, c.hand_weight  # type: ignore[attr-defined]
    v[T_WVEL], v[T_WACC] = c.velocity_weight, c.acceleration_weight  # type: ignore[attr-defined]
    v[T_WCOLL], v[T_WLIM] = c.collision_weight, c.limit_weight  # type: ignore[attr-defined]
    v[T_ACTW], v[T_ACTS] = c.activation_distance, c.self_activation_distance  # type: ignore[attr-defined]
    v[T_FINAL], v[T_TAPER], v[T_LMARGIN] = c.final_activation_fraction, c.taper, c.limit_margin  # type: ignore[attr-defined]
    v[T_LR], v[T_STALL], v[T_SUSPECT] = c.lr, c.stall_tolerance, c.suspect_clearance  # type: ignore[attr-defined]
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
    S, nb = sphere_body.shape[0], parent.shape[0]
    for t in range(T1):
        for j in range(J):
            grad[t, j] = 0.0
    palmR = np.empty((3, 3))
    palmp = np.empty(3)
    for t in range(T1 + 1):
        q = q0 if t == 0 else xk[t - 1]
        body_frames(q, parent, R_local, p_local, joint_col, q0b, axis, anchor, R, p)
        sphere_centers(R, p, sphere_body, sphere_local, X[t])
        body_centers(R, p, body_center, body_radius, CB[t])
        joint_frames(R, p, joint_col, axis, anchor, J, AX[t], PW[t])
        if t == T1:
            pb = palm_body
            for i in range(3):
                palmp[i] = (
                    p[pb, i] + R[pb, i, 0] * palm_p[0] + R[pb, i, 1] * palm_p[1] + R[pb, i, 2] * palm_p[2]
                )
                for jj in range(3):
                    palmR[i, jj] = (
                        R[pb, i, 0] * palm_R[0, jj]
                        + R[pb, i, 1] * palm_R[1, jj]
                        + R[pb, i, 2] * palm_R[2, jj]
                    )
    reach, margin = cfg[T_REACH], cfg[T_MARGIN]
    wc = cfg[T_WCOLL]
    coll = 0.0
    clear = 1e30
    nobj = obj_c.shape[0]
    for ps in range(2 * T1):
        mid = ps >= T1
        t = ps - T1 + 1 if mid else ps + 1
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
        eta_w = cfg[T_ACTW] * scale[ps]
        eta_s = cfg[T_ACTS] * scale[ps]
        w_half = 0.5 if mid else 1.0
        # world
        for b in range(nb):
            rb = body_radius[b]
            if rb < 0:
                continue
            any_near, obj_near = body_near_world(
                cbs[b, 0],
                cbs[b, 1],
                cbs[b, 2],
                rb,
                box_c,
                box_R,
                box_h,
                obj_bc,
                obj_br,
                nobj,
                reach + margin,
                box_ok,
            )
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
                        _add_point_grad(
                            grad, t - 1, b, f * n0, f * n1, f * n2, moves, n_moves, AX, PW, X, s, 0.5
                        )
        # self: each arm sphere and its nearest allowed partner
        cut = max(eta_s, cfg[T_SUSPECT]) + 1e-9
        for i in range(arm.shape[0]):
            best, sb = nearest_partner(
                i,
                xs,
                cbs,
                body_radius,
                sphere_radius,
                arm,
                arm_seg_start,
                seg_body,
                seg_start,
                seg_sph,
                seg_off,
                cut,
            )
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
    total = wc * coll
    # terminal palm pose
    e0, e1, e2 = palmp[0] - goal_p[0], palmp[1] - goal_p[1], palmp[2] - goal_p[2]
    wp, wr = cfg[T_WPOS], cfg[T_WROT]
    total += wp * (e0 * e0 + e1 * e1 + e2 * e2)
    tr = 0.0
    for i in range(3):
        for k in range(3):
            tr += goal_R[i, k] * palmR[i, k]
    cos_term = 3.0 - tr
    total += wr * cos_term
    pb = palm_body
    for a in range(n_moves[pb]):
        j = moves[pb, a]
        ax0, ax1, ax2 = AX[T1, j, 0], AX[T1, j, 1], AX[T1, j, 2]
        d0, d1, d2 = palmp[0] - PW[T1, j, 0], palmp[1] - PW[T1, j, 1], palmp[2] - PW[T1, j, 2]
        v0, v1, v2 = ax1 * d2 - ax2 * d1, ax2 * d0 - ax0 * d2, ax0 * d1 - ax1 * d0
        gpos = 2.0 * wp * (e0 * v0 + e1 * v1 + e2 * v2)
        grot = 0.0
        for k in range(3):  # d tr / dq_j = sum_k G[:, k] . (a x R[:, k])
            r0, r1, r2 = palmR[0, k], palmR[1, k], palmR[2, k]
            grot += (
                goal_R[0, k] * (ax1 * r2 - ax2 * r1)
                + goal_R[1, k] * (ax2 * r0 - ax0 * r2)
                + goal_R[2, k] * (ax0 * r1 - ax1 * r0)
            )
        grad[T1 - 1, j] += gpos - wr * grot
    pos_err = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    rot_err = np.arccos(min(max(1.0 - 0.5 * cos_term, -1.0), 1.0))
    # terminal hand joints
    wh = cfg[T_WHAND]
    for h in range(J - n_arm):
        eh = xk[T1 - 1, n_arm + h] - theta_p[h]
        total += wh * eh * eh
        grad[T1 - 1, n_arm + h] += 2.0 * wh * eh
    # smoothness: velocities, and accelerations with the path at rest at both ends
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
    # joint limits, shrunk by the margin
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

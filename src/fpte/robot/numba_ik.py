"""The kernels of the palm IK (`fpte.robot.ik.PoseIk`), compiled (numba): every seed in a loop
of its own.

The weighted 6-D palm error (world-frame position error and the rotation vector of
``R_goal R_palm^T``), the damped step ``dq = J^T (J J^T + lambda I)^-1 e`` scaled to
``step_limit``, the accept / reject rule on the error norm and damping schedule, the stall test
and snapshots every ``checkpoint_every`` iterations. A seed's path depends on nothing but
itself, so the numpy oracle that advances all seeds in lock step (``tests/robot/
ik_reference.py``) gives the same numbers up to float rounding (the 6 x 6 solve is a Cholesky
here, an LU there): ``tests/robot/test_numba_ik.py``.

Only the bodies on the chain from the world to the palm are evaluated (`palm_chain`).
"""

from __future__ import annotations

import numpy as np

from fpte.robot.numba_kinematics import HAVE_NUMBA, PackedTree, chain_frames, cholesky_solve, njit, rotvec

if HAVE_NUMBA:
    from numba import prange
else:  # pragma: no cover
    prange = range  # type: ignore[misc,assignment]


def palm_chain(tree: PackedTree) -> np.ndarray:
    """The bodies from the world's child down to the palm's body, parents first [n] int64."""
    chain = []
    b = int(tree.palm_body)
    while b > 0:
        chain.append(b)
        b = int(tree.parent[b])
    return np.array(chain[::-1], dtype=np.int64)


@njit(cache=True)
def _palm_error(  # type: ignore[no-untyped-def]
    q, goal, Rg, pg, chain, parent, R_local, p_local, joint_col, q0, axis, anchor, palm_body,
    palm_R, palm_p, w, vars_, want_jac, R, p, e, jac,
):  # fmt: skip
    """Palm errors of q [J] toward goal ``goal``: fills e [6] (weighted) and, if ``want_jac``,
    jac [6, V] (weighted rows); returns (position error, rotation error)."""
    chain_frames(q, chain, parent, R_local, p_local, joint_col, q0, axis, anchor, R, p)
    b = palm_body
    x = np.empty(3)
    Rp = np.empty((3, 3))
    for i in range(3):
        x[i] = p[b, i] + R[b, i, 0] * palm_p[0] + R[b, i, 1] * palm_p[1] + R[b, i, 2] * palm_p[2]
        for j in range(3):
            Rp[i, j] = R[b, i, 0] * palm_R[0, j] + R[b, i, 1] * palm_R[1, j] + R[b, i, 2] * palm_R[2, j]
    M = np.empty((3, 3))  # R_goal R_palm^T
    for i in range(3):
        for j in range(3):
            M[i, j] = Rg[goal, i, 0] * Rp[j, 0] + Rg[goal, i, 1] * Rp[j, 1] + Rg[goal, i, 2] * Rp[j, 2]
    r0, r1, r2 = rotvec(M)
    d0, d1, d2 = pg[goal, 0] - x[0], pg[goal, 1] - x[1], pg[goal, 2] - x[2]
    e[0], e[1], e[2] = d0 * w[0], d1 * w[1], d2 * w[2]
    e[3], e[4], e[5] = r0 * w[3], r1 * w[4], r2 * w[5]
    if want_jac:
        for v in range(vars_.shape[0]):
            c = vars_[v]
            for i in range(6):
                jac[i, v] = 0.0
            # the body of hinge c: the chain body whose joint column is c (none: no column)
            for n in range(chain.shape[0]):
                hb = chain[n]
                if joint_col[hb] != c:
                    continue
                a0 = R[hb, 0, 0] * axis[hb, 0] + R[hb, 0, 1] * axis[hb, 1] + R[hb, 0, 2] * axis[hb, 2]
                a1 = R[hb, 1, 0] * axis[hb, 0] + R[hb, 1, 1] * axis[hb, 1] + R[hb, 1, 2] * axis[hb, 2]
                a2 = R[hb, 2, 0] * axis[hb, 0] + R[hb, 2, 1] * axis[hb, 1] + R[hb, 2, 2] * axis[hb, 2]
                c0 = (
                    p[hb, 0]
                    + R[hb, 0, 0] * anchor[hb, 0]
                    + R[hb, 0, 1] * anchor[hb, 1]
                    + R[hb, 0, 2] * anchor[hb, 2]
                )
                c1 = (
                    p[hb, 1]
                    + R[hb, 1, 0] * anchor[hb, 0]
                    + R[hb, 1, 1] * anchor[hb, 1]
                    + R[hb, 1, 2] * anchor[hb, 2]
                )
                c2 = (
                    p[hb, 2]
                    + R[hb, 2, 0] * anchor[hb, 0]
                    + R[hb, 2, 1] * anchor[hb, 1]
                    + R[hb, 2, 2] * anchor[hb, 2]
                )
                u0, u1, u2 = x[0] - c0, x[1] - c1, x[2] - c2
                jac[0, v] = (a1 * u2 - a2 * u1) * w[0]
                jac[1, v] = (a2 * u0 - a0 * u2) * w[1]
                jac[2, v] = (a0 * u1 - a1 * u0) * w[2]
                jac[3, v] = a0 * w[3]
                jac[4, v] = a1 * w[4]
                jac[5, v] = a2 * w[5]
                break
    return np.sqrt(d0 * d0 + d1 * d1 + d2 * d2), np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)


@njit(cache=True, parallel=True)
def palm_errors(  # type: ignore[no-untyped-def]
    qs, goals, Rg, pg, chain, parent, R_local, p_local, joint_col, q0, axis, anchor, palm_body,
    palm_R, palm_p, w, pe, re, e,
):  # fmt: skip
    """`PoseIk.errors` without the Jacobian: pe, re [N] and the weighted errors e [N, 6]."""
    nb = parent.shape[0]
    dummy_vars = np.zeros(0, dtype=np.int64)
    for k in prange(qs.shape[0]):
        R = np.empty((nb, 3, 3))
        p = np.empty((nb, 3))
        jac = np.empty((6, 0))
        pe[k], re[k] = _palm_error(qs[k], goals[k], Rg, pg, chain, parent, R_local, p_local, joint_col,
                                   q0, axis, anchor, palm_body, palm_R, palm_p, w, dummy_vars, False,
                                   R, p, e[k], jac)  # fmt: skip


@njit(cache=True, parallel=True)
def lm_descend(  # type: ignore[no-untyped-def]
    q_in, goals, Rg, pg, chain, parent, R_local, p_local, joint_col, q0, axis, anchor,
    palm_body, palm_R, palm_p, w, vars_, lo_v, hi_v, iterations, damping, step_limit,
    stop_pos, stop_rot, checkpoint_every, lam_min, lam_stuck, stall, q_out, snap_q, snap_on,
):  # fmt: skip
    """Each seed q_in[k] [J] toward goal goals[k]: its final q_out[k] and, for every checkpoint
    c at which it was still descending, snap_q[k, c] with snap_on[k, c] True."""
    N, J = q_in.shape
    V = vars_.shape[0]
    nb = parent.shape[0]
    n_ck = snap_on.shape[1]
    for k in prange(N):
        R = np.empty((nb, 3, 3))
        p = np.empty((nb, 3))
        e = np.empty(6)
        e_t = np.empty(6)
        jac = np.empty((6, V))
        jac_t = np.empty((6, V))
        A = np.empty((6, 6))
        L6 = np.empty((6, 6))
        y = np.empty(6)
        dq = np.empty(V)
        q = q_in[k].copy()
        q_try = q.copy()
        g = goals[k]
        for c in range(n_ck):
            snap_on[k, c] = False
        pe, re = _palm_error(q, g, Rg, pg, chain, parent, R_local, p_local, joint_col, q0, axis, anchor,
                             palm_body, palm_R, palm_p, w, vars_, True, R, p, e, jac)  # fmt: skip
        err = np.sqrt(np.sum(e * e))
        lam = damping
        active = not (pe <= stop_pos and re <= stop_rot)
        err_mark = err
        for it in range(iterations):
            if not active:
                break
            for i in range(6):
                for j in range(i + 1):
                    s = 0.0
                    for v in range(V):
                        s += jac[i, v] * jac[j, v]
                    A[i, j] = s
                    A[j, i] = s
                A[i, i] += lam
            cholesky_solve(A, e, L6, y)
            big = 0.0
            for v in range(V):
                s = 0.0
                for i in range(6):
                    s += jac[i, v] * y[i]
                dq[v] = s
                big = max(big, abs(s))
            scale = min(1.0, step_limit / max(big, 1e-12))
            for j in range(J):
                q_try[j] = q[j]
            for v in range(V):
                c = vars_[v]
                q_try[c] = min(max(q[c] + dq[v] * scale, lo_v[v]), hi_v[v])
            pe_t, re_t = _palm_error(q_try, g, Rg, pg, chain, parent, R_local, p_local, joint_col, q0,
                                     axis, anchor, palm_body, palm_R, palm_p, w, vars_, True, R, p,
                                     e_t, jac_t)  # fmt: skip
            err_t = np.sqrt(np.sum(e_t * e_t))
            if err_t < err:
                for j in range(J):
                    q[j] = q_try[j]
                for i in range(6):
                    e[i] = e_t[i]
                    for v in range(V):
                        jac[i, v] = jac_t[i, v]
                err = err_t
                lam = max(lam / 3.0, lam_min)
                if pe_t <= stop_pos and re_t <= stop_rot:
                    active = False
            else:
                lam *= 4.0
                if lam > lam_stuck:
                    active = False
            if (it + 1) % checkpoint_every == 0:
                if not err < stall * err_mark:
                    active = False
                err_mark = err
                ck = (it + 1) // checkpoint_every - 1
                if active and ck < n_ck:
                    snap_on[k, ck] = True
                    for j in range(J):
                        snap_q[k, ck, j] = q[j]
        for j in range(J):
            q_out[k, j] = q[j]


class CompiledPalmIk:
    """The kernels' fixed arguments for one robot: its packed tree and palm chain."""

    def __init__(self, tree: PackedTree) -> None:
        self.tree = tree
        self.chain = palm_chain(tree)
        t = tree
        self.args = (
            self.chain, t.parent, t.R_local, t.p_local, t.joint_col, t.q0, t.axis, t.anchor,
            int(t.palm_body), np.ascontiguousarray(t.palm_R), np.ascontiguousarray(t.palm_p),
        )  # fmt: skip

    def palm_vars(self) -> np.ndarray:
        """The joint columns that move the palm (ascending)."""
        cols = [int(self.tree.joint_col[b]) for b in self.chain if self.tree.joint_col[b] >= 0]
        return np.array(sorted(cols), dtype=np.int64)

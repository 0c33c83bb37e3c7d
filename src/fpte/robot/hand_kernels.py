"""Compiled kernels of the hand (numba): the fingertip IK and the hand's self clearance, which
the grasp heuristic runs for thousands of candidates at once.

- `HandKernels.ik` is damped least squares per finger, position only, in the palm frame: each
  fingertip on its own joints (its 3 x H step over those joints only), an optional pull toward
  a rest posture in the Jacobian's null space for the first three quarters of the iterations,
  a step limit and the joint limits. The bodies no hand joint moves (the arm held at zero, the
  palm, the fingers' fixed bases) are placed once, a finger out of contact is not moved at all.
  It also returns the hand's collision spheres at the solution (palm frame); they agree with
  `HandKinematics.forward` to round-off (the numpy iteration it replaces is the test oracle in
  ``tests/grasp/stages_reference.py``).
- `HandKernels.self_clearance` is the planners' `SelfPairTable.min_below` one configuration at a
  time: the body-pair bounds, and the exact sphere-pair distances of the body pairs whose bound
  is below the margin. Exact where the clearance is below ``tau``, a lower bound at or above it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numba import njit, prange

from fpte.errors import RobotModelError
from fpte.robot.chain import KinematicTree
from fpte.robot.numba_kinematics import PackedTree, body_frame, body_frames
from fpte.robot.robot_model import RobotModel
from fpte.robot.self_pairs import SelfPairTable

__all__ = ["HandKernels", "HandView"]


class HandView(Protocol):
    """What the kernels are built from (`fpte.robot.hand.HandKinematics` is one)."""

    robot: RobotModel
    tip_joint_mask: np.ndarray  # [F, H] the hand joints that move each fingertip
    sphere_index: np.ndarray  # [S] the hand's spheres among robot.collision_spheres

    @property
    def self_pair_table(self) -> SelfPairTable: ...


_BOUND_SLACK = 1e-6  # m: the self-pair bounds' slack (as `fpte.robot.self_pairs`)


# ---------------------------------------------------------------------- fingertip IK
@njit(cache=True, inline="always")  # a call with a dozen arrays costs more than the step
def _to_palm(R, p, b, local, Rp, pp, w, out):  # type: ignore[no-untyped-def]
    """out [3] = the point ``local`` of body b in the palm frame (w [3]: its world position)."""
    for i in range(3):
        w[i] = p[b, i] + R[b, i, 0] * local[0] + R[b, i, 1] * local[1] + R[b, i, 2] * local[2]
    for i in range(3):
        out[i] = Rp[0, i] * (w[0] - pp[0]) + Rp[1, i] * (w[1] - pp[1]) + Rp[2, i] * (w[2] - pp[2])


@njit(cache=True, inline="always")  # a call with a dozen arrays costs more than the step
def _finger_jacobian(R, p, axis, anchor, j_body_f, nj, w, Rp, Jf):  # type: ignore[no-untyped-def]
    """Jf [3, :nj] = the palm-frame position Jacobian of the fingertip at world w [3] w.r.t.
    its nj joints (bodies ``j_body_f``, ascending), Rp: the palm's world rotation."""
    for k in range(nj):  # the finger's Jacobian columns, ascending joints
        bb = j_body_f[k]
        a0 = R[bb, 0, 0] * axis[bb, 0] + R[bb, 0, 1] * axis[bb, 1] + R[bb, 0, 2] * axis[bb, 2]
        a1 = R[bb, 1, 0] * axis[bb, 0] + R[bb, 1, 1] * axis[bb, 1] + R[bb, 1, 2] * axis[bb, 2]
        a2 = R[bb, 2, 0] * axis[bb, 0] + R[bb, 2, 1] * axis[bb, 1] + R[bb, 2, 2] * axis[bb, 2]
        d0 = w[0] - (
            p[bb, 0] + R[bb, 0, 0] * anchor[bb, 0] + R[bb, 0, 1] * anchor[bb, 1] + R[bb, 0, 2] * anchor[bb, 2]
        )
        d1 = w[1] - (
            p[bb, 1] + R[bb, 1, 0] * anchor[bb, 0] + R[bb, 1, 1] * anchor[bb, 1] + R[bb, 1, 2] * anchor[bb, 2]
        )
        d2 = w[2] - (
            p[bb, 2] + R[bb, 2, 0] * anchor[bb, 0] + R[bb, 2, 1] * anchor[bb, 1] + R[bb, 2, 2] * anchor[bb, 2]
        )
        v0, v1, v2 = a1 * d2 - a2 * d1, a2 * d0 - a0 * d2, a0 * d1 - a1 * d0
        for i in range(3):
            Jf[i, k] = Rp[0, i] * v0 + Rp[1, i] * v1 + Rp[2, i] * v2


@njit(cache=True, inline="always")
def _dls_gain(Jf, nj, lam2, A, W):  # type: ignore[no-untyped-def]
    """W [3, :nj] = (J J^T + lam2 I)^-1 J for J = Jf [3, :nj] (3 x 3 inverse by cofactors; A
    [3, 3] is scratch, symmetric positive definite)."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(nj):
                s += Jf[i, k] * Jf[j, k]
            A[i, j] = s + (lam2 if i == j else 0.0)
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    c02 = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    c10 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c11 = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    c12 = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    c20 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    c21 = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    c22 = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    det = A[0, 0] * c00 + A[0, 1] * c10 + A[0, 2] * c20
    for k in range(nj):
        j0, j1, j2 = Jf[0, k], Jf[1, k], Jf[2, k]
        W[0, k] = (c00 * j0 + c01 * j1 + c02 * j2) / det
        W[1, k] = (c10 * j0 + c11 * j1 + c12 * j2) / det
        W[2, k] = (c20 * j0 + c21 * j1 + c22 * j2) / det


@njit(cache=True, parallel=True)
def _ik_kernel(th_all, tg_all, act_all, rest_all, use_rest, iterations, lam2, step_limit, rest_gain, lo, hi,
               n_arm, parent, R_local, p_local, joint_col, q0, axis, anchor, palm_body, palm_R, palm_p,
               tip_body, tip_local, varies, chain, j_h, j_body, n_j, want_spheres, sph_body, sph_local,
               resid_all, sph_all):  # fmt: skip  # type: ignore[no-untyped-def]
    B, H = th_all.shape
    F = tip_body.shape[0]
    nb = parent.shape[0]
    S = sph_body.shape[0]
    n_q = n_arm + H
    # the bodies no hand joint moves, once (the arm held at zero)
    R0 = np.empty((nb, 3, 3))
    p0 = np.empty((nb, 3))
    body_frames(np.zeros(n_q), parent, R_local, p_local, joint_col, q0, axis, anchor, R0, p0)
    Rp = np.empty((3, 3))
    pp = np.empty(3)
    for i in range(3):
        pp[i] = (
            p0[palm_body, i]
            + R0[palm_body, i, 0] * palm_p[0]
            + R0[palm_body, i, 1] * palm_p[1]
            + R0[palm_body, i, 2] * palm_p[2]
        )
        for j in range(3):
            Rp[i, j] = (
                R0[palm_body, i, 0] * palm_R[0, j]
                + R0[palm_body, i, 1] * palm_R[1, j]
                + R0[palm_body, i, 2] * palm_R[2, j]
            )
    for b in prange(B):
        R = R0.copy()
        p = p0.copy()
        qfull = np.zeros(n_q)
        tips = np.empty((F, 3))
        w = np.empty(3)
        Jf = np.zeros((3, H))
        W = np.zeros((3, H))
        A = np.empty((3, 3))
        e = np.empty(3)
        dq = np.empty(H)
        r = np.empty(H)
        th = th_all[b].copy()
        need = np.zeros(nb, dtype=np.bool_)  # the moving bodies of the fingers in contact
        moving = np.zeros(H, dtype=np.bool_)
        for f in range(F):
            if act_all[b, f]:
                for k in range(nb):
                    need[k] = need[k] or chain[f, k]
                for k in range(n_j[f]):
                    moving[j_h[f, k]] = True
        n_rest = iterations - iterations // 4
        for it in range(iterations):
            for h in range(H):
                qfull[n_arm + h] = th[h]
            for k in range(nb):
                if need[k]:
                    body_frame(k, qfull, parent, R_local, p_local, joint_col, q0, axis, anchor, R, p)
            rest_on = use_rest and it < n_rest
            for h in range(H):
                dq[h] = 0.0
                r[h] = (rest_all[b, h] - th[h]) * rest_gain if (rest_on and moving[h]) else 0.0
            for f in range(F):
                if not act_all[b, f]:  # no error, no Jacobian: it would add exact zeros
                    continue
                _to_palm(R, p, tip_body[f], tip_local[f], Rp, pp, w, tips[f])
                nj = n_j[f]
                _finger_jacobian(R, p, axis, anchor, j_body[f], nj, w, Rp, Jf)
                for i in range(3):
                    e[i] = tg_all[b, f, i] - tips[f, i]
                _dls_gain(Jf, nj, lam2, A, W)
                for k in range(nj):
                    dq[j_h[f, k]] += W[0, k] * e[0] + W[1, k] * e[1] + W[2, k] * e[2]
                if rest_on:
                    for i in range(3):
                        v = 0.0
                        for k in range(nj):
                            v += W[i, k] * r[j_h[f, k]]
                        for k in range(nj):
                            dq[j_h[f, k]] -= Jf[i, k] * v
            for h in range(H):
                step = dq[h] + r[h]
                step = min(max(step, -step_limit), step_limit)
                th[h] = min(max(th[h] + step, lo[h]), hi[h])
        for h in range(H):
            qfull[n_arm + h] = th[h]
        for k in range(nb):
            if varies[k] and (want_spheres or need[k]):
                body_frame(k, qfull, parent, R_local, p_local, joint_col, q0, axis, anchor, R, p)
        for f in range(F):
            if act_all[b, f]:
                _to_palm(R, p, tip_body[f], tip_local[f], Rp, pp, w, tips[f])
                resid_all[b, f] = np.sqrt(
                    (tg_all[b, f, 0] - tips[f, 0]) ** 2
                    + (tg_all[b, f, 1] - tips[f, 1]) ** 2
                    + (tg_all[b, f, 2] - tips[f, 2]) ** 2
                )
            else:
                resid_all[b, f] = 0.0
        if want_spheres:
            for s_ in range(S):
                _to_palm(R, p, sph_body[s_], sph_local[s_], Rp, pp, w, sph_all[b, s_])
        for h in range(H):
            th_all[b, h] = th[h]


# ---------------------------------------------------------------------- self clearance
@njit(cache=True, parallel=True)
def _self_kernel(x, ai, aj, reach, start, pi, pj, rsum, tau, out):  # type: ignore[no-untyped-def]
    M = x.shape[0]
    BP = ai.shape[0]
    for m in prange(M):
        best = np.inf
        for k in range(BP):
            d0 = x[m, ai[k], 0] - x[m, aj[k], 0]
            d1 = x[m, ai[k], 1] - x[m, aj[k], 1]
            d2 = x[m, ai[k], 2] - x[m, aj[k], 2]
            lb = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - reach[k]
            if lb >= tau + _BOUND_SLACK:
                best = min(best, lb)
                continue
            for q in range(start[k], start[k + 1]):
                e0 = x[m, pi[q], 0] - x[m, pj[q], 0]
                e1 = x[m, pi[q], 1] - x[m, pj[q], 1]
                e2 = x[m, pi[q], 2] - x[m, pj[q], 2]
                best = min(best, np.sqrt(max(e0 * e0 + e1 * e1 + e2 * e2, 1e-18)) - rsum[q])
        out[m] = best


@dataclass(frozen=True, eq=False)
class HandKernels:
    """What the kernels of this module need of a hand: its packed kinematic tree, its fingertip
    sites (body, offset), which bodies the hand joints move, each fingertip's chain and joints,
    the hand's collision spheres, and its self pairs sorted by body pair."""

    tree: PackedTree
    n_arm: int
    tip_body: np.ndarray  # [F]
    tip_local: np.ndarray  # [F, 3]
    varies: np.ndarray  # [nb] bool: some hand joint moves the body
    finger_chain: np.ndarray  # [F, nb] bool: the moving bodies carrying fingertip f
    j_h: np.ndarray  # [F, H] each fingertip's joints, ascending (padded with 0)
    j_body: np.ndarray  # [F, H] the bodies of those joints
    n_j: np.ndarray  # [F]
    sph_body: np.ndarray  # [S] the hand's spheres (`HandKinematics.forward`'s order)
    sph_local: np.ndarray  # [S, 3]
    anchor_i: np.ndarray  # [BP] body pairs' anchor spheres
    anchor_j: np.ndarray  # [BP]
    reach: np.ndarray  # [BP]
    pair_start: np.ndarray  # [BP + 1] each body pair's sphere pairs in pair_i / pair_j
    pair_i: np.ndarray  # [P]
    pair_j: np.ndarray  # [P]
    radius_sum: np.ndarray  # [P]

    @classmethod
    def from_hand(cls, hand: HandView) -> HandKernels:
        robot = hand.robot
        kt = KinematicTree(robot)
        t = PackedTree.from_tree(kt)
        sites = [kt.site(s) for s in robot.fingertip_sites]
        tip_body = np.array([b for b, _, _ in sites], dtype=np.int64)
        tip_local = np.array([pos for _, pos, _ in sites], dtype=np.float64)
        tip_mask = np.asarray(hand.tip_joint_mask, dtype=np.bool_)
        nb, n_arm = len(t.parent), int(robot.n_arm)
        varies = np.zeros(nb, bool)
        for b in range(1, nb):
            varies[b] = t.joint_col[b] >= n_arm or varies[t.parent[b]]
        if varies[t.palm_body]:
            raise RobotModelError(
                "HandKernels: a hand joint moves the palm; the fingertip IK needs a fixed palm"
            )
        chain, j_h, j_body, n_j = _finger_chains(t, tip_body, tip_mask, varies, n_arm)
        table = hand.self_pair_table
        bp = table.pair_body_pair.numpy()
        order = np.argsort(bp, kind="stable")
        n_bp = table.n_body_pairs
        start = np.zeros(n_bp + 1, np.int64)
        start[1:] = np.cumsum(np.bincount(bp, minlength=n_bp))
        i64 = lambda a: np.ascontiguousarray(a, dtype=np.int64)  # noqa: E731
        f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
        return cls(
            tree=t,
            n_arm=n_arm,
            tip_body=tip_body,
            tip_local=tip_local,
            varies=varies,
            finger_chain=chain,
            j_h=j_h,
            j_body=j_body,
            n_j=n_j,
            sph_body=i64(t.sphere_body[hand.sphere_index]),
            sph_local=f64(t.sphere_local[hand.sphere_index]),
            anchor_i=i64(table._ai.numpy()),
            anchor_j=i64(table._aj.numpy()),
            reach=f64(table._reach.numpy()),
            pair_start=start,
            pair_i=i64(table.i.numpy()[order]),
            pair_j=i64(table.j.numpy()[order]),
            radius_sum=f64(table.radius_sum.numpy()[order]),
        )

    def ik(
        self,
        thetas_start: np.ndarray,
        targets_palm: np.ndarray,
        active: np.ndarray,
        iterations: int,
        damping: float,
        step_limit: float,
        theta_rest: np.ndarray | None,
        rest_gain: float,
        lo: np.ndarray,
        hi: np.ndarray,
        spheres: bool = False,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Fingertip IK (see the module doc) -> (thetas [B, H], residual [B, F] (0 where
        inactive), and with ``spheres`` the hand's sphere centres [B, S, 3] in the palm frame
        at the thetas)."""
        t = self.tree
        th = np.array(thetas_start, dtype=np.float64, order="C")
        B, H = th.shape
        rest = np.zeros_like(th)
        if theta_rest is not None:
            rest = np.ascontiguousarray(np.broadcast_to(theta_rest, th.shape), dtype=np.float64)
        resid = np.zeros((B, len(self.tip_body)))
        sph = np.zeros((B if spheres else 0, len(self.sph_body), 3))
        if B:
            _ik_kernel(
                th, np.ascontiguousarray(targets_palm, dtype=np.float64),
                np.ascontiguousarray(active, dtype=np.bool_), rest, theta_rest is not None, int(iterations),
                float(damping) ** 2, float(step_limit), float(rest_gain),
                np.ascontiguousarray(lo, dtype=np.float64), np.ascontiguousarray(hi, dtype=np.float64),
                self.n_arm, t.parent, t.R_local, t.p_local, t.joint_col, t.q0, t.axis, t.anchor, t.palm_body,
                t.palm_R, t.palm_p, self.tip_body, self.tip_local, self.varies, self.finger_chain, self.j_h,
                self.j_body, self.n_j, spheres, self.sph_body, self.sph_local, resid, sph,
            )  # fmt: skip
        return th, resid, (sph if spheres else None)

    def self_clearance(self, spheres_palm: np.ndarray, tau: float) -> np.ndarray:
        """Hand sphere centres [M, S, 3] -> [M]: the smallest gap between two spheres of a
        self pair, exact where it is below ``tau`` and a lower bound (>= tau) above it."""
        x = np.ascontiguousarray(spheres_palm, dtype=np.float64)
        out = np.full(len(x), np.inf)
        if len(x) and len(self.pair_i):
            _self_kernel(x, self.anchor_i, self.anchor_j, self.reach, self.pair_start, self.pair_i,
                         self.pair_j, self.radius_sum, float(tau), out)  # fmt: skip
        return out


def _finger_chains(
    t: PackedTree, tip_body: np.ndarray, tip_mask: np.ndarray, varies: np.ndarray, n_arm: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per fingertip: the moving bodies that carry it [F, nb], its joints ascending [F, H]
    (padded with 0), their bodies [F, H] and their number [F]."""
    F, H = tip_mask.shape
    nb = len(t.parent)
    chain = np.zeros((F, nb), bool)
    j_h = np.zeros((F, H), np.int64)
    j_body = np.zeros((F, H), np.int64)
    n_j = np.zeros(F, np.int64)
    body_of_col = {int(c): b for b, c in enumerate(t.joint_col) if c >= 0}
    for f in range(F):
        b = int(tip_body[f])
        while b > 0 and varies[b]:
            chain[f, b] = True
            b = int(t.parent[b])
        cols = np.flatnonzero(tip_mask[f])
        n_j[f] = len(cols)
        j_h[f, : len(cols)] = cols
        j_body[f, : len(cols)] = [body_of_col[n_arm + int(h)] for h in cols]
        if not all(chain[f, bb] for bb in j_body[f, : len(cols)]):
            raise RobotModelError("HandKernels: a fingertip's joint is not on its chain")
    return chain, j_h, j_body, n_j

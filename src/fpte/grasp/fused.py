"""Compiled kernels of the grasp heuristic (numba): where its numpy stages build large
[candidates x fingers x cloud points] tables only to take one extreme per line.

`cloud_contacts` is `fpte.grasp.stages._cloud_contacts` as a loop over the contact lines and
the cloud's points, with the same test per point (within ``radius`` of the line, normal facing
the finger) and the same choice (largest ``side * t``, the first on ties). Distances are
computed directly instead of through matrix products, so a point at the edge of the tube can
fall the other way at float64 round-off; `HeuristicConfig.compiled` (False for data jobs made
before it) keeps the numpy stages.

`HandChain.ik` is `fingertip_ik`'s damped least squares, one problem per loop over the
iterations: the fingertips and their Jacobians from the robot's `PackedTree` (the arm held
still; palm-frame quantities do not depend on it), the same update, null-space pull, step
limit and clip. It agrees with the numpy iteration to round-off (tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpte.robot.chain import KinematicTree
from fpte.robot.numba_kinematics import HAVE_NUMBA, PackedTree, body_frames, njit

if HAVE_NUMBA:
    from numba import prange
else:  # pragma: no cover
    prange = range  # type: ignore[misc,assignment]


@njit(cache=True, parallel=True)
def _contacts_kernel(a, z, side, pts, nrm, radius, min_facing, best_idx, best_t):  # type: ignore[no-untyped-def]
    M, F = a.shape[0], a.shape[1]
    N = pts.shape[0]
    r2 = radius * radius
    for m in prange(M):
        z0, z1, z2 = z[m, 0], z[m, 1], z[m, 2]
        for f in range(F):
            a0, a1, a2 = a[m, f, 0], a[m, f, 1], a[m, f, 2]
            sf = side[f]
            best, bi, bt = -np.inf, -1, 0.0
            for i in range(N):
                if sf * (z0 * nrm[i, 0] + z1 * nrm[i, 1] + z2 * nrm[i, 2]) <= min_facing:
                    continue
                d0, d1, d2 = pts[i, 0] - a0, pts[i, 1] - a1, pts[i, 2] - a2
                t = d0 * z0 + d1 * z1 + d2 * z2
                perp2 = d0 * d0 + d1 * d1 + d2 * d2 - t * t
                if perp2 < r2 and sf * t > best:
                    best, bi, bt = sf * t, i, t
            best_idx[m, f] = bi
            best_t[m, f] = bt


def cloud_contacts(
    points: np.ndarray,
    normals_cloud: np.ndarray,
    a: np.ndarray,
    z_dir: np.ndarray,
    side: np.ndarray,
    radius: float,
    contacts: np.ndarray,
    normals: np.ndarray,
    min_facing: float = 0.5,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The compiled `_cloud_contacts`: lines ``a[m, f] + t z_dir[m]`` against the cloud
    ``points`` [N, 3] with ``normals_cloud`` [N, 3] -> (contacts, normals, found [M, F])."""
    M, F = a.shape[:2]
    idx = np.empty((M, F), dtype=np.int64)
    t = np.empty((M, F))
    f64 = lambda x: np.ascontiguousarray(x, dtype=np.float64)  # noqa: E731
    _contacts_kernel(
        f64(a),
        f64(z_dir),
        f64(side),
        f64(points),
        f64(normals_cloud),
        float(radius),
        float(min_facing),
        idx,
        t,
    )
    found = idx >= 0
    c = a + t[..., None] * z_dir[:, None, :]
    contacts = np.where(found[..., None], c, contacts)
    normals = np.where(found[..., None], normals_cloud[np.maximum(idx, 0)], normals)
    return contacts, normals, found


# ---------------------------------------------------------------------- fingertip IK
@njit(cache=True)
def _tips_palm(th, qfull, n_arm, parent, R_local, p_local, joint_col, q0, axis, anchor, palm_body, palm_R, palm_p,
               tip_body, tip_local, mask, want_jac, R, p, tips, jac):  # fmt: skip  # type: ignore[no-untyped-def]
    """Fingertips [F, 3] (and, with want_jac, their position Jacobians [F, 3, H] w.r.t. the
    hand joints) in the palm frame at hand joints th [H]; the arm is held at qfull[:n_arm]."""
    H = th.shape[0]
    for h in range(H):
        qfull[n_arm + h] = th[h]
    body_frames(qfull, parent, R_local, p_local, joint_col, q0, axis, anchor, R, p)
    Rp = np.empty((3, 3))
    pp = np.empty(3)
    for i in range(3):
        pp[i] = (
            p[palm_body, i]
            + R[palm_body, i, 0] * palm_p[0]
            + R[palm_body, i, 1] * palm_p[1]
            + R[palm_body, i, 2] * palm_p[2]
        )
        for j in range(3):
            Rp[i, j] = (
                R[palm_body, i, 0] * palm_R[0, j]
                + R[palm_body, i, 1] * palm_R[1, j]
                + R[palm_body, i, 2] * palm_R[2, j]
            )
    w = np.empty(3)
    for f in range(tip_body.shape[0]):
        b = tip_body[f]
        for i in range(3):
            w[i] = (
                p[b, i]
                + R[b, i, 0] * tip_local[f, 0]
                + R[b, i, 1] * tip_local[f, 1]
                + R[b, i, 2] * tip_local[f, 2]
            )
        for i in range(3):  # palm frame: Rp^T (w - pp)
            tips[f, i] = Rp[0, i] * (w[0] - pp[0]) + Rp[1, i] * (w[1] - pp[1]) + Rp[2, i] * (w[2] - pp[2])
        if not want_jac:
            continue
        for h in range(H):
            jac[f, 0, h], jac[f, 1, h], jac[f, 2, h] = 0.0, 0.0, 0.0
        for bb in range(parent.shape[0]):
            c = joint_col[bb]
            if c < n_arm or not mask[f, c - n_arm]:
                continue
            a0 = R[bb, 0, 0] * axis[bb, 0] + R[bb, 0, 1] * axis[bb, 1] + R[bb, 0, 2] * axis[bb, 2]
            a1 = R[bb, 1, 0] * axis[bb, 0] + R[bb, 1, 1] * axis[bb, 1] + R[bb, 1, 2] * axis[bb, 2]
            a2 = R[bb, 2, 0] * axis[bb, 0] + R[bb, 2, 1] * axis[bb, 1] + R[bb, 2, 2] * axis[bb, 2]
            d0 = w[0] - (
                p[bb, 0]
                + R[bb, 0, 0] * anchor[bb, 0]
                + R[bb, 0, 1] * anchor[bb, 1]
                + R[bb, 0, 2] * anchor[bb, 2]
            )
            d1 = w[1] - (
                p[bb, 1]
                + R[bb, 1, 0] * anchor[bb, 0]
                + R[bb, 1, 1] * anchor[bb, 1]
                + R[bb, 1, 2] * anchor[bb, 2]
            )
            d2 = w[2] - (
                p[bb, 2]
                + R[bb, 2, 0] * anchor[bb, 0]
                + R[bb, 2, 1] * anchor[bb, 1]
                + R[bb, 2, 2] * anchor[bb, 2]
            )
            v0, v1, v2 = a1 * d2 - a2 * d1, a2 * d0 - a0 * d2, a0 * d1 - a1 * d0
            h = c - n_arm
            for i in range(3):
                jac[f, i, h] = Rp[0, i] * v0 + Rp[1, i] * v1 + Rp[2, i] * v2


@njit(cache=True, parallel=True)
def _ik_kernel(th_all, tg_all, act_all, rest_all, use_rest, iterations, lam2, step_limit, rest_gain, lo, hi,
               n_arm, parent, R_local, p_local, joint_col, q0, axis, anchor, palm_body, palm_R, palm_p,
               tip_body, tip_local, tip_mask, resid_all):  # fmt: skip  # type: ignore[no-untyped-def]
    B, H = th_all.shape
    F = tip_body.shape[0]
    nb = parent.shape[0]
    n_q = n_arm + H
    for b in prange(B):
        R = np.empty((nb, 3, 3))
        p = np.empty((nb, 3))
        qfull = np.zeros(n_q)
        tips = np.empty((F, 3))
        jac = np.zeros((F, 3, H))
        Jm = np.zeros((3, H))
        W = np.zeros((3, H))
        A = np.empty((3, 3))
        e = np.empty(3)
        dq = np.empty(H)
        r = np.empty(H)
        th = th_all[b].copy()
        mask = np.zeros((F, H), dtype=np.bool_)
        moving = np.zeros(H, dtype=np.bool_)
        for f in range(F):
            for h in range(H):
                mask[f, h] = tip_mask[f, h] and act_all[b, f]
                moving[h] = moving[h] or mask[f, h]
        n_rest = iterations - iterations // 4
        for it in range(iterations):
            _tips_palm(th, qfull, n_arm, parent, R_local, p_local, joint_col, q0, axis, anchor, palm_body, palm_R,
                       palm_p, tip_body, tip_local, tip_mask, True, R, p, tips, jac)  # fmt: skip
            rest_on = use_rest and it < n_rest
            for h in range(H):
                dq[h] = 0.0
                r[h] = (rest_all[b, h] - th[h]) * rest_gain if (rest_on and moving[h]) else 0.0
            for f in range(F):
                for i in range(3):
                    e[i] = tg_all[b, f, i] - tips[f, i] if act_all[b, f] else 0.0
                    for h in range(H):
                        Jm[i, h] = jac[f, i, h] if mask[f, h] else 0.0
                for i in range(3):
                    for j in range(3):
                        s = 0.0
                        for h in range(H):
                            s += Jm[i, h] * Jm[j, h]
                        A[i, j] = s + (lam2 if i == j else 0.0)
                # W = A^-1 Jm (3 x 3 inverse by cofactors; A is SPD)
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
                for h in range(H):
                    j0, j1, j2 = Jm[0, h], Jm[1, h], Jm[2, h]
                    W[0, h] = (c00 * j0 + c01 * j1 + c02 * j2) / det
                    W[1, h] = (c10 * j0 + c11 * j1 + c12 * j2) / det
                    W[2, h] = (c20 * j0 + c21 * j1 + c22 * j2) / det
                for h in range(H):
                    dq[h] += W[0, h] * e[0] + W[1, h] * e[1] + W[2, h] * e[2]
                if rest_on:  # the null-space pull: r - J^+ J r, finger by finger
                    for i in range(3):
                        v = 0.0
                        for h in range(H):
                            v += W[i, h] * r[h]
                        for h in range(H):
                            dq[h] -= Jm[i, h] * v
            for h in range(H):
                step = dq[h] + r[h]
                step = min(max(step, -step_limit), step_limit)
                th[h] = min(max(th[h] + step, lo[h]), hi[h])
        _tips_palm(th, qfull, n_arm, parent, R_local, p_local, joint_col, q0, axis, anchor, palm_body, palm_R,
                   palm_p, tip_body, tip_local, tip_mask, False, R, p, tips, jac)  # fmt: skip
        for f in range(F):
            if act_all[b, f]:
                resid_all[b, f] = np.sqrt(
                    (tg_all[b, f, 0] - tips[f, 0]) ** 2
                    + (tg_all[b, f, 1] - tips[f, 1]) ** 2
                    + (tg_all[b, f, 2] - tips[f, 2]) ** 2
                )
            else:
                resid_all[b, f] = 0.0
        for h in range(H):
            th_all[b, h] = th[h]


@dataclass(frozen=True)
class HandChain:
    """What the compiled fingertip IK needs of a robot: its `PackedTree` and its fingertip
    sites (body, offset) with the hand joints that move each."""

    tree: PackedTree
    tip_body: np.ndarray  # [F]
    tip_local: np.ndarray  # [F, 3]
    tip_mask: np.ndarray  # [F, H] bool
    n_arm: int

    @classmethod
    def from_hand(cls, hand: object) -> HandChain:
        robot = hand.robot  # type: ignore[attr-defined]
        kt = KinematicTree(robot)
        sites = [kt.site(s) for s in robot.fingertip_sites]
        return cls(
            PackedTree.from_tree(kt),
            np.array([b for b, _, _ in sites], dtype=np.int64),
            np.array([pos for _, pos, _ in sites], dtype=np.float64),
            np.asarray(hand.tip_joint_mask, dtype=np.bool_),  # type: ignore[attr-defined]
            int(robot.n_arm),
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
    ) -> tuple[np.ndarray, np.ndarray]:
        """`fpte.grasp.stages.fingertip_ik`'s iteration, compiled: (thetas [B, H], residual [B, F])."""
        t = self.tree
        th = np.array(thetas_start, dtype=np.float64, order="C")
        B, H = th.shape
        rest = np.zeros_like(th)
        if theta_rest is not None:
            rest = np.ascontiguousarray(np.broadcast_to(theta_rest, th.shape), dtype=np.float64)
        resid = np.zeros((B, len(self.tip_body)))
        n_arm = self.n_arm
        _ik_kernel(
            th, np.ascontiguousarray(targets_palm, dtype=np.float64), np.ascontiguousarray(active, dtype=np.bool_),
            rest, theta_rest is not None, int(iterations), float(damping) ** 2, float(step_limit), float(rest_gain),
            np.ascontiguousarray(lo, dtype=np.float64), np.ascontiguousarray(hi, dtype=np.float64), n_arm,
            t.parent, t.R_local, t.p_local, t.joint_col, t.q0, t.axis, t.anchor, t.palm_body, t.palm_R, t.palm_p,
            self.tip_body, self.tip_local, self.tip_mask, resid,
        )  # fmt: skip
        return th, resid


# ---------------------------------------------------------------------- convex region
@njit(cache=True, parallel=True)
def _clip_kernel(a, d, A, b, hit, t_in, t_out, i_in, i_out):  # type: ignore[no-untyped-def]
    N, M = a.shape[0], A.shape[0]
    for n in prange(N):
        best_in, best_out, ki, ko = -np.inf, np.inf, 0, 0
        par_out = False
        for m in range(M):
            num = -(a[n, 0] * A[m, 0] + a[n, 1] * A[m, 1] + a[n, 2] * A[m, 2] + b[m])
            den = d[n, 0] * A[m, 0] + d[n, 1] * A[m, 1] + d[n, 2] * A[m, 2]
            if den < -1e-12:
                t = num / den
                if t > best_in:
                    best_in, ki = t, m
            elif den > 1e-12:
                t = num / den
                if t < best_out:
                    best_out, ko = t, m
            elif num < 0:
                par_out = True
        t_in[n], t_out[n], i_in[n], i_out[n] = best_in, best_out, ki, ko
        hit[n] = best_in <= best_out and not par_out and np.isfinite(best_in) and np.isfinite(best_out)


def clip_lines(A: np.ndarray, b: np.ndarray, a: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, ...]:
    """`ConvexRegion.clip_lines` compiled: lines ``a + t d`` (a, d [..., 3]) against the
    polytope ``A x + b <= 0`` -> (hit, t_in, t_out, normal_in, normal_out), one loop over the
    facets per line instead of [lines x facets] tables."""
    a, d = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(d, dtype=np.float64))
    shape = a.shape[:-1]
    af = np.ascontiguousarray(a.reshape(-1, 3))
    df = np.ascontiguousarray(d.reshape(-1, 3))
    N = af.shape[0]
    hit = np.zeros(N, dtype=np.bool_)
    t_in, t_out = np.empty(N), np.empty(N)
    i_in, i_out = np.zeros(N, dtype=np.int64), np.zeros(N, dtype=np.int64)
    if N:
        _clip_kernel(af, df, np.ascontiguousarray(A, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64),
                     hit, t_in, t_out, i_in, i_out)  # fmt: skip
    return (
        hit.reshape(shape),
        t_in.reshape(shape),
        t_out.reshape(shape),
        A[i_in].reshape(*shape, 3),
        A[i_out].reshape(*shape, 3),
    )

"""The compiled dense path check with certified segments: the verdict of
`CollisionChecker.in_collision_path` (the waypoints and ``substeps - 1`` interpolated
configurations inside every segment that moves a joint by more than the resolution), with the
in-between samples tested only for what the segment's end clearances cannot certify.

At each distinct waypoint the kernel computes, besides the yes/no verdict, a clearance per robot
sphere against the world (margin included) and one per self body pair, exact below ``cut`` and a
lower bound above it (a body's bounding sphere bounds all of its spheres). Along a straight
joint-space segment ``q(u) = q_a + u dq``, u in [0, 1]:

* **world, per sphere s**: the centre moves at most ``u S_s`` from its start, ``S_s = sum_j
  |dq_j| L[j, s]`` (the checker's lever arms, `sphere_lever_arms`); and it stays within ``dev_s
  = A_s S_s / 4`` of the straight chord between its two end positions, ``A_s`` the sum of
  ``|dq_j|`` over the joints that move it. The bound on the chord: the second derivative of a
  point carried by a chain of hinges along the segment is ``sum_ij dq_i dq_j H_ij`` with
  ``|H_ij| <= |x - p_k|`` for the deeper joint k of i and j (``a_i x (a_j x (x - p_j))`` or
  ``a_j x (a_i x (x - p_i))``), at most ``2 A_s S_s``, and a curve with fixed ends and
  curvature bound M stays within M / 8 of its chord. A signed distance is 1-Lipschitz in the
  centre, so the sphere is free along the whole segment when its end clearances add up to more
  than ``min(S_s, c_s + 2 dev_s)``, ``c_s`` the chord's length.
* **self, per body pair**: a pair's distance changes only through the joints that move one of
  its spheres and not the other (`self_pairs`' relative levers); the body pair is free along the
  segment when its end clearances add up to more than ``sum_j |dq_j| G[g, j]``, G the largest
  relative lever over its pairs.

A sample inside a segment then tests only the spheres and body pairs not certified, with the same
tests as `collision.cpu`'s verdicts. Every skipped test is one whose answer is known to be "free",
so the verdicts are those of the plain dense check (`collision.cpu.path_verdicts`, kept for the
tests) up to floating-point round-off at the margin itself.
"""

from __future__ import annotations

import numpy as np

from fpte.planning.collision.cpu import body_centers, box_signed, repeats_previous, step_exceeds
from fpte.planning.object_grid import candidate_range, cell_lower_bound
from fpte.robot.numba_kinematics import HAVE_NUMBA, body_frames, njit, sphere_centers

if HAVE_NUMBA:
    from numba import prange
else:  # pragma: no cover
    prange = range  # type: ignore[misc,assignment]

CUT_M = 0.03  # m: clearances below this are exact, above it body-level lower bounds
# m: a self pair's clearance carried from the previous waypoint (less the segment's sweep) stands
# in for an exact search where it is at least this (`_waypoint_self`)
ADVANCE_MIN_M = 0.001


def sweep_tables(
    lever: np.ndarray, pair_lever: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The sweep levers as the kernel reads them: (lever_max [S], each sphere's largest lever
    over the joints; the body pairs' levers [G, J] as sparse rows: start [G + 1], joint [E],
    lever [E]; pair_max [G], each pair's largest). A pair's distance moves only with the few
    joints between its bodies (1-10 of 23 on the LBR4 + Allegro), so its sweep is a short sum."""
    lever = np.asarray(lever, dtype=np.float64)
    pair_lever = np.asarray(pair_lever, dtype=np.float64)
    lever_max = np.ascontiguousarray(lever.max(axis=0) if lever.size else np.zeros(lever.shape[1]))
    g, j = np.nonzero(pair_lever > 0)  # row-major: grouped by pair
    start = np.zeros(pair_lever.shape[0] + 1, dtype=np.int64)
    np.cumsum(np.bincount(g, minlength=pair_lever.shape[0]), out=start[1:])
    pair_max = pair_lever.max(axis=1) if pair_lever.shape[1] else np.zeros(pair_lever.shape[0])
    return (
        lever_max,
        start,
        np.ascontiguousarray(j, dtype=np.int64),
        np.ascontiguousarray(pair_lever[g, j]),
        np.ascontiguousarray(pair_max, dtype=np.float64),
    )


@njit(cache=True, inline="always")
def _object_clearance(x0, x1, x2, rs, obj_c, obj_r, obj_bc, obj_br, grid_f, grid_i, margin, cut):  # type: ignore[no-untyped-def]
    """A sphere's (centre x, radius rs) signed distance to the object minus the margin: exact
    where below ``cut``, a lower bound elsewhere (the object's bounding sphere's or its grid
    cell's, `fpte.planning.object_grid`)."""
    dx, dy, dz = x0 - obj_bc[0], x1 - obj_bc[1], x2 - obj_bc[2]
    ob = np.sqrt(dx * dx + dy * dy + dz * dz) - obj_br - rs - margin
    if ob >= cut:
        return ob
    ob = max(ob, cell_lower_bound(x0, x1, x2, grid_f, grid_i) - rs - margin)  # the cell's bound
    if ob >= cut:
        return ob
    nobj = obj_c.shape[0]
    first, end, listed = candidate_range(x0, x1, x2, grid_f, grid_i, nobj)
    best = np.inf
    for t in range(first, end):
        o = grid_i[t] if listed else t
        ex, ey, ez = x0 - obj_c[o, 0], x1 - obj_c[o, 1], x2 - obj_c[o, 2]
        best = min(best, np.sqrt(ex * ex + ey * ey + ez * ez) - obj_r[o])
    return best - rs - margin


@njit(cache=True, inline="always")
def _sphere_clearance(  # type: ignore[no-untyped-def]
    s, x, sphere_radius, obj_checked, box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, grid_f, grid_i,
    margin, cut,
):  # fmt: skip
    """Sphere s's signed distance to the world minus the margin at centres x [S, 3]: exact
    where below ``cut``, a lower bound (the object's bounding sphere) elsewhere."""
    rs = sphere_radius[s]
    x0, x1, x2 = x[s, 0], x[s, 1], x[s, 2]
    v = np.inf
    for i in range(box_c.shape[0]):
        v = min(v, box_signed(x0, x1, x2, box_c, box_R, box_h, i) - rs)
    nobj = obj_c.shape[0]
    v -= margin
    if nobj > 0 and obj_checked[s]:
        d = _object_clearance(x0, x1, x2, rs, obj_c, obj_r, obj_bc, obj_br, grid_f, grid_i, margin, cut)
        v = min(v, d)
    return v


@njit(cache=True, inline="always")
def _group_clearance(g, x, cb, sphere_radius, body_radius, pa, pb, grun, rsph, roth, rstart, pj, poff, cut):  # type: ignore[no-untyped-def]
    """Body pair g's least sphere-pair distance at centres x (body bound centres cb): exact
    where below ``cut``, a lower bound elsewhere."""
    a, b = pa[g], pb[g]
    dx, dy, dz = cb[a, 0] - cb[b, 0], cb[a, 1] - cb[b, 1], cb[a, 2] - cb[b, 2]
    bound = np.sqrt(dx * dx + dy * dy + dz * dz) - body_radius[a] - body_radius[b]
    if bound >= cut:
        return bound
    m = np.inf
    for u in range(grun[g], grun[g + 1]):
        i, ob = rsph[u], roth[u]
        dx, dy, dz = x[i, 0] - cb[ob, 0], x[i, 1] - cb[ob, 1], x[i, 2] - cb[ob, 2]
        run_bound = np.sqrt(dx * dx + dy * dy + dz * dz) - sphere_radius[i] - body_radius[ob]
        if run_bound >= cut:
            m = min(m, run_bound)
            continue
        for k in range(rstart[u], rstart[u + 1]):
            j = pj[k]
            ex, ey, ez = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2]
            m = min(m, np.sqrt(ex * ex + ey * ey + ez * ez) + poff[k])
    return m


@njit(cache=True, inline="always")
def _frames(  # type: ignore[no-untyped-def]
    q, parent, R_local, p_local, joint_col, q0, axis, anchor, sphere_body, sphere_local,
    body_center, body_radius, R, p, x, cb,
):  # fmt: skip
    """Sphere centres x [S, 3] and body bound centres cb [nb, 3] at q."""
    body_frames(q, parent, R_local, p_local, joint_col, q0, axis, anchor, R, p)
    sphere_centers(R, p, sphere_body, sphere_local, x)
    body_centers(R, p, body_center, body_radius, cb)


@njit(cache=True, inline="always")
def _waypoint(  # type: ignore[no-untyped-def]
    x, cb, sphere_radius, box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, grid_f, grid_i,
    body_radius, body_sph_start, body_sph, margin, cut, dw, box_lb,
):  # fmt: skip
    """Fill dw [S] with the spheres' world clearances at a waypoint; returns whether it
    collides with the world (some clearance below 0, exact there)."""
    hit = False
    nobj, nbox = obj_c.shape[0], box_c.shape[0]
    for b in range(body_radius.shape[0]):
        rb = body_radius[b]
        if rb < 0:
            continue
        c0, c1, c2 = cb[b, 0], cb[b, 1], cb[b, 2]
        for i in range(nbox):  # the body's bound to each box: a lower bound for its spheres
            box_lb[i] = box_signed(c0, c1, c2, box_c, box_R, box_h, i) - rb - margin
        ob_lb = np.inf
        if nobj > 0:
            dx, dy, dz = c0 - obj_bc[0], c1 - obj_bc[1], c2 - obj_bc[2]
            ob_lb = np.sqrt(dx * dx + dy * dy + dz * dz) - obj_br - rb - margin
        for k in range(body_sph_start[b], body_sph_start[b + 1]):
            s = body_sph[k]
            rs = sphere_radius[s]
            x0, x1, x2 = x[s, 0], x[s, 1], x[s, 2]
            v = np.inf
            for i in range(nbox):
                if box_lb[i] >= cut:  # every sphere of the body is at least this far
                    v = min(v, box_lb[i])
                else:
                    v = min(v, box_signed(x0, x1, x2, box_c, box_R, box_h, i) - rs - margin)
            if not obj_checked[s]:
                pass
            elif ob_lb >= cut:
                v = min(v, ob_lb)
            elif ob_lb < v:
                d = _object_clearance(
                    x0, x1, x2, rs, obj_c, obj_r, obj_bc, obj_br, grid_f, grid_i, margin, cut
                )
                v = min(v, d)
            dw[s] = v
            hit = hit or v < 0
    return hit


@njit(cache=True, inline="always")
def _waypoint_self(  # type: ignore[no-untyped-def]
    x, cb, sphere_radius, body_radius, pa, pb, grun, rsph, roth, rstart, pj, poff, cut, pd,
    q, q_prev, pl_start, pl_j, pl_v, pd_prev, advance,
):  # fmt: skip
    """Fill pd [G] with the body pairs' clearances at a waypoint; returns whether it collides
    with itself. With ``advance``, a pair near enough for an exact search first tries the
    previous waypoint's clearance ``pd_prev`` less how far the segment from ``q_prev`` can
    move the pair (`ADVANCE_MIN_M`): a lower bound by the same Lipschitz argument the segment
    certificate uses, kept where it is at least ``ADVANCE_MIN_M`` (so the pair is free here, and
    the segment's certificate ``pd_prev + pd > sweep`` still holds)."""
    hit = False
    for g in range(pa.shape[0]):
        a, b = pa[g], pb[g]
        dx, dy, dz = cb[a, 0] - cb[b, 0], cb[a, 1] - cb[b, 1], cb[a, 2] - cb[b, 2]
        bound = np.sqrt(dx * dx + dy * dy + dz * dz) - body_radius[a] - body_radius[b]
        if bound >= cut:
            pd[g] = bound
            continue
        if advance:
            sw = 0.0
            for e in range(pl_start[g], pl_start[g + 1]):
                sw += abs(q[pl_j[e]] - q_prev[pl_j[e]]) * pl_v[e]
            lb = pd_prev[g] - sw
            if lb >= ADVANCE_MIN_M:
                pd[g] = max(lb, bound)
                continue
        pd[g] = _group_clearance(
            g, x, cb, sphere_radius, body_radius, pa, pb, grun, rsph, roth, rstart, pj, poff, cut
        )
        hit = hit or pd[g] < 0
    return hit


@njit(cache=True, inline="always")
def _certify(  # type: ignore[no-untyped-def]
    q_a, q_b, xa, xb, dwa, dwb, pda, pdb, lever, lever_max, pl_start, pl_j, pl_v, pl_max, adq, wok, gok
):  # fmt: skip
    """Fill wok [S] / gok [G] with whether each sphere (world) / body pair (self) is certified
    free along the segment q_a -> q_b; returns whether all are. A sphere or pair whose end
    clearances exceed its largest lever times the segment's summed joint motion is certified
    without its per-joint sweep (which is at most that); adq [J]: scratch."""
    J, S = lever.shape
    total = 0.0
    for j in range(J):
        adq[j] = abs(q_b[j] - q_a[j])
        total += adq[j]
    all_ok = True
    for s in range(S):
        if dwa[s] + dwb[s] > lever_max[s] * total + 1e-9:
            wok[s] = True
            continue
        sw, amp = 0.0, 0.0
        for j in range(J):
            if lever[j, s] > 0.0:
                sw += adq[j] * lever[j, s]
                amp += adq[j]
        e0, e1, e2 = xb[s, 0] - xa[s, 0], xb[s, 1] - xa[s, 1], xb[s, 2] - xa[s, 2]
        chord = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2) + 0.5 * amp * sw
        wok[s] = dwa[s] + dwb[s] > min(sw, chord) + 1e-9
        all_ok = all_ok and wok[s]
    for g in range(pl_max.shape[0]):
        if pda[g] + pdb[g] > pl_max[g] * total + 1e-9:
            gok[g] = True
            continue
        sw = 0.0
        for e in range(pl_start[g], pl_start[g + 1]):
            sw += adq[pl_j[e]] * pl_v[e]
        gok[g] = pda[g] + pdb[g] > sw + 1e-9
        all_ok = all_ok and gok[g]
    return all_ok


@njit(cache=True, inline="always")
def _sample_hits(  # type: ignore[no-untyped-def]
    x, cb, sphere_radius, box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, grid_f, grid_i,
    body_radius, pa, pb, grun, rsph, roth, rstart, pj, poff, margin, wok, gok,
):  # fmt: skip
    """Whether a sample collides, testing only the spheres and body pairs not certified."""
    for s in range(wok.shape[0]):
        if not wok[s]:
            d = _sphere_clearance(
                s, x, sphere_radius, obj_checked, box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br,
                grid_f, grid_i, margin, 0.0,
            )  # fmt: skip
            if d < 0:
                return True
    for g in range(gok.shape[0]):
        if not gok[g]:
            d = _group_clearance(
                g, x, cb, sphere_radius, body_radius, pa, pb, grun, rsph, roth, rstart, pj, poff, 0.0
            )
            if d < 0:
                return True
    return False


@njit(cache=True, parallel=True)
def certified_path_verdicts(  # type: ignore[no-untyped-def]
    qs, substeps, resolution, lever, lever_max, pl_start, pl_j, pl_v, pl_max, cut, dw_given,
    parent, R_local, p_local, joint_col, q0, axis, anchor, sphere_body, sphere_local, sphere_radius,
    box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
    body_center, body_radius, body_sph_start, body_sph,
    pa, pb, grun, rsph, roth, rstart, pj, poff, margin, out,
):  # fmt: skip
    """out [B] = whether each path qs [B, T, J] collides (`collision.cpu.path_verdicts`'s
    verdict; lever [J, S] the spheres' sweep levers, lever_max [S] their largest, the body
    pairs' as rows of `sweep_tables`; see the module).
    dw_given [B, T, S] float32: the waypoints' world clearances when the caller has them
    (margin included, exact below 0, lower bounds elsewhere); empty [0, 0, 0]: computed here."""
    B, T, J = qs.shape
    given = dw_given.shape[0] > 0
    nb, S, G = parent.shape[0], sphere_body.shape[0], pa.shape[0]
    for k in prange(B):
        R = np.empty((nb, 3, 3))
        p = np.empty((nb, 3))
        cb = np.zeros((nb, 3))
        xs = np.empty((T, S, 3))
        dw = np.empty((T, S))
        pd = np.empty((T, G))
        row = np.empty(T, dtype=np.int64)
        x = np.empty((S, 3))
        qi = np.empty(J)
        wok = np.empty(S, dtype=np.bool_)
        gok = np.empty(G, dtype=np.bool_)
        adq = np.empty(J)
        box_lb = np.empty(max(box_c.shape[0], 1))
        hit = False
        n = 0
        for t in range(T):  # the waypoints first: most colliding paths hit at one
            if t > 0 and repeats_previous(qs, k, t):
                row[t] = row[t - 1]
                continue
            row[t] = n
            _frames(
                qs[k, t], parent, R_local, p_local, joint_col, q0, axis, anchor, sphere_body, sphere_local,
                body_center, body_radius, R, p, xs[n], cb,
            )  # fmt: skip
            if given:  # the caller's world clearances (`fabrics.cpu`'s rollout computed them)
                for s in range(S):
                    dw[n, s] = dw_given[k, t, s] - 1e-6  # float32 rounding
                    hit = hit or dw_given[k, t, s] < 0
            else:
                hit = _waypoint(
                    xs[n], cb, sphere_radius, box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked,
                    grid_f, grid_i, body_radius, body_sph_start, body_sph, margin, cut, dw[n], box_lb,
                )  # fmt: skip
            if hit or _waypoint_self(
                xs[n], cb, sphere_radius, body_radius, pa, pb, grun, rsph, roth, rstart, pj, poff, cut, pd[n],
                qs[k, t], qs[k, t - 1] if t > 0 else qs[k, t], pl_start, pl_j, pl_v,
                pd[n - 1] if n > 0 else pd[n], n > 0,
            ):  # fmt: skip
                hit = True
                break
            n += 1
        if not hit and substeps > 1:
            for t in range(T - 1):
                if not step_exceeds(qs[k, t], qs[k, t + 1], resolution):
                    continue
                ra, rb = row[t], row[t + 1]
                if _certify(qs[k, t], qs[k, t + 1], xs[ra], xs[rb], dw[ra], dw[rb], pd[ra], pd[rb],
                            lever, lever_max, pl_start, pl_j, pl_v, pl_max, adq, wok, gok):  # fmt: skip
                    continue
                for u in range(1, substeps):
                    w = u / substeps
                    for j in range(J):
                        qi[j] = qs[k, t, j] + w * (qs[k, t + 1, j] - qs[k, t, j])
                    _frames(
                        qi, parent, R_local, p_local, joint_col, q0, axis, anchor, sphere_body, sphere_local,
                        body_center, body_radius, R, p, x, cb,
                    )  # fmt: skip
                    if _sample_hits(
                        x, cb, sphere_radius, box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked,
                        grid_f, grid_i, body_radius, pa, pb, grun, rsph, roth, rstart, pj, poff, margin,
                        wok, gok,
                    ):  # fmt: skip
                        hit = True
                        break
                if hit:
                    break
        out[k] = hit

"""The collision core's compiled CPU backend (numba): the planning world and the robot's
self pairs as flat arrays with body-level bounds, the world distances the fabrics kernel steers
by (`fpte.planning.fabrics.cpu`), and the yes/no verdicts of `CollisionChecker` (configurations
and dense paths) for numpy callers on a CPU.

Same world, same rules as `CollisionChecker` (`fpte.planning.collision`): a robot sphere hits the
world when its signed distance to a box or to an object sphere (only the spheres the checker
compares with the object) is below the margin, and the robot hits itself when an allowed pair's
spheres overlap. What the kernels skip is decided by exact bounds, so the verdicts are the
checker's, in float64: a body's spheres lie within a radius of its bound centre, so one distance
per (body, box), (body, object) and (body, body) pair decides whether its spheres need to be
looked at. A path is the checker's dense path: the waypoints, and ``substeps - 1`` interpolated
configurations on every segment that moves more than ``PATH_RESOLUTION_RAD``.
`tests/planning/test_fused_core.py` checks the verdicts against the tensor checker.

Size: over 500 lines because one compiled collision core: the packed world, the verdict
kernels and the distance pieces the planners' kernels share take the same flat arrays, and
numba compiles functions, not objects, so each kernel spells its arguments out.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from fpte.errors import ShapeError
from fpte.planning.collision.per_robot import per_robot
from fpte.planning.object_grid import GRID_PAD_M, candidate_range, cell_lower_bound, object_grid
from fpte.robot.numba_kinematics import HAVE_NUMBA, PackedTree, body_frames, njit, sphere_centers

if HAVE_NUMBA:
    from numba import prange
else:  # pragma: no cover
    prange = range  # type: ignore[misc,assignment]


@njit(cache=True, inline="always")
def box_point(x0, x1, x2, box_c, box_R, box_h, i):  # type: ignore[no-untyped-def]
    """Signed distance of a point to oriented box i (centres [Nb, 3], R_world_box [Nb, 3, 3],
    half sizes [Nb, 3]) and the outward normal (world). Indexed, not sliced: a slice is an
    array whose reference count both threads of a parallel loop would update."""
    R = box_R
    d0, d1, d2 = x0 - box_c[i, 0], x1 - box_c[i, 1], x2 - box_c[i, 2]
    l0 = d0 * R[i, 0, 0] + d1 * R[i, 1, 0] + d2 * R[i, 2, 0]
    l1 = d0 * R[i, 0, 1] + d1 * R[i, 1, 1] + d2 * R[i, 2, 1]
    l2 = d0 * R[i, 0, 2] + d1 * R[i, 1, 2] + d2 * R[i, 2, 2]
    q0, q1, q2 = abs(l0) - box_h[i, 0], abs(l1) - box_h[i, 1], abs(l2) - box_h[i, 2]
    p0, p1, p2 = max(q0, 0.0), max(q1, 0.0), max(q2, 0.0)
    qn = np.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    qmax = max(q0, max(q1, q2))
    dist = qn + min(qmax, 0.0)
    if qn > 1e-9:
        n0, n1, n2 = p0 / qn, p1 / qn, p2 / qn
    else:  # inside: the face of the largest q (first on ties, as argmax)
        n0, n1, n2 = 0.0, 0.0, 0.0
        if q0 >= q1 and q0 >= q2:
            n0 = 1.0
        elif q1 >= q2:
            n1 = 1.0
        else:
            n2 = 1.0
    if l0 < 0:
        n0 = -n0
    if l1 < 0:
        n1 = -n1
    if l2 < 0:
        n2 = -n2
    w0 = R[i, 0, 0] * n0 + R[i, 0, 1] * n1 + R[i, 0, 2] * n2
    w1 = R[i, 1, 0] * n0 + R[i, 1, 1] * n1 + R[i, 1, 2] * n2
    w2 = R[i, 2, 0] * n0 + R[i, 2, 1] * n1 + R[i, 2, 2] * n2
    return dist, w0, w1, w2


@njit(cache=True, inline="always")
def box_signed(x0, x1, x2, box_c, box_R, box_h, i):  # type: ignore[no-untyped-def]
    """Signed distance of a point to oriented box i (no normal; see `box_point`)."""
    R = box_R
    d0, d1, d2 = x0 - box_c[i, 0], x1 - box_c[i, 1], x2 - box_c[i, 2]
    q0 = abs(d0 * R[i, 0, 0] + d1 * R[i, 1, 0] + d2 * R[i, 2, 0]) - box_h[i, 0]
    q1 = abs(d0 * R[i, 0, 1] + d1 * R[i, 1, 1] + d2 * R[i, 2, 1]) - box_h[i, 1]
    q2 = abs(d0 * R[i, 0, 2] + d1 * R[i, 1, 2] + d2 * R[i, 2, 2]) - box_h[i, 2]
    p0, p1, p2 = max(q0, 0.0), max(q1, 0.0), max(q2, 0.0)
    return np.sqrt(p0 * p0 + p1 * p1 + p2 * p2) + min(max(q0, max(q1, q2)), 0.0)


@dataclass(frozen=True)
class PackedWorld:
    """The planning world of a `CollisionChecker` as arrays, and the bounds the kernel culls
    with: per body, a sphere around its collision spheres; per arm sphere, its allowed
    partners grouped by body."""

    box_c: np.ndarray  # [Nb, 3]
    box_R: np.ndarray  # [Nb, 3, 3]
    box_h: np.ndarray  # [Nb, 3]
    obj_c: np.ndarray  # [No, 3]
    obj_r: np.ndarray  # [No]
    obj_bc: np.ndarray  # [3] a sphere around every object sphere
    obj_br: float
    obj_checked: np.ndarray  # [S] bool: the sphere is compared with the object
    obj_equal: bool  # every object sphere has the same radius (nearest by squared distance)
    grid_f: np.ndarray  # the object spheres' candidate grid (`fpte.planning.object_grid`)
    grid_i: np.ndarray
    body_center: np.ndarray  # [nb, 3] bound centre (body frame)
    body_radius: np.ndarray  # [nb] bound radius (< 0: the body has no sphere)
    body_sph_start: np.ndarray  # [nb + 1] CSR into body_sph
    body_sph: np.ndarray  # [S]
    arm: np.ndarray  # [Sa] arm spheres with an allowed partner
    arm_seg_start: np.ndarray  # [Sa + 1] CSR into the segments
    seg_body: np.ndarray  # [G] partner body of each segment
    seg_start: np.ndarray  # [G + 1] CSR into seg_sph / seg_off
    seg_sph: np.ndarray  # [P'] partner spheres
    seg_off: np.ndarray  # [P'] -(r_a + r_b)
    # runs of consecutive arm spheres on one body, and every partner body of a run's spheres:
    # a run whose body bound is beyond the cut from all of them needs no sphere-level search
    arm_run_start: np.ndarray  # [R + 1] CSR into arm
    run_partner_start: np.ndarray  # [R + 1] CSR into run_partner
    run_partner: np.ndarray  # [Q] partner bodies

    @property
    def arm_runs(self) -> tuple:  # type: ignore[type-arg]
        """(arm_run_start, run_partner_start, run_partner), for `arm_run_near`."""
        return self.arm_run_start, self.run_partner_start, self.run_partner

    @property
    def kernel_args(self) -> tuple:  # type: ignore[type-arg]
        """The arrays in the order the planners' kernels take them (box_c .. seg_off)."""
        return (
            self.box_c, self.box_R, self.box_h, self.obj_c, self.obj_r, self.obj_bc, self.obj_br, self.obj_checked,
            self.obj_equal, self.grid_f, self.grid_i,
            self.body_center, self.body_radius, self.body_sph_start, self.body_sph,
            self.arm, self.arm_seg_start, self.seg_body, self.seg_start, self.seg_sph, self.seg_off,
        )  # fmt: skip

    @classmethod
    def from_checker(cls, checker: object, tree: PackedTree, self_pairs: object | None) -> PackedWorld:
        """From a `CollisionChecker` and the `SelfPairs` fabrics steers by (None: no self
        leaves)."""
        w = checker.world  # type: ignore[attr-defined]
        oc = np.asarray(w.object_spheres_centers, dtype=np.float64).reshape(-1, 3)
        orad = np.asarray(w.object_spheres_radii, dtype=np.float64).reshape(-1)
        mid = oc.mean(0) if len(oc) else np.zeros(3)
        br = float(np.max(np.linalg.norm(oc - mid, axis=1) + orad)) if len(oc) else 0.0
        grid_f, grid_i = object_grid(
            oc,
            orad,
            GRID_PAD_M + float(np.max(tree.sphere_radius, initial=0.0)),
            key=w.object_spheres_centers,
        )
        checked = np.ones(len(tree.sphere_body), dtype=bool)
        if checker.ignore_object_for_hand:  # type: ignore[attr-defined]
            checked = np.logical_not(checker.hand_sphere_mask)  # type: ignore[attr-defined]
        nb = len(tree.parent)
        centers = np.zeros((nb, 3))
        radius = np.full(nb, -1.0)
        start = np.zeros(nb + 1, dtype=np.int64)
        order = np.argsort(tree.sphere_body, kind="stable")
        counts = np.bincount(tree.sphere_body, minlength=nb)
        start[1:] = np.cumsum(counts)
        for b in np.flatnonzero(counts):
            own = order[start[b] : start[b + 1]]
            c = tree.sphere_local[own]
            mid_b = 0.5 * (c.min(0) + c.max(0))
            centers[b] = mid_b
            radius[b] = float(np.max(np.linalg.norm(c - mid_b, axis=1) + tree.sphere_radius[own]))
        segments = per_robot(
            checker.robot,  # type: ignore[attr-defined]
            ("arm_segments", checker.self_collision, self_pairs is None),  # type: ignore[attr-defined]
            lambda: _arm_segments(tree, self_pairs),
        )
        return cls(
            box_c=np.asarray(w.box_centers, dtype=np.float64).reshape(-1, 3),
            box_R=np.asarray(w.box_rotations, dtype=np.float64).reshape(-1, 3, 3),
            box_h=np.asarray(w.box_half_sizes, dtype=np.float64).reshape(-1, 3),
            obj_c=oc,
            obj_r=orad,
            obj_bc=mid,
            obj_br=br,
            obj_checked=checked,
            obj_equal=bool(len(orad) > 0 and np.all(orad == orad[0])),
            grid_f=grid_f,
            grid_i=grid_i,
            body_center=centers,
            body_radius=radius,
            body_sph_start=start,
            body_sph=order.astype(np.int64),
            **segments,
        )


def _arm_segments(tree: PackedTree, self_pairs: object | None) -> dict[str, np.ndarray]:
    """`PackedWorld`'s arm-sphere fields (arm .. run_partner) for the `SelfPairs` fabrics steers
    by (None: no self leaves): the robot's alone, so computed once per robot."""
    arm = np.zeros(0, dtype=np.int64)
    arm_seg = [0]
    seg_body: list[int] = []
    seg_start = [0]
    seg_sph: list[int] = []
    seg_off: list[float] = []
    if self_pairs is not None:
        arm = self_pairs.arm.cpu().numpy().astype(np.int64)  # type: ignore[attr-defined]
        off = self_pairs.offset.cpu().numpy().astype(np.float64)  # type: ignore[attr-defined]
        r = tree.sphere_radius
        for i, a in enumerate(arm):
            partners = np.flatnonzero(np.isfinite(off[i]))
            for b in np.unique(tree.sphere_body[partners]):
                mine = partners[tree.sphere_body[partners] == b]
                seg_body.append(int(b))
                seg_sph.extend(int(s) for s in mine)
                seg_off.extend(float(-(r[a] + r[s])) for s in mine)
                seg_start.append(len(seg_sph))
            arm_seg.append(len(seg_body))
    run_start, partner_start, partner = _arm_runs(
        tree.sphere_body[arm], np.asarray(seg_body, dtype=np.int64), np.asarray(arm_seg, dtype=np.int64)
    )
    return {
        "arm": arm,
        "arm_seg_start": np.asarray(arm_seg, dtype=np.int64),
        "seg_body": np.asarray(seg_body, dtype=np.int64),
        "seg_start": np.asarray(seg_start, dtype=np.int64),
        "seg_sph": np.asarray(seg_sph, dtype=np.int64),
        "seg_off": np.asarray(seg_off, dtype=np.float64),
        "arm_run_start": run_start,
        "run_partner_start": partner_start,
        "run_partner": partner,
    }


def _arm_runs(
    arm_body: np.ndarray, seg_body: np.ndarray, arm_seg_start: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The runs of consecutive arm spheres on one body (arm_body [Sa]) and each run's partner
    bodies, the union over its spheres' segments: (run_start [R + 1], partner_start [R + 1],
    partner [Q])."""
    cuts = np.flatnonzero(np.diff(arm_body)) + 1
    run_start = np.unique(np.concatenate([[0], cuts, [len(arm_body)]])).astype(np.int64)
    partner_start: list[int] = [0]
    partner: list[int] = []
    for r in range(len(run_start) - 1):
        segs = seg_body[arm_seg_start[run_start[r]] : arm_seg_start[run_start[r + 1]]]
        partner.extend(int(b) for b in np.unique(segs))
        partner_start.append(len(partner))
    return run_start, np.asarray(partner_start, dtype=np.int64), np.asarray(partner, dtype=np.int64)


_SERIAL_BELOW = 16  # configurations: fewer are checked in the calling thread


@dataclass(frozen=True)
class PackedPairs:
    """A checker's allowed self pairs grouped by body pair (both orders folded), and within a
    group in runs: the pairs of one sphere ``i`` of the group's larger body (more spheres) with
    the spheres ``j`` of the other body. A run is skipped whole when sphere i is clear of the
    other body's bounding sphere, which is exact (the bound holds every sphere of the body)."""

    body_a: np.ndarray  # [G] int64
    body_b: np.ndarray  # [G]
    group_runs: np.ndarray  # [G + 1] CSR: group -> runs
    run_sphere: np.ndarray  # [R] sphere i of the run
    run_other: np.ndarray  # [R] the body of the run's partners j
    run_start: np.ndarray  # [R + 1] CSR: run -> pairs
    j: np.ndarray  # [P] partner sphere of each pair
    off: np.ndarray  # [P] -(r_i + r_j)

    @classmethod
    def from_checker(cls, checker: object, tree: PackedTree) -> PackedPairs:
        pairs = np.zeros((0, 2), dtype=np.int64)
        if checker.self_collision:  # type: ignore[attr-defined]
            pairs = checker.self_pairs.cpu().numpy().astype(np.int64).reshape(-1, 2)  # type: ignore[attr-defined]
        nb = len(tree.parent)
        count = np.bincount(tree.sphere_body, minlength=nb)
        bi, bj = tree.sphere_body[pairs[:, 0]], tree.sphere_body[pairs[:, 1]]
        # orient every pair so that i is on the body with more spheres (ties: the lower id)
        flip = (count[bj] > count[bi]) | ((count[bj] == count[bi]) & (bj < bi))
        pi = np.where(flip, pairs[:, 1], pairs[:, 0])
        pj = np.where(flip, pairs[:, 0], pairs[:, 1])
        bi, bj = tree.sphere_body[pi], tree.sphere_body[pj]
        key = np.minimum(bi, bj) * nb + np.maximum(bi, bj)
        order = np.lexsort((pj, pi, key))
        pi, pj, key, bj = pi[order], pj[order], key[order], bj[order]
        uniq, first = np.unique(key, return_index=True)
        new_run = np.ones(len(pi), dtype=bool)
        new_run[1:] = (pi[1:] != pi[:-1]) | (key[1:] != key[:-1])
        run_first = np.flatnonzero(new_run)
        group_runs = np.searchsorted(run_first, np.append(first, len(key))).astype(np.int64)
        r = tree.sphere_radius
        return cls(
            body_a=(uniq // nb).astype(np.int64),
            body_b=(uniq % nb).astype(np.int64),
            group_runs=group_runs,
            run_sphere=pi[run_first].astype(np.int64),
            run_other=bj[run_first].astype(np.int64),
            run_start=np.append(run_first, len(pi)).astype(np.int64),
            j=pj.astype(np.int64).copy(),
            off=-(r[pi] + r[pj]),
        )

    def group_levers(self, checker: object, tree: PackedTree, lever: np.ndarray) -> np.ndarray:
        """[G, J] each body pair's largest relative lever over its sphere pairs: a pair's
        distance changes only through the joints that move one sphere and not the other, by
        at most that sphere's lever (lever [J, S], `sphere_lever_arms`)."""
        nb, J = len(tree.parent), lever.shape[0]
        out = np.zeros((len(self.body_a), J))
        if not checker.self_collision or not len(self.body_a):  # type: ignore[attr-defined]
            return out
        pairs = checker.self_pairs.cpu().numpy().astype(np.int64).reshape(-1, 2)  # type: ignore[attr-defined]
        i, j = pairs[:, 0], pairs[:, 1]
        moves = lever > 0
        only_i, only_j = moves[:, i] & ~moves[:, j], moves[:, j] & ~moves[:, i]
        rel = np.where(only_i, lever[:, i], 0.0) + np.where(only_j, lever[:, j], 0.0)  # [J, P]
        bi, bj = tree.sphere_body[i], tree.sphere_body[j]
        group = np.searchsorted(self.body_a * nb + self.body_b, np.minimum(bi, bj) * nb + np.maximum(bi, bj))
        np.maximum.at(out, group, rel.T)
        return out

    @property
    def kernel_args(self) -> tuple:  # type: ignore[type-arg]
        return (
            self.body_a, self.body_b, self.group_runs, self.run_sphere, self.run_other, self.run_start,
            self.j, self.off,
        )  # fmt: skip


@dataclass(frozen=True)
class FusedChecker:
    """The compiled verdicts of one `CollisionChecker` (its world, margin and rules)."""

    tree: PackedTree
    world: PackedWorld
    pairs: PackedPairs
    margin: float
    lever: np.ndarray  # [J, S] the spheres' lever arms (`sphere_lever_arms`)
    pair_lever: np.ndarray  # [G, J] each body pair's largest relative lever

    @classmethod
    def from_checker(cls, checker: object) -> FusedChecker:
        tree = checker.core.packed  # type: ignore[attr-defined]
        lever = np.ascontiguousarray(checker._lever_np, dtype=np.float64)  # type: ignore[attr-defined]

        def make() -> tuple[PackedPairs, np.ndarray]:
            pairs = PackedPairs.from_checker(checker, tree)
            return pairs, pairs.group_levers(checker, tree, lever)

        pairs, pair_lever = per_robot(
            checker.robot,  # type: ignore[attr-defined]
            ("packed_pairs", checker.self_collision),  # type: ignore[attr-defined]
            make,
        )
        return cls(
            tree,
            PackedWorld.from_checker(checker, tree, None),
            pairs,
            float(checker.margin),  # type: ignore[attr-defined]
            lever,
            pair_lever,
        )

    def _args(self) -> tuple:  # type: ignore[type-arg]
        t, w, pr = self.tree, self.world, self.pairs
        return (
            t.parent, t.R_local, t.p_local, t.joint_col, t.q0, t.axis, t.anchor,
            t.sphere_body, t.sphere_local, t.sphere_radius,
            w.box_c, w.box_R, w.box_h, w.obj_c, w.obj_r, w.obj_bc, w.obj_br, w.obj_checked, w.obj_equal, w.grid_f, w.grid_i,
            w.body_center, w.body_radius, w.body_sph_start, w.body_sph,
            *pr.kernel_args, self.margin,
        )  # fmt: skip

    def without_margin(self) -> FusedChecker:
        """The same checker with margin 0 (the robot's own spheres against the world)."""
        return dataclasses.replace(self, margin=0.0)

    def in_collision(self, q: np.ndarray) -> np.ndarray:
        """q [B, J] -> bool [B]."""
        q = np.ascontiguousarray(q, dtype=np.float64)
        out = np.zeros(q.shape[0], dtype=np.bool_)
        if len(q) > _SERIAL_BELOW:
            verdicts(q, *self._args(), out)  # type: ignore[call-arg]
        elif len(q):  # a thread pool's start costs more than a few states
            verdicts_serial(q, *self._args(), out)  # type: ignore[call-arg]
        return out

    def clear_prefix(
        self, qs: np.ndarray, clearance: float, lever: np.ndarray, max_split: int = 1
    ) -> np.ndarray:
        """qs [B, T, J] -> int [B] (`CollisionChecker.clear_prefix`; lever [J, S] its arms;
        ``max_split``: see `clear_prefix_kernel`)."""
        qs = np.ascontiguousarray(qs, dtype=np.float64)
        out = np.zeros(qs.shape[0], dtype=np.int64)
        t, w = self.tree, self.world
        if len(qs):
            clear_prefix_kernel(
                qs, float(clearance), np.ascontiguousarray(lever, dtype=np.float64), int(max_split),
                t.parent, t.R_local, t.p_local, t.joint_col, t.q0, t.axis, t.anchor,
                t.sphere_body, t.sphere_local, t.sphere_radius,
                w.box_c, w.box_R, w.box_h, w.obj_c, w.obj_r, w.obj_bc, w.obj_br, w.obj_checked,
                self.margin, out,
            )  # fmt: skip
        return out

    def in_collision_path(
        self, qs: np.ndarray, substeps: int, resolution: float, world_clearance: np.ndarray | None = None
    ) -> np.ndarray:
        """qs [B, T, J] -> bool [B] (the dense path of `CollisionChecker.in_collision_path`,
        segments certified by their end clearances: `collision.certified`).
        ``world_clearance`` [B, T, S]: the waypoints' per-sphere world clearances where the
        caller has them (margin included; exact below 0, lower bounds elsewhere)."""
        from fpte.planning.collision.certified import CUT_M, certified_path_verdicts, sweep_tables

        qs = np.ascontiguousarray(qs, dtype=np.float64)
        out = np.zeros(qs.shape[0], dtype=np.bool_)
        S = len(self.tree.sphere_body)
        if world_clearance is None:
            dw = np.zeros((0, 0, 0), dtype=np.float32)
        else:
            dw = np.ascontiguousarray(world_clearance, dtype=np.float32)
            if dw.shape != qs.shape[:2] + (S,):
                raise ShapeError(f"world_clearance: expected shape {qs.shape[:2] + (S,)}, got {dw.shape}")
        if len(qs):
            certified_path_verdicts(  # type: ignore[call-arg]
                qs,
                int(substeps),
                float(resolution),
                self.lever,
                *sweep_tables(self.lever, self.pair_lever),
                CUT_M,
                dw,
                *self._args(),
                out,
            )
        return out

    def in_collision_path_dense(self, qs: np.ndarray, substeps: int, resolution: float) -> np.ndarray:
        """`in_collision_path` testing every sample in full (no certified segments): the
        reference the certified check is tested against."""
        qs = np.ascontiguousarray(qs, dtype=np.float64)
        out = np.zeros(qs.shape[0], dtype=np.bool_)
        if len(qs):
            path_verdicts(qs, int(substeps), float(resolution), *self._args(), out)  # type: ignore[call-arg]
        return out


@njit(cache=True)
def _collides(  # type: ignore[no-untyped-def]
    q, parent, R_local, p_local, joint_col, q0, axis, anchor, sphere_body, sphere_local, sphere_radius,
    box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
    body_center, body_radius, body_sph_start, body_sph,
    pa, pb, grun, rsph, roth, rstart, pj, poff, margin, R, p, x, cb,
):  # fmt: skip
    """Whether configuration q [J] hits the world or itself (R, p, x, cb: scratch)."""
    body_frames(q, parent, R_local, p_local, joint_col, q0, axis, anchor, R, p)
    sphere_centers(R, p, sphere_body, sphere_local, x)
    nb, nbox, nobj = parent.shape[0], box_c.shape[0], obj_c.shape[0]
    for b in range(nb):
        if body_radius[b] < 0:
            continue
        for i in range(3):
            cb[b, i] = (
                p[b, i]
                + R[b, i, 0] * body_center[b, 0]
                + R[b, i, 1] * body_center[b, 1]
                + R[b, i, 2] * body_center[b, 2]
            )
    for b in range(nb):
        rb = body_radius[b]
        if rb < 0:
            continue
        for i in range(nbox):
            if box_signed(cb[b, 0], cb[b, 1], cb[b, 2], box_c, box_R, box_h, i) - rb >= margin:
                continue
            for k in range(body_sph_start[b], body_sph_start[b + 1]):
                s = body_sph[k]
                if box_signed(x[s, 0], x[s, 1], x[s, 2], box_c, box_R, box_h, i) - sphere_radius[s] < margin:
                    return True
        if nobj == 0:
            continue
        dx, dy, dz = cb[b, 0] - obj_bc[0], cb[b, 1] - obj_bc[1], cb[b, 2] - obj_bc[2]
        if np.sqrt(dx * dx + dy * dy + dz * dz) - obj_br - rb >= margin:
            continue
        for k in range(body_sph_start[b], body_sph_start[b + 1]):
            s = body_sph[k]
            if not obj_checked[s]:
                continue
            rs = sphere_radius[s]
            dx, dy, dz = x[s, 0] - obj_bc[0], x[s, 1] - obj_bc[1], x[s, 2] - obj_bc[2]
            if np.sqrt(dx * dx + dy * dy + dz * dz) - obj_br - rs >= margin:
                continue
            if cell_lower_bound(x[s, 0], x[s, 1], x[s, 2], grid_f, grid_i) - rs >= margin:
                continue
            # a hit iff the nearest object sphere is within the margin: the grid cell's
            # candidates hold the nearest (exact, `fpte.planning.object_grid`)
            first, end, listed = candidate_range(x[s, 0], x[s, 1], x[s, 2], grid_f, grid_i, nobj)
            if obj_equal:  # hit iff |x - c|^2 < (r_o + r_s + margin)^2 (when that sum is > 0)
                lim = obj_r[0] + rs + margin
                lim2 = lim * lim if lim > 0.0 else -1.0
                for t in range(first, end):
                    o = grid_i[t] if listed else t
                    ex, ey, ez = x[s, 0] - obj_c[o, 0], x[s, 1] - obj_c[o, 1], x[s, 2] - obj_c[o, 2]
                    if ex * ex + ey * ey + ez * ez < lim2:
                        return True
                continue
            for t in range(first, end):
                o = grid_i[t] if listed else t
                ex, ey, ez = x[s, 0] - obj_c[o, 0], x[s, 1] - obj_c[o, 1], x[s, 2] - obj_c[o, 2]
                if np.sqrt(ex * ex + ey * ey + ez * ez) - obj_r[o] - rs < margin:
                    return True
    for g in range(pa.shape[0]):
        a, b = pa[g], pb[g]
        dx, dy, dz = cb[a, 0] - cb[b, 0], cb[a, 1] - cb[b, 1], cb[a, 2] - cb[b, 2]
        if np.sqrt(dx * dx + dy * dy + dz * dz) - body_radius[a] - body_radius[b] >= 0.0:
            continue
        for u in range(grun[g], grun[g + 1]):
            i, ob = rsph[u], roth[u]
            dx, dy, dz = x[i, 0] - cb[ob, 0], x[i, 1] - cb[ob, 1], x[i, 2] - cb[ob, 2]
            if np.sqrt(dx * dx + dy * dy + dz * dz) - sphere_radius[i] - body_radius[ob] >= 0.0:
                continue  # sphere i is clear of every sphere of the other body
            for k in range(rstart[u], rstart[u + 1]):
                j = pj[k]
                ex, ey, ez = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2]
                if np.sqrt(ex * ex + ey * ey + ez * ez) + poff[k] < 0.0:
                    return True
    return False


@njit(cache=True, parallel=True)
def verdicts(  # type: ignore[no-untyped-def]
    qs, parent, R_local, p_local, joint_col, q0, axis, anchor, sphere_body, sphere_local, sphere_radius,
    box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
    body_center, body_radius, body_sph_start, body_sph,
    pa, pb, grun, rsph, roth, rstart, pj, poff, margin, out,
):  # fmt: skip
    """out [B] = whether each configuration qs [B, J] collides."""
    nb, S = parent.shape[0], sphere_body.shape[0]
    for k in prange(qs.shape[0]):
        R = np.empty((nb, 3, 3))
        p = np.empty((nb, 3))
        x = np.empty((S, 3))
        cb = np.empty((nb, 3))
        out[k] = _collides(
            qs[k], parent, R_local, p_local, joint_col, q0, axis, anchor, sphere_body, sphere_local,
            sphere_radius, box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
            body_center, body_radius, body_sph_start, body_sph, pa, pb, grun, rsph, roth, rstart, pj, poff, margin,
            R, p, x, cb,
        )  # fmt: skip


@njit(cache=True)
def verdicts_serial(  # type: ignore[no-untyped-def]
    qs, parent, R_local, p_local, joint_col, q0, axis, anchor, sphere_body, sphere_local, sphere_radius,
    box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
    body_center, body_radius, body_sph_start, body_sph,
    pa, pb, grun, rsph, roth, rstart, pj, poff, margin, out,
):  # fmt: skip
    """`verdicts` in the calling thread: for a sampling planner's one state at a time."""
    nb, S = parent.shape[0], sphere_body.shape[0]
    R = np.empty((nb, 3, 3))
    p = np.empty((nb, 3))
    x = np.empty((S, 3))
    cb = np.empty((nb, 3))
    for k in range(qs.shape[0]):
        out[k] = _collides(
            qs[k], parent, R_local, p_local, joint_col, q0, axis, anchor, sphere_body, sphere_local,
            sphere_radius, box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
            body_center, body_radius, body_sph_start, body_sph, pa, pb, grun, rsph, roth, rstart, pj, poff, margin,
            R, p, x, cb,
        )  # fmt: skip


@njit(cache=True, parallel=True)
def path_verdicts(  # type: ignore[no-untyped-def]
    qs, substeps, resolution,
    parent, R_local, p_local, joint_col, q0, axis, anchor, sphere_body, sphere_local, sphere_radius,
    box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
    body_center, body_radius, body_sph_start, body_sph,
    pa, pb, grun, rsph, roth, rstart, pj, poff, margin, out,
):  # fmt: skip
    """out [B] = whether each path qs [B, T, J] collides at a waypoint (a repeated one is
    checked once) or at one of the ``substeps - 1`` samples inside a segment that moves some
    joint by more than ``resolution``."""
    B, T, J = qs.shape
    nb, S = parent.shape[0], sphere_body.shape[0]
    for k in prange(B):
        R = np.empty((nb, 3, 3))
        p = np.empty((nb, 3))
        x = np.empty((S, 3))
        cb = np.empty((nb, 3))
        qi = np.empty(J)
        hit = False
        for t in range(T):  # the waypoints first: most colliding paths hit at one
            if t > 0 and repeats_previous(qs, k, t):
                continue
            if _collides(
                qs[k, t], parent, R_local, p_local, joint_col, q0, axis, anchor, sphere_body, sphere_local,
                sphere_radius, box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
                body_center, body_radius, body_sph_start, body_sph, pa, pb, grun, rsph, roth, rstart, pj, poff, margin,
                R, p, x, cb,
            ):  # fmt: skip
                hit = True
                break
        if not hit and substeps > 1:
            for t in range(T - 1):
                if not step_exceeds(qs[k, t], qs[k, t + 1], resolution):
                    continue
                for u in range(1, substeps):
                    w = u / substeps
                    for j in range(J):
                        qi[j] = qs[k, t, j] + w * (qs[k, t + 1, j] - qs[k, t, j])
                    if _collides(
                        qi, parent, R_local, p_local, joint_col, q0, axis, anchor, sphere_body, sphere_local,
                        sphere_radius, box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i,
                        body_center, body_radius, body_sph_start, body_sph, pa, pb, grun, rsph, roth, rstart, pj, poff,
                        margin, R, p, x, cb,
                    ):  # fmt: skip
                        hit = True
                        break
                if hit:
                    break
        out[k] = hit


# ---------------------------------------------------------------------- shared distance pieces
@njit(cache=True, inline="always")
def repeats_previous(qs, k, t):  # type: ignore[no-untyped-def]
    """Whether waypoint t of path k equals waypoint t - 1 in every joint (to 1e-12): a repeat
    the path checks skip."""
    for j in range(qs.shape[2]):
        if abs(qs[k, t, j] - qs[k, t - 1, j]) > 1e-12:
            return False
    return True


@njit(cache=True, inline="always")
def step_exceeds(qa, qb, resolution):  # type: ignore[no-untyped-def]
    """Whether any joint moves more than ``resolution`` between configurations qa and qb [J]."""
    for j in range(qa.shape[0]):
        if abs(qb[j] - qa[j]) > resolution:
            return True
    return False


@njit(cache=True, inline="always")
def body_centers(R, p, body_center, body_radius, cb):  # type: ignore[no-untyped-def]
    """Fill cb [nb, 3] with the world centres of the bodies' bounding spheres."""
    for b in range(body_radius.shape[0]):
        if body_radius[b] < 0:
            continue
        for i in range(3):
            cb[b, i] = (
                p[b, i]
                + R[b, i, 0] * body_center[b, 0]
                + R[b, i, 1] * body_center[b, 1]
                + R[b, i, 2] * body_center[b, 2]
            )


@njit(cache=True, inline="always")
def body_near_world(
    c0, c1, c2, rb, box_c, box_R, box_h, obj_bc, obj_br, n_obj, cutoff, box_ok, grid_f, grid_i
):  # type: ignore[no-untyped-def]
    """Which boxes (box_ok [Nb]) and whether the object come within ``cutoff`` of a body's
    bounding sphere (centre c, radius rb; the object by its bounding sphere and the grid
    cell of c, `fpte.planning.object_grid`): returns (any box near, object near)."""
    any_near = False
    for i in range(box_c.shape[0]):
        box_ok[i] = box_signed(c0, c1, c2, box_c, box_R, box_h, i) - rb < cutoff
        any_near = any_near or box_ok[i]
    obj_near = False
    if n_obj > 0:
        dx, dy, dz = c0 - obj_bc[0], c1 - obj_bc[1], c2 - obj_bc[2]
        obj_near = np.sqrt(dx * dx + dy * dy + dz * dz) - obj_br - rb < cutoff
        obj_near = obj_near and cell_lower_bound(c0, c1, c2, grid_f, grid_i) - rb < cutoff
    return any_near, obj_near


@njit(cache=True, inline="always")
def sphere_world(
    x0,
    x1,
    x2,
    rs,
    checked,
    box_c,
    box_R,
    box_h,
    box_ok,
    obj_c,
    obj_r,
    obj_bc,
    obj_br,
    obj_near,
    reach,
    obj_equal,
    grid_f,
    grid_i,
):  # type: ignore[no-untyped-def]
    """Signed distance (no margin) of one robot sphere (centre x, radius rs) to the nearest
    near box or object sphere, and the outward normal: exact below ``reach``; 1e3 and +z
    where nothing was near (`world_distances` semantics)."""
    d, n0, n1, n2 = 1e3, 0.0, 0.0, 1.0
    for i in range(box_c.shape[0]):
        if box_ok[i]:
            db, w0, w1, w2 = box_point(x0, x1, x2, box_c, box_R, box_h, i)
            if db - rs < d:
                d, n0, n1, n2 = db - rs, w0, w1, w2
    if obj_near and checked:
        dx, dy, dz = x0 - obj_bc[0], x1 - obj_bc[1], x2 - obj_bc[2]
        dist_b = max(np.sqrt(dx * dx + dy * dy + dz * dz), 1e-9)
        d_obj = dist_b - obj_br - rs
        o0, o1, o2 = dx / dist_b, dy / dist_b, dz / dist_b
        if d_obj < reach:  # the cell's lower bound may already put the object beyond reach
            d_obj = max(d_obj, cell_lower_bound(x0, x1, x2, grid_f, grid_i) - rs)
        if d_obj < reach:
            best, io = 1e30, 0
            # the nearest is among the grid cell's candidates (`fpte.planning.object_grid`)
            first, end, listed = candidate_range(x0, x1, x2, grid_f, grid_i, obj_c.shape[0])
            if obj_equal:  # one radius: the nearest centre, without a square root per sphere
                for t in range(first, end):
                    o = grid_i[t] if listed else t
                    ex, ey, ez = x0 - obj_c[o, 0], x1 - obj_c[o, 1], x2 - obj_c[o, 2]
                    g = ex * ex + ey * ey + ez * ez
                    if g < best:
                        best, io = g, o
            else:
                for t in range(first, end):
                    o = grid_i[t] if listed else t
                    ex, ey, ez = x0 - obj_c[o, 0], x1 - obj_c[o, 1], x2 - obj_c[o, 2]
                    g = np.sqrt(ex * ex + ey * ey + ez * ez) - obj_r[o]
                    if g < best:
                        best, io = g, o
            ex, ey, ez = x0 - obj_c[io, 0], x1 - obj_c[io, 1], x2 - obj_c[io, 2]
            dist = max(np.sqrt(ex * ex + ey * ey + ez * ez), 1e-9)
            d_obj = dist - obj_r[io] - rs
            o0, o1, o2 = ex / dist, ey / dist, ez / dist
        if d_obj < d:
            d, n0, n1, n2 = d_obj, o0, o1, o2
    return d, n0, n1, n2


@njit(cache=True, inline="always")
def nearest_partner(
    i, x, cb, body_radius, sphere_radius, arm, arm_seg_start, seg_body, seg_start, seg_sph, seg_off, cut
):  # type: ignore[no-untyped-def]
    """Arm sphere ``arm[i]``'s nearest allowed partner at sphere centres x [S, 3]: (signed
    distance, partner index or -1). Exact below ``cut``; partner bodies whose bound is
    beyond ``cut`` or beyond the nearest found so far are skipped."""
    sa = arm[i]
    ra = sphere_radius[sa]
    xa0, xa1, xa2 = x[sa, 0], x[sa, 1], x[sa, 2]
    best, partner = np.inf, -1
    for g in range(arm_seg_start[i], arm_seg_start[i + 1]):
        bb = seg_body[g]
        dx, dy, dz = xa0 - cb[bb, 0], xa1 - cb[bb, 1], xa2 - cb[bb, 2]
        bound = np.sqrt(dx * dx + dy * dy + dz * dz) - body_radius[bb] - ra
        if bound >= cut or bound >= best:
            continue
        for k in range(seg_start[g], seg_start[g + 1]):
            sb = seg_sph[k]
            ex, ey, ez = xa0 - x[sb, 0], xa1 - x[sb, 1], xa2 - x[sb, 2]
            v = np.sqrt(ex * ex + ey * ey + ez * ez) + seg_off[k]
            if v < best:
                best, partner = v, sb
    return best, partner


@njit(cache=True, inline="always")
def arm_run_near(r, cb, body_radius, body, run_partner_start, run_partner, cut):  # type: ignore[no-untyped-def]
    """Whether some partner body of arm-sphere run r (its spheres on ``body``; `PackedWorld`)
    comes within ``cut`` of it by the bodies' bounds. Where none does, every sphere of the run
    is farther than ``cut`` from every partner (a sphere lies within its body's bound), so
    `nearest_partner` would skip all of its segments and find none."""
    ra = body_radius[body]
    for u in range(run_partner_start[r], run_partner_start[r + 1]):
        bb = run_partner[u]
        dx, dy, dz = cb[body, 0] - cb[bb, 0], cb[body, 1] - cb[bb, 1], cb[body, 2] - cb[bb, 2]
        if np.sqrt(dx * dx + dy * dy + dz * dz) - ra - body_radius[bb] < cut:
            return True
    return False


@njit(cache=True)
def _held_clearances(  # type: ignore[no-untyped-def]
    q, parent, R_local, p_local, joint_col, q0, axis, anchor, sphere_body, sphere_local, sphere_radius,
    box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, margin, hold, R, p, x, out,
):  # fmt: skip
    """out [S] = each sphere's prefiltered world distance at q, margin included, minus ``hold``
    [S] (its clearance, or its start distance where that is smaller); returns min over S."""
    body_frames(q, parent, R_local, p_local, joint_col, q0, axis, anchor, R, p)
    sphere_centers(R, p, sphere_body, sphere_local, x)
    lo = np.inf
    for s in range(sphere_body.shape[0]):
        rs = sphere_radius[s]
        v = np.inf
        for i in range(box_c.shape[0]):
            v = min(v, box_signed(x[s, 0], x[s, 1], x[s, 2], box_c, box_R, box_h, i) - rs)
        if obj_c.shape[0] > 0 and obj_checked[s]:
            dx, dy, dz = x[s, 0] - obj_bc[0], x[s, 1] - obj_bc[1], x[s, 2] - obj_bc[2]
            ob = np.sqrt(dx * dx + dy * dy + dz * dz) - obj_br - rs
            if ob < margin:
                best = np.inf
                for o in range(obj_c.shape[0]):
                    ex, ey, ez = x[s, 0] - obj_c[o, 0], x[s, 1] - obj_c[o, 1], x[s, 2] - obj_c[o, 2]
                    best = min(best, np.sqrt(max(ex * ex + ey * ey + ez * ez, 1e-18)) - obj_r[o])
                ob = best - rs
            v = min(v, ob)
        out[s] = v - margin - hold[s]
        lo = min(lo, out[s])
    return lo


@njit(cache=True)
def clear_prefix_kernel(  # type: ignore[no-untyped-def]
    qs, clearance, lever, max_split,
    parent, R_local, p_local, joint_col, q0, axis, anchor, sphere_body, sphere_local, sphere_radius,
    box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, margin, out,
):  # fmt: skip
    """out [B] = `CollisionChecker.clear_prefix` of paths qs [B, T, J]: the last waypoint of the
    leading run that keeps ``clearance`` beyond the margin from the world (a sphere that starts
    closer is held to its start), waypoints and the segments between them. Distances as the
    checker's prefiltered ones: the object's exact only where a sphere comes within the margin
    of its bounding sphere, the bound elsewhere. Waypoints past the first failing one are not
    computed.

    A segment is certified when no sphere can move farther along it than its two end
    clearances add up to (``sum_j |dq_j| lever[j, s]``, the checker's rule). With ``max_split``
    > 1 a segment that this does not certify is cut into n <= max_split equal pieces (the
    fewest that could be: n >= the bound over the clearances), each piece's ends computed and
    each piece certified the same way (a piece sweeps at most 1/n of the bound): the same
    guarantee, met by the many segments the whole-segment bound is too loose for; and a sphere
    that does not move along a segment (bound 0) keeps its end clearance, so it passes too."""
    B, T, J = qs.shape
    nb, S = parent.shape[0], sphere_body.shape[0]
    R = np.empty((nb, 3, 3))
    p = np.empty((nb, 3))
    x = np.empty((S, 3))
    hold = np.empty(S)
    zero = np.zeros(S)
    prev = np.empty(S)
    cur = np.empty(S)
    a = np.empty(S)
    b = np.empty(S)
    sweep = np.empty(S)
    qi = np.empty(J)
    for k in range(B):
        _held_clearances(
            qs[k, 0], parent, R_local, p_local, joint_col, q0, axis, anchor, sphere_body, sphere_local,
            sphere_radius, box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, margin, zero,
            R, p, x, hold,
        )  # fmt: skip
        for s in range(S):
            d0 = hold[s]
            hold[s] = min(d0, clearance)
            prev[s] = d0 - hold[s]  # >= 0: the first waypoint always passes
        run = 1
        for t in range(1, T):
            lo = _held_clearances(
                qs[k, t], parent, R_local, p_local, joint_col, q0, axis, anchor, sphere_body, sphere_local,
                sphere_radius, box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, margin, hold,
                R, p, x, cur,
            )  # fmt: skip
            if lo < 0:
                break
            need = 1.0  # pieces the segment needs: max over spheres of bound / (end sum)
            for s in range(S):
                sw = 0.0
                for j in range(J):
                    sw += abs(qs[k, t, j] - qs[k, t - 1, j]) * lever[j, s]
                sweep[s] = sw
                if not (prev[s] + cur[s] > sw or (max_split > 1 and sw == 0.0)):  # a still sphere
                    tot = prev[s] + cur[s]
                    need = np.inf if tot <= 0 else max(need, np.floor(sw / tot) + 1.0)
            ok = need == 1.0
            if not ok and need <= max_split:
                n = int(need)
                ok = True
                for s in range(S):
                    a[s] = prev[s]
                for u in range(1, n + 1):
                    if u < n:
                        w = u / n
                        for j in range(J):
                            qi[j] = qs[k, t - 1, j] + w * (qs[k, t, j] - qs[k, t - 1, j])
                        lo = _held_clearances(
                            qi, parent, R_local, p_local, joint_col, q0, axis, anchor, sphere_body,
                            sphere_local, sphere_radius, box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br,
                            obj_checked, margin, hold, R, p, x, b,
                        )  # fmt: skip
                        if lo < 0:
                            ok = False
                            break
                    else:
                        for s in range(S):
                            b[s] = cur[s]
                    for s in range(S):
                        if not (a[s] + b[s] > sweep[s] / n or sweep[s] == 0.0):
                            ok = False
                            break
                    if not ok:
                        break
                    for s in range(S):
                        a[s] = b[s]
            if not ok:
                break
            run += 1
            for s in range(S):
                prev[s] = cur[s]
        out[k] = run - 1

"""The one inverse kinematics of fpte: batched Levenberg-Marquardt on a site's 6-D pose error.

`PoseIk` runs N seeds at once toward their goals (``goal [N]`` indexes ``Ts_goal [K, 4, 4]``):
each seed follows LM steps on the weighted error ``[dp; w * rv]`` of `pose_error` (position in
metres, rotation vector in radians times ``rotation_weight``), using the site Jacobian of a
`ChainView` (the palm w.r.t. the arm joints for every fpte caller), accepting a step when the
error drops (and lowering the damping) or rejecting it (and raising the damping), the step
scaled so that no joint moves more than ``step_limit`` and projected onto the joint limits.
A seed stops once within the stop tolerances, or when its damping explodes, or when it gains
less than 2 % over ``checkpoint_every`` iterations; snapshots of the seeds still descending
at each checkpoint come back as partial solutions.

Callers: `solve_palm_ik` (here: palm poses, random seeds, no collision checking) and
`fpte.planning.goal_ik.solve_goal_ik` (collision-aware seeding and selection for planners).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from fpte._validate import as_array
from fpte.robot.chain import ChainView
from fpte.robot.kinematics import BatchKinematics
from fpte.robot.rotations import pose_error

if TYPE_CHECKING:
    from fpte.robot.numba_ik import CompiledPalmIk


class PoseIk:
    """LM descent of chain-view site poses toward goals (see module doc).

    Args:
        view: a `ChainView` whose first site is the one to place; its variables are the joints
            that move (the palm view: the arm joints).
        Ts_goal: ``[K, 4, 4]`` goal poses in the view's frame.
        lo, hi: ``[J]`` joint limits of the robot's joint vector.
        position_tolerance, rotation_tolerance: accepted residual (m, rad, geodesic).
        stop_at_tolerance: stop a seed at the accepted residual; else refine to 1e-6 m / 1e-5 rad.
        compiled: the compiled descent of the same view (`fpte.robot.numba_ik`), used by
            `descend` and by `errors` without a Jacobian; None: numpy throughout. Only for
            the palm view in the world frame (checked).
    """

    _LAMBDA_MIN = 1e-8
    _LAMBDA_STUCK = 1e2  # a seed whose damping grows past this has stalled
    _STALL = 0.98  # error ratio over one checkpoint interval below which a seed goes on

    def __init__(
        self,
        view: ChainView,
        Ts_goal: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        *,
        iterations: int,
        damping: float,
        step_limit: float,
        rotation_weight: float,
        position_tolerance: float,
        rotation_tolerance: float,
        stop_at_tolerance: bool = True,
        checkpoint_every: int = 10,
        compiled: CompiledPalmIk | None = None,
    ) -> None:
        self.view, self.Tg = view, Ts_goal
        self.vars = view.joints
        self.lo, self.hi = lo[self.vars], hi[self.vars]
        self.iterations, self.damping, self.step_limit = iterations, damping, step_limit
        self.checkpoint_every = checkpoint_every
        rw = rotation_weight
        self.w = np.array([1.0, 1.0, 1.0, rw, rw, rw])
        self.pos_tol, self.rot_tol = float(position_tolerance), float(rotation_tolerance)
        if stop_at_tolerance:
            self.stop_pos, self.stop_rot = self.pos_tol, self.rot_tol
        else:
            self.stop_pos, self.stop_rot = min(self.pos_tol, 1e-6), min(self.rot_tol, 1e-5)
        self.jac: np.ndarray | None = None
        self.compiled = compiled
        if compiled is not None:
            if (
                not np.array_equal(compiled.palm_vars(), np.asarray(self.vars))
                or view.sites[:1] != (view.tree.robot.palm_site,)
                or view._frame is not None
            ):
                raise ValueError("PoseIk: the compiled descent serves the palm view only")
            self._Rg = np.ascontiguousarray(Ts_goal[:, :3, :3], dtype=np.float64)
            self._pg = np.ascontiguousarray(Ts_goal[:, :3, 3], dtype=np.float64)

    def errors(
        self, q: np.ndarray, goal: np.ndarray, jacobian: bool
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position error [N], rotation error [N], weighted 6-D error [N, 6]) of q [N, J]
        toward goals ``goal [N]``; caches the site Jacobian [N, 6, n_vars] in ``self.jac``."""
        if self.compiled is not None and not jacobian:
            return self._errors_compiled(q, goal)
        fr = self.view.forward(q, jacobian=jacobian)
        self.jac = None if fr.jac is None else fr.jac[:, 0]
        dp, rv = pose_error(fr.Ts[:, 0], self.Tg[goal])
        return np.linalg.norm(dp, axis=1), np.linalg.norm(rv, axis=1), np.concatenate([dp, rv], 1) * self.w

    def _errors_compiled(self, q: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        from fpte.robot.numba_ik import palm_errors

        assert self.compiled is not None
        qf = np.ascontiguousarray(self.view._full_q(q), dtype=np.float64)
        N = qf.shape[0]
        pe, re, e = np.empty(N), np.empty(N), np.empty((N, 6))
        palm_errors(qf, np.ascontiguousarray(goal, dtype=np.int64), self._Rg, self._pg,
                    *self.compiled.args, self.w, pe, re, e)  # fmt: skip
        self.jac = None
        return pe, re, e

    def _descend_compiled(self, q: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        from fpte.robot.numba_ik import lm_descend

        assert self.compiled is not None
        q_in = np.ascontiguousarray(q, dtype=np.float64)
        N, J = q_in.shape
        n_ck = self.iterations // self.checkpoint_every
        q_out = np.empty_like(q_in)
        snap_q = np.empty((N, n_ck, J))
        snap_on = np.zeros((N, n_ck), dtype=np.bool_)
        lm_descend(
            q_in, np.ascontiguousarray(goal, dtype=np.int64), self._Rg, self._pg, *self.compiled.args,
            self.w, np.asarray(self.vars, dtype=np.int64), np.ascontiguousarray(self.lo, dtype=np.float64),
            np.ascontiguousarray(self.hi, dtype=np.float64), int(self.iterations), float(self.damping),
            float(self.step_limit), float(self.stop_pos), float(self.stop_rot), int(self.checkpoint_every),
            self._LAMBDA_MIN, self._LAMBDA_STUCK, self._STALL, q_out, snap_q, snap_on,
        )  # fmt: skip
        # the snapshots in the numpy descent's order: checkpoint by checkpoint, seeds ascending
        ck, k = np.nonzero(snap_on.T)
        return q_out, np.asarray(goal)[k], snap_q[k, ck]

    def converged_of(self, pe: np.ndarray, re: np.ndarray) -> np.ndarray:
        return (pe <= self.pos_tol) & (re <= self.rot_tol)

    def descend(self, q: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Levenberg-Marquardt from seeds q [N, J] toward goals goal [N].

        Returns the final q [N, J] and snapshots (goal [M], q [M, J]) of the seeds still
        descending every ``checkpoint_every`` iterations: partial solutions on the way."""
        if self.compiled is not None:
            return self._descend_compiled(q, goal)
        V = self.vars
        q = q.copy()
        N = q.shape[0]
        pe, re, e = self.errors(q, goal, jacobian=True)
        assert self.jac is not None
        jac = self.jac * self.w[None, :, None]
        err = np.linalg.norm(e, axis=1)
        lam = np.full(N, self.damping)
        active = ~((pe <= self.stop_pos) & (re <= self.stop_rot))
        eye6 = np.eye(6)
        err_mark = err.copy()
        snaps_g: list[np.ndarray] = []
        snaps_q: list[np.ndarray] = []
        for it in range(self.iterations):
            a = np.flatnonzero(active)
            if a.size == 0:
                break
            Ja = jac[a]
            JJt = Ja @ np.swapaxes(Ja, 1, 2) + lam[a, None, None] * eye6
            dq = np.einsum("bji,bj->bi", Ja, np.linalg.solve(JJt, e[a][..., None])[..., 0])
            big = np.abs(dq).max(axis=1)
            dq *= np.minimum(1.0, self.step_limit / np.maximum(big, 1e-12))[:, None]
            q_try = q[a].copy()
            q_try[:, V] = np.clip(q_try[:, V] + dq, self.lo, self.hi)
            pe_t, re_t, e_t = self.errors(q_try, goal[a], jacobian=True)
            assert self.jac is not None
            err_t = np.linalg.norm(e_t, axis=1)
            better = err_t < err[a]
            b = a[better]
            q[b], e[b], err[b] = q_try[better], e_t[better], err_t[better]
            jac[b] = self.jac[better] * self.w[None, :, None]
            lam[b] = np.maximum(lam[b] / 3.0, self._LAMBDA_MIN)
            worse = a[~better]
            lam[worse] *= 4.0
            done = (pe_t[better] <= self.stop_pos) & (re_t[better] <= self.stop_rot)
            active[b[done]] = False
            active[worse[lam[worse] > self._LAMBDA_STUCK]] = False
            if (it + 1) % self.checkpoint_every == 0:
                # a seed that gained less than 2 % in a checkpoint interval has stalled
                active &= err < self._STALL * err_mark
                err_mark = err.copy()
                s = np.flatnonzero(active)
                snaps_g.append(goal[s])
                snaps_q.append(q[s].copy())
        J = q.shape[1]
        sg = np.concatenate(snaps_g) if snaps_g else np.zeros(0, int)
        sq = np.concatenate(snaps_q) if snaps_q else np.zeros((0, J))
        return q, sg, sq


# ------------------------------------------------------------------------------ palm IK
@dataclass(frozen=True)
class IkConfig:
    """Knobs of :func:`solve_palm_ik`."""

    iterations: int = 60
    damping: float = 0.05  # initial LM damping is damping**2 (added to J J^T)
    step_limit: float = 0.3  # rad: largest joint change per iteration (the step is scaled)
    rotation_weight: float = 0.3  # metres per radian in the error norm
    seeds: int = 8
    position_tolerance: float = 1e-3
    rotation_tolerance: float = np.deg2rad(1.0)
    seed: int = 0


@dataclass(frozen=True)
class IkResult:
    qs: np.ndarray  # [K, J] best solution per goal (hand joints as given)
    position_error: np.ndarray  # [K] m
    rotation_error: np.ndarray  # [K] rad (geodesic)
    converged: np.ndarray  # [K] bool


def solve_palm_ik(
    kin: BatchKinematics,
    Ts_world_palm_goal: np.ndarray,
    thetas_hand: np.ndarray,
    cfg: IkConfig | None = None,
    q_seed: np.ndarray | None = None,
) -> IkResult:
    """Arm joints putting the palm at each of K goal poses, from ``cfg.seeds`` starts per goal,
    with the hand joints held at ``thetas_hand [K, H]`` (no collision checking: see
    `fpte.planning.goal_ik.solve_goal_ik` for that).

    Seeds: ``q_seed`` (if given, [J] or [K, J]) plus uniform random arm configurations within
    90 % of the limits; each is refined past the tolerances. Among converged seeds the one
    closest to ``q_seed`` wins (a short joint motion), else the least weighted error.
    """
    cfg = cfg or IkConfig()
    robot = kin.robot
    A, J = robot.n_arm, robot.n_joints
    Tg = as_array(Ts_world_palm_goal, (None, 4, 4), "Ts_world_palm_goal")
    K = Tg.shape[0]
    th = as_array(thetas_hand, (K, robot.n_hand), "thetas_hand")
    lo, hi = robot.joint_limits
    rng = np.random.default_rng(cfg.seed)
    S = max(1, cfg.seeds)
    q = np.empty((K, S, J))
    q[:, :, :A] = rng.uniform(lo[:A] * 0.9, hi[:A] * 0.9, size=(K, S, A))
    if q_seed is not None:
        q[:, 0, :A] = np.broadcast_to(np.asarray(q_seed, dtype=float)[..., :A], (K, A))
    q[:, :, A:] = th[:, None, :]
    goal = np.repeat(np.arange(K), S)
    solver = PoseIk(
        kin.chain.palm(),
        Tg,
        lo,
        hi,
        iterations=cfg.iterations,
        damping=cfg.damping**2,
        step_limit=cfg.step_limit,
        rotation_weight=cfg.rotation_weight,
        position_tolerance=cfg.position_tolerance,
        rotation_tolerance=cfg.rotation_tolerance,
        stop_at_tolerance=False,
    )
    qf, _, _ = solver.descend(q.reshape(K * S, J), goal)
    pe, re, _ = solver.errors(qf, goal, jacobian=False)
    pe, re = pe.reshape(K, S), re.reshape(K, S)
    qf = qf.reshape(K, S, J)
    ok = solver.converged_of(pe, re)
    score = pe + cfg.rotation_weight * re
    if q_seed is not None:
        seed_a = np.asarray(q_seed, dtype=float)[..., :A]
        if seed_a.ndim == 2:  # one seed per goal [K, J]
            seed_a = seed_a[:, None, :]
        dist = np.linalg.norm(qf[:, :, :A] - seed_a, axis=-1)
        score = np.where(ok, dist - 1e3, score)
    best = np.argmin(score, axis=1)
    idx = np.arange(K)
    pe_b, re_b = pe[idx, best], re[idx, best]
    return IkResult(
        qs=qf[idx, best],
        position_error=pe_b,
        rotation_error=re_b,
        converged=solver.converged_of(pe_b, re_b),
    )

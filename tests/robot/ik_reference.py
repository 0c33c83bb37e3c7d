"""The numpy Levenberg-Marquardt descent fpte's palm IK was written as: the test oracle of the
compiled descent (`fpte.robot.ik.PoseIk`), which must take the same steps to float rounding."""

from __future__ import annotations

import numpy as np

from fpte.robot.chain import ChainView
from fpte.robot.rotations import pose_error


class ReferencePoseIk:
    """The numpy LM descent of a chain view's first site toward goals: the oracle of
    `fpte.robot.ik.PoseIk` (the compiled descent), step for step.

    Args:
        view: a `ChainView` whose first site is the one to place; its variables are the joints
            that move (the palm view: the arm joints).
        Ts_goal: ``[K, 4, 4]`` goal poses in the view's frame.
        lo, hi: ``[J]`` joint limits of the robot's joint vector.
        position_tolerance, rotation_tolerance: accepted residual (m, rad, geodesic).
        stop_at_tolerance: stop a seed at the accepted residual; else refine to 1e-6 m / 1e-5 rad.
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

    def errors(
        self, q: np.ndarray, goal: np.ndarray, jacobian: bool
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position error [N], rotation error [N], weighted 6-D error [N, 6]) of q [N, J]
        toward goals ``goal [N]``; caches the site Jacobian [N, 6, n_vars] in ``self.jac``."""
        fr = self.view.forward(q, jacobian=jacobian)
        self.jac = None if fr.jac is None else fr.jac[:, 0]
        dp, rv = pose_error(fr.Ts[:, 0], self.Tg[goal])
        return np.linalg.norm(dp, axis=1), np.linalg.norm(rv, axis=1), np.concatenate([dp, rv], 1) * self.w

    def converged_of(self, pe: np.ndarray, re: np.ndarray) -> np.ndarray:
        return (pe <= self.pos_tol) & (re <= self.rot_tol)

    def descend(self, q: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Levenberg-Marquardt from seeds q [N, J] toward goals goal [N].

        Returns the final q [N, J] and snapshots (goal [M], q [M, J]) of the seeds still
        descending every ``checkpoint_every`` iterations: partial solutions on the way."""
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

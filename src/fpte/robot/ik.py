"""The one inverse kinematics of fpte: batched Levenberg-Marquardt on the palm's 6-D pose error.

`PoseIk` runs N seeds at once toward their goals (``goal [N]`` indexes ``Ts_goal [K, 4, 4]``):
each seed follows LM steps on the weighted error ``[dp; w * rv]`` (world-frame position error
in metres, the rotation vector of ``R_goal R_palm^T`` in radians times ``rotation_weight``),
with the palm's analytic Jacobian w.r.t. the joints that move it (the arm), accepting a step
when the error drops (and lowering the damping) or rejecting it (and raising the damping),
the step scaled so that no joint moves more than ``step_limit`` and projected onto the joint
limits. A seed stops once within the stop tolerances, or when its damping explodes, or when
it gains less than 2 % over ``checkpoint_every`` iterations; snapshots of the seeds still
descending at each checkpoint come back as partial solutions.

The descent is compiled (`fpte.robot.numba_ik`, every seed in a loop of its own) on the robot
core's packed tree (`RobotCore.palm_ik`); its numpy oracle is ``tests/robot/ik_reference.py``.

Callers: `solve_palm_ik` (here: palm poses, random seeds, no collision checking) and
`fpte.planning.goal_ik.solve_goal_ik` (collision-aware seeding and selection for planners).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from fpte._validate import as_array
from fpte.robot.numba_ik import CompiledPalmIk, lm_descend, palm_errors
from fpte.robot.robot_model import RobotModel


class PalmIkSource(Protocol):
    """What the IK needs of a robot's kinematics: a `RobotCore` or a `BatchKinematics`."""

    @property
    def robot(self) -> RobotModel: ...

    @property
    def palm_ik(self) -> CompiledPalmIk: ...


class PoseIk:
    """LM descent of the palm pose toward goals, compiled (see module doc).

    Args:
        palm_ik: the compiled palm IK of the robot with its base placed (`RobotCore.palm_ik`).
        Ts_goal: ``[K, 4, 4]`` goal palm poses in the world frame.
        lo, hi: ``[J]`` joint limits of the robot's joint vector.
        position_tolerance, rotation_tolerance: accepted residual (m, rad, geodesic).
        stop_at_tolerance: stop a seed at the accepted residual; else refine to 1e-6 m / 1e-5 rad.
    """

    _LAMBDA_MIN = 1e-8
    _LAMBDA_STUCK = 1e2  # a seed whose damping grows past this has stalled
    _STALL = 0.98  # error ratio over one checkpoint interval below which a seed goes on

    def __init__(
        self,
        palm_ik: CompiledPalmIk,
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
        self.ik, self.Tg = palm_ik, Ts_goal
        self.vars = palm_ik.palm_vars()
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
        self._Rg = np.ascontiguousarray(Ts_goal[:, :3, :3], dtype=np.float64)
        self._pg = np.ascontiguousarray(Ts_goal[:, :3, 3], dtype=np.float64)

    def errors(self, q: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position error [N], rotation error [N], weighted 6-D error [N, 6]) of q [N, J]
        toward goals ``goal [N]``."""
        qf = np.ascontiguousarray(q, dtype=np.float64)
        N = qf.shape[0]
        pe, re, e = np.empty(N), np.empty(N), np.empty((N, 6))
        palm_errors(qf, np.ascontiguousarray(goal, dtype=np.int64), self._Rg, self._pg,
                    *self.ik.args, self.w, pe, re, e)  # fmt: skip
        return pe, re, e

    def converged_of(self, pe: np.ndarray, re: np.ndarray) -> np.ndarray:
        return (pe <= self.pos_tol) & (re <= self.rot_tol)

    def descend(self, q: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Levenberg-Marquardt from seeds q [N, J] toward goals goal [N].

        Returns the final q [N, J] and snapshots (goal [M], q [M, J]) of the seeds still
        descending every ``checkpoint_every`` iterations: partial solutions on the way
        (checkpoint by checkpoint, seeds ascending)."""
        q_in = np.ascontiguousarray(q, dtype=np.float64)
        N, J = q_in.shape
        n_ck = self.iterations // self.checkpoint_every
        q_out = np.empty_like(q_in)
        snap_q = np.empty((N, n_ck, J))
        snap_on = np.zeros((N, n_ck), dtype=np.bool_)
        lm_descend(
            q_in, np.ascontiguousarray(goal, dtype=np.int64), self._Rg, self._pg, *self.ik.args,
            self.w, np.asarray(self.vars, dtype=np.int64), np.ascontiguousarray(self.lo, dtype=np.float64),
            np.ascontiguousarray(self.hi, dtype=np.float64), int(self.iterations), float(self.damping),
            float(self.step_limit), float(self.stop_pos), float(self.stop_rot), int(self.checkpoint_every),
            self._LAMBDA_MIN, self._LAMBDA_STUCK, self._STALL, q_out, snap_q, snap_on,
        )  # fmt: skip
        ck, k = np.nonzero(snap_on.T)
        return q_out, np.asarray(goal)[k], snap_q[k, ck]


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
    kin: PalmIkSource,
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
        kin.palm_ik,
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
    pe, re, _ = solver.errors(qf, goal)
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

"""Batched inverse kinematics of the palm frame (damped least squares, several seeds per goal).

Solves for the arm joints that put the robot's palm site at a goal pose, with the hand joints
held at given values. Collision-free IK for planning builds on this in `fpte.planning`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpte._validate import as_array
from fpte.robot.kinematics import BatchKinematics


@dataclass(frozen=True)
class IkConfig:
    iterations: int = 60
    damping: float = 0.05
    step_limit: float = 0.3  # rad per iteration per joint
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


def _pose_error(T_cur: np.ndarray, T_goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-frame position error [B,3] and rotation-vector error [B,3] (goal relative to current)."""
    dp = T_goal[:, :3, 3] - T_cur[:, :3, 3]
    R_err = T_goal[:, :3, :3] @ np.swapaxes(T_cur[:, :3, :3], 1, 2)
    cos = np.clip((np.trace(R_err, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    angle = np.arccos(cos)
    axis = np.stack(
        [
            R_err[:, 2, 1] - R_err[:, 1, 2],
            R_err[:, 0, 2] - R_err[:, 2, 0],
            R_err[:, 1, 0] - R_err[:, 0, 1],
        ],
        axis=1,
    )
    s = np.sin(angle)
    small = s < 1e-6
    scale = np.where(small, 0.5, angle / (2 * np.where(small, 1.0, s)))
    rv = axis * scale[:, None]
    # near pi the antisymmetric part vanishes: take the axis from the symmetric part
    near_pi = small & (angle > 3.0)
    if np.any(near_pi):
        for b in np.flatnonzero(near_pi):
            M = (R_err[b] + np.eye(3)) / 2
            ax = M[np.argmax(np.diag(M))]
            rv[b] = np.pi * ax / np.linalg.norm(ax)
    return dp, rv


def solve_palm_ik(
    kin: BatchKinematics,
    Ts_world_palm_goal: np.ndarray,
    thetas_hand: np.ndarray,
    cfg: IkConfig | None = None,
    q_seed: np.ndarray | None = None,
) -> IkResult:
    """Arm joints putting the palm at each of K goal poses, from ``cfg.seeds`` starts per goal.

    Seeds: ``q_seed`` (if given) plus uniform random arm configurations within the limits.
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
    q = q.reshape(K * S, J)  # type: ignore[assignment]
    Tg_rep = np.repeat(Tg, S, axis=0)
    w = np.array([1, 1, 1, cfg.rotation_weight, cfg.rotation_weight, cfg.rotation_weight])
    lam2 = cfg.damping**2
    for _ in range(cfg.iterations):
        res = kin.jacobians(q)
        dp, rv = _pose_error(res.Ts_world_palm, Tg_rep)
        e = np.concatenate([dp, rv], axis=1) * w
        Jw = res.jac_palm[:, :, :A] * w[None, :, None]
        JJt = Jw @ np.swapaxes(Jw, 1, 2) + lam2 * np.eye(6)
        dq = np.einsum("bji,bj->bi", Jw, np.linalg.solve(JJt, e[..., None])[..., 0])
        dq = np.clip(dq, -cfg.step_limit, cfg.step_limit)
        q[:, :A] = np.clip(q[:, :A] + dq, lo[:A], hi[:A])
    T_final = kin.forward(q).Ts_world_palm
    dp, rv = _pose_error(T_final, Tg_rep)
    pe = np.linalg.norm(dp, axis=1).reshape(K, S)
    re = np.linalg.norm(rv, axis=1).reshape(K, S)
    score = pe + cfg.rotation_weight * re
    ok = (pe < cfg.position_tolerance) & (re < cfg.rotation_tolerance)
    if q_seed is not None:
        # among converged seeds prefer the solution closest to q_seed (a short joint motion)
        seed_a = np.asarray(q_seed, dtype=float)[..., :A]
        if seed_a.ndim == 2:  # one seed per goal [K, J]
            seed_a = seed_a[:, None, :]
        dist = np.linalg.norm(q.reshape(K, S, J)[:, :, :A] - seed_a, axis=-1)
        score = np.where(ok, dist - 1e3, score)
    best = np.argmin(score, axis=1)
    idx = np.arange(K)
    q_best = q.reshape(K, S, J)[idx, best]
    pe_b, re_b = pe[idx, best], re[idx, best]
    return IkResult(
        qs=q_best,
        position_error=pe_b,
        rotation_error=re_b,
        converged=(pe_b < cfg.position_tolerance) & (re_b < cfg.rotation_tolerance),
    )

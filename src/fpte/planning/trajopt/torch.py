"""Trajopt's torch backend: all K x S paths optimized together by Adam on autograd gradients
(CUDA, and the reference the compiled CPU loop is tested against).

The cost is the package's (`fpte.planning.trajopt`). Collision distances and their gradients
(the surface normals) come in closed form from the collision core's torch backend
(`world_distances`, `SelfPairs`) through a custom autograd function, so backpropagation runs
through the differentiable FK only.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from fpte.planning.collision.checker import CollisionChecker
from fpte.planning.collision.torch import SelfPairs, planning_checker, world_distances
from fpte.planning.planner import PlanTargets, ReachThreshold
from fpte.planning.trajopt.config import TrajOptConfig, activation_profile
from fpte.robot.core import RobotCore


class _Clearance(torch.autograd.Function):
    """Signed distances of robot spheres x [N, S, 3] to the world [N, S] and of arm spheres to
    their nearest allowed partner [N, Sa]; backward uses the closed-form normals."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any,
        x: torch.Tensor,
        checker: CollisionChecker,
        reach: float,
        pairs: SelfPairs | None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        xd = x.detach()
        d, n = world_distances(checker, xd, reach)
        if pairs is None:
            d_self = torch.full((x.shape[0], 0), 1e3, dtype=x.dtype, device=x.device)
            partner = torch.zeros((x.shape[0], 0), dtype=torch.long, device=x.device)
            n_ab = torch.zeros((x.shape[0], 0, 3), dtype=x.dtype, device=x.device)
            arm = torch.zeros(0, dtype=torch.long, device=x.device)
        else:
            d_self, partner, n_ab = pairs.nearest(xd)
            arm = pairs.arm
        ctx.save_for_backward(n, partner, n_ab, arm)
        return d, d_self

    @staticmethod
    def backward(ctx: Any, g_d: torch.Tensor, g_self: torch.Tensor) -> tuple[Any, ...]:  # type: ignore[override]
        n, partner, n_ab, arm = ctx.saved_tensors
        grad = g_d[..., None] * n
        if arm.numel():
            push = g_self[..., None] * n_ab  # d(d_ab)/d(x_a) = n_ab, d/d(x_b) = -n_ab
            grad = grad.index_add(1, arm, push)
            grad = grad.scatter_add(1, partner[..., None].expand(-1, -1, 3), -push)
        return grad, None, None, None


class TorchTrajOpt:
    """The autograd loop of one planner's robot core, config, threshold, device and dtype."""

    def __init__(
        self,
        core: RobotCore,
        config: TrajOptConfig,
        threshold: ReachThreshold,
        device: torch.device,
        dtype: torch.dtype,
    ) -> None:
        self.robot, self.config, self.threshold = core.robot, config, threshold
        self.device, self.dtype = device, dtype
        self.tkin = core.torch(dtype, device)
        lo, hi = self.robot.joint_limits
        self._lo, self._hi = self.tkin._t(lo), self.tkin._t(hi)

    def _costs(
        self,
        x: torch.Tensor,
        q0: torch.Tensor,
        spheres0: torch.Tensor,
        goal_p: torch.Tensor,
        goal_R: torch.Tensor,
        theta_p: torch.Tensor,
        checker: CollisionChecker,
        pairs: SelfPairs | None,
        reach: float,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """x [B, T-1, J] free waypoints -> (total cost [B], clearance [B] (min signed distance
        over the waypoints and midpoints, closed-form; > 0 is collision-free), terminal position
        error [B] m, terminal geodesic rotation error [B] rad)."""
        c = self.config
        B, T1, J = x.shape
        A = self.robot.n_arm
        q = torch.cat([q0.expand(B, 1, J), x], 1)  # [B, T, J]
        fk = self.tkin.forward(x.reshape(-1, J))
        S = spheres0.shape[0]
        sph = fk.spheres.view(B, T1, S, 3)
        prev = torch.cat([spheres0.expand(B, 1, S, 3), sph[:, :-1]], 1)
        pts = torch.cat([sph, 0.5 * (sph + prev)], 1).reshape(-1, S, 3)  # waypoints + midpoints
        d_w, d_s = _Clearance.apply(pts, checker, reach, pairs)
        scale = torch.as_tensor(activation_profile(c, T1), dtype=x.dtype, device=x.device)  # per point set
        eta_w = (c.activation_distance * scale)[None, :, None]
        coll = (eta_w - d_w.view(B, 2 * T1, -1)).clamp(min=0).square().sum((1, 2))
        if d_s.shape[1]:
            eta_s = (c.self_activation_distance * scale)[None, :, None]
            coll = coll + (eta_s - d_s.view(B, 2 * T1, -1)).clamp(min=0).square().sum((1, 2))
        clear = d_w.detach().view(B, -1).amin(-1)
        if d_s.shape[1]:
            clear = torch.minimum(clear, d_s.detach().view(B, -1).amin(-1))
        palm = fk.palm.view(B, T1, 4, 4)[:, -1]
        e_pos = palm[:, :3, 3] - goal_p
        cos_term = 3.0 - (goal_R * palm[:, :3, :3]).sum((-1, -2))  # 3 - tr(R_goal^T R)
        pos_err = e_pos.norm(dim=-1)
        rot_err = torch.arccos((1.0 - 0.5 * cos_term).clamp(-1.0, 1.0))
        hand = (q[:, -1, A:] - theta_p).square().sum(-1)
        vel = q[:, 1:] - q[:, :-1]
        padded = torch.cat([q[:, :1], q, q[:, -1:]], 1)  # at rest at both ends
        acc = padded[:, 2:] - 2 * padded[:, 1:-1] + padded[:, :-2]
        lo, hi = self._lo + c.limit_margin, self._hi - c.limit_margin
        lim = ((lo - x).clamp(min=0).square() + (x - hi).clamp(min=0).square()).sum((1, 2))
        total = (
            c.goal_position_weight * e_pos.square().sum(-1)
            + c.goal_rotation_weight * cos_term
            + c.hand_weight * hand
            + c.velocity_weight * vel.square().sum((1, 2))
            + c.acceleration_weight * acc.square().sum((1, 2))
            + c.collision_weight * coll
            + c.limit_weight * lim
        )
        return total, clear, pos_err.detach(), rot_err.detach()

    def optimize(
        self,
        q_start: np.ndarray,
        targets: PlanTargets,
        paths: np.ndarray,
        ik_converged: np.ndarray,
        world: object,
        checker: CollisionChecker,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
        """The autograd loop: (best waypoints [B, T-1, J], their keys [B], clearances [B], the
        last iteration, path evaluations); B = K * seeds."""
        c = self.config
        K, J, A = len(targets), self.robot.n_joints, self.robot.n_arm
        S, T = c.seeds, c.n_waypoints
        B = K * S
        lo_np, hi_np = self.robot.joint_limits
        t = self.tkin._t
        chk = planning_checker(checker, world, self.device, self.dtype)
        pairs = SelfPairs.from_checker(chk, self.dtype, self.device)
        reach = c.activation_distance + 0.02
        q0 = t(q_start)
        with torch.no_grad():
            spheres0 = self.tkin.forward(q0[None]).spheres[0]
        goal_p = t(np.repeat(targets.Ts_world_palm[:, :3, 3], S, axis=0))
        goal_R = t(np.repeat(targets.Ts_world_palm[:, :3, :3], S, axis=0))
        theta_p = t(np.repeat(np.clip(targets.thetas_pre, lo_np[A:], hi_np[A:]), S, axis=0))
        x = t(paths.reshape(B, T, J)[:, 1:])  # the free waypoints of all B = K * S paths
        m1, m2 = torch.zeros_like(x), torch.zeros_like(x)  # Adam moments
        b1, b2, eps = 0.9, 0.999, 1e-8
        th = self.threshold
        tol_p, tol_r = th.position_m, math.radians(th.rotation_deg_per_axis)
        best_x = x.clone()
        best_key = torch.full((B,), math.inf, dtype=self.dtype, device=self.device)
        best_free = torch.zeros(B, dtype=torch.bool, device=self.device)
        best_clear = torch.full((B,), -math.inf, dtype=self.dtype, device=self.device)
        best_ok = torch.zeros(B, dtype=torch.bool, device=self.device)
        aims = torch.as_tensor(np.repeat(ik_converged, S), device=self.device)
        last_cost = torch.full((B,), math.inf, dtype=self.dtype, device=self.device)
        active = torch.arange(B, device=self.device)  # rows still being optimized
        evaluated = 0
        it = 0
        for it in range(c.iterations + 1):
            xa = x[active].requires_grad_(True)
            total, clear, pos_err, rot_err = self._costs(
                xa, q0, spheres0, goal_p[active], goal_R[active], theta_p[active], chk, pairs, reach
            )
            evaluated += int(active.numel())
            if it % c.check_every == 0 or it == c.iterations:
                with torch.no_grad():
                    # record: collision-free beats colliding, then the terminal error decides
                    free = clear > 0
                    key = pos_err + 0.1 * rot_err + torch.where(free, 0.0, 1e3)
                    better = key < best_key[active]
                    best_key[active] = torch.where(better, key, best_key[active])
                    best_free[active] = torch.where(better, free, best_free[active])
                    best_clear[active] = torch.where(better, clear, best_clear[active])
                    # within the reach threshold (geodesic <= the per-axis bound is sufficient)
                    ok = free & (pos_err <= tol_p) & (rot_err <= tol_r)
                    best_ok[active] |= ok
                    best_x[active] = torch.where(better[:, None, None], xa.detach(), best_x[active])
                    # a goal is done once a seed is free and reached, or, where IK found no
                    # solution (the target is out of reach), once a seed is free
                    goal_done = (best_ok | (best_free & ~aims)).view(K, S).any(-1)
                    stalled = total.detach() > (1.0 - c.stall_tolerance) * last_cost[active]
                    last_cost[active] = total.detach()
                    stalled &= it >= c.min_iterations
                    keep = ~goal_done.repeat_interleave(S)[active] & ~stalled
                    if it == c.iterations or not bool(keep.any()):
                        break
            else:
                keep = torch.ones_like(active, dtype=torch.bool)
            (grad,) = torch.autograd.grad(total.sum(), xa)
            with torch.no_grad():
                step = it + 1
                rows = active[keep]
                g = grad[keep]
                m1[rows] = b1 * m1[rows] + (1 - b1) * g
                m2[rows] = b2 * m2[rows] + (1 - b2) * g.square()
                upd = (m1[rows] / (1 - b1**step)) / ((m2[rows] / (1 - b2**step)).sqrt() + eps)
                x[rows] = torch.minimum(torch.maximum(x[rows] - c.lr * upd, self._lo), self._hi)
                active = rows
        return (
            best_x.detach().cpu().numpy().astype(np.float64),
            best_key.cpu().numpy().astype(np.float64),
            best_clear.cpu().numpy().astype(np.float64),
            it,
            evaluated,
        )

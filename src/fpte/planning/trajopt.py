"""Batched trajectory optimization to K targets at once (cuRobo-style), in PyTorch.

1. **Seeds.** Collision-aware IK (`fpte.planning.goal_ik`) gives each target a goal
   configuration (the hand at ``theta_p``); the first seed trajectory is the straight line in
   joint space from ``q_start`` to it, further seeds bend that line by a random smooth bump
   ``sin(pi s) * delta`` on the arm joints (``seed_noise``).
2. **Optimization.** All K x S trajectories of ``n_waypoints`` waypoints (the first fixed at
   ``q_start``) are optimized together by Adam on the sum of

   * the terminal palm pose error (squared position, ``3 - tr(R_goal^T R)`` for rotation) and
     the terminal hand joints' distance to ``theta_p``;
   * smoothness: squared joint velocities and accelerations (finite differences, with the
     trajectory at rest at both ends);
   * collision: ``sum max(0, eta - d)^2`` over every robot sphere at every waypoint and at the
     midpoint of the sphere's motion between waypoints, ``d`` its signed distance to the world
     (boxes, object spheres) and, for arm spheres, to the nearest allowed self-collision
     partner. Distances and their gradients (the surface normals) come in closed form from
     `fpte.planning.distances.world_distances` / `SelfPairs`, through a custom autograd function,
     so backpropagation runs through the differentiable FK only;
   * joint limits: squared excess beyond the limits shrunk by ``limit_margin`` (and the
     waypoints are projected onto the limits after every step).

   Adam keeps per-path moments, so paths can drop out of the batch: every ``check_every``
   iterations each path's state is recorded, and a goal's paths stop once one of them is
   collision-free (by the same closed-form distances) and within the reach threshold (or, for
   a goal IK could not solve, just collision-free), and a path stops when its cost fell by
   less than ``stall_tolerance`` since the last check (after ``min_iterations``). Paths whose
   straight-line seed is already good are never optimized.
3. **Selection and timing.** Per goal the best recorded seed: collision-free first, then the
   lowest terminal error. The waypoint path is then ``retime``-d to the velocity limits. With
   ``hold_before_collision`` a path that still collides is cut at its last collision-free
   waypoint (it stops short, FPTE evaluates where it ends).

Runs on CUDA when ``device`` is ``"auto"`` and a GPU is present; on the CPU otherwise.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from fpte._validate import check_config_numbers
from fpte.errors import ConfigError
from fpte.planning.collision import CollisionChecker
from fpte.planning.collision_fused import PackedWorld
from fpte.planning.distances import SelfPairs, planning_checker, resolve_device, world_distances
from fpte.planning.planner import (
    Planner,
    PlanTargets,
    ReachThreshold,
    hold_before_first_collision,
    register_planner,
    retime,
)
from fpte.planning.trajopt_fused import optimize, trajopt_config_vector
from fpte.robot.numba_kinematics import HAVE_NUMBA, PackedTree
from fpte.robot.robot_model import RobotModel
from fpte.robot.torch_kinematics import TorchKinematics


@dataclass(frozen=True)
class TrajOptConfig:
    """Knobs of the trajectory optimizer. Units: metres, radians, seconds."""

    n_waypoints: int = 24  # T, q_start included
    seeds: int = 4  # trajectories per goal (S)
    seed_noise: float = 0.5  # rad, std of the mid-path bump of seeds after the first
    iterations: int = 60
    lr: float = 0.02  # Adam step (rad)
    # cost weights
    goal_position_weight: float = 3000.0  # per m^2
    goal_rotation_weight: float = 30.0  # per unit of 3 - tr(R_goal^T R) (~ rad^2)
    hand_weight: float = 10.0  # per rad^2, terminal hand joints vs theta_p
    velocity_weight: float = 1.0  # per rad^2 of joint step between waypoints
    acceleration_weight: float = 10.0  # per rad^2 of second difference
    collision_weight: float = 3000.0  # per m^2 of activation-distance violation
    limit_weight: float = 100.0  # per rad^2 beyond the shrunk limits
    # collision model
    activation_distance: float = 0.015  # m, world
    self_activation_distance: float = 0.005  # m, arm vs the rest of the robot
    final_activation_fraction: float = 0.1  # ... times this at the goal (targets sit close)
    taper: float = 0.3  # fraction of the path (at its end) over which the activation shrinks
    limit_margin: float = 0.01  # rad
    # IK seeds (fpte.planning.goal_ik)
    ik_seeds: int = 12
    ik_restarts: int = 1
    ik_tolerance: float = 0.002  # m
    ik_rotation_tolerance_deg: float = 1.0
    # loop and output
    check_every: int = 5  # iterations between records / stopping checks
    stall_tolerance: float = 0.002  # a path stops when its cost fell less than this fraction
    min_iterations: int = 20  # ... between checks, but not before this many iterations
    suspect_clearance: float = 0.001  # m: paths closer than this get the dense check
    dt: float = 0.05  # s between output waypoints after retiming
    speed_scale: float = 0.5  # retime: peak joint speed as a fraction of the velocity limits
    hold_before_collision: bool = True
    seed: int = 0
    dtype: str = "float32"  # "float32" | "float64" (the torch backend's; "fused" is float64)
    device: str = "auto"  # "auto" (cuda if available) | "cpu" | "cuda"
    # "fused": the compiled CPU loop (`trajopt_fused`, numba, float64, gradients in closed
    # form); "torch": the batched autograd loop (CUDA); "auto": fused on a CPU with numba
    backend: str = "auto"

    def __post_init__(self) -> None:
        ints = {
            "n_waypoints": 3,
            "seeds": 1,
            "iterations": 0,
            "min_iterations": 0,
            "check_every": 1,
            "ik_seeds": 1,
            "ik_restarts": 0,
        }
        for name, least in ints.items():
            v = getattr(self, name)
            if not isinstance(v, int) or v < least:
                raise ConfigError(f"TrajOptConfig.{name} must be an integer >= {least}, got {v!r}")
        positive = "lr dt speed_scale ik_tolerance ik_rotation_tolerance_deg".split()
        nonneg = (
            "stall_tolerance suspect_clearance seed_noise goal_position_weight goal_rotation_weight "
            "hand_weight velocity_weight "
            "acceleration_weight collision_weight limit_weight activation_distance "
            "self_activation_distance limit_margin final_activation_fraction taper"
        ).split()
        check_config_numbers(self, positive, nonneg)
        if self.speed_scale > 1.0:
            raise ConfigError(f"TrajOptConfig.speed_scale must be <= 1, got {self.speed_scale}")
        if self.dtype not in ("float32", "float64"):
            raise ConfigError(f"TrajOptConfig.dtype must be float32 or float64, got {self.dtype!r}")
        if self.device not in ("cpu", "cuda", "auto"):
            raise ConfigError(f"TrajOptConfig.device must be cpu, cuda or auto, got {self.device!r}")
        if self.backend not in ("auto", "fused", "torch"):
            raise ConfigError(f"TrajOptConfig.backend must be auto, fused or torch, got {self.backend!r}")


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


@register_planner("trajopt")
class TrajOptPlanner(Planner):
    """IK-seeded, batched trajectory optimization (see the module docstring)."""

    def __init__(
        self,
        robot: RobotModel,
        T_world_base: np.ndarray | None = None,
        threshold: ReachThreshold | None = None,
        config: TrajOptConfig | None = None,
        world_margin: float = 0.005,
    ) -> None:
        super().__init__(robot, T_world_base, threshold, world_margin)
        self.config = config or TrajOptConfig()
        self.device = resolve_device(self.config.device)
        self.dtype = torch.float32 if self.config.dtype == "float32" else torch.float64
        self.tkin = TorchKinematics(robot, self.T_world_base, dtype=self.dtype, device=self.device)
        lo, hi = robot.joint_limits
        self._lo, self._hi = self.tkin._t(lo), self.tkin._t(hi)
        can_fuse = HAVE_NUMBA and self.device.type == "cpu" and PackedTree.supported(self.tkin.tree)
        if self.config.backend == "fused" and not can_fuse:
            raise ConfigError(
                "TrajOptConfig.backend='fused' needs numba and the CPU (and hinge-per-body robots); "
                "use 'torch' or 'auto'"
            )
        auto = "fused" if can_fuse else "torch"
        self.backend = auto if self.config.backend == "auto" else self.config.backend
        self._packed = PackedTree.from_tree(self.tkin.tree) if self.backend == "fused" else None

    # ---------------------------------------------------------------- seeds
    def _goal_configurations(
        self, q_start: np.ndarray, targets: PlanTargets, checker: CollisionChecker
    ) -> tuple[np.ndarray, np.ndarray]:
        """(goal configurations [K, J], IK converged [K]); unconverged goals get IK's best
        collision-free partial solution."""
        from fpte.planning.goal_ik import GoalIkConfig, solve_goal_ik

        c = self.config
        res = solve_goal_ik(
            self.kin,
            targets.Ts_world_palm,
            targets.thetas_pre,
            q_start,
            checker,
            GoalIkConfig(
                seeds=c.ik_seeds,
                restarts=c.ik_restarts,
                ik_tolerance=c.ik_tolerance,
                rotation_tolerance_deg=c.ik_rotation_tolerance_deg,
                seed=c.seed,
            ),
        )
        return res.qs, res.converged

    def _seed_paths(self, q_start: np.ndarray, q_goal: np.ndarray) -> np.ndarray:
        """[K, S, T, J]: straight lines q_start -> q_goal, the later seeds bent mid-path."""
        c = self.config
        K, J = q_goal.shape
        A = self.robot.n_arm
        s = np.linspace(0.0, 1.0, c.n_waypoints)
        line = q_start + s[None, :, None] * (q_goal - q_start)[:, None, :]  # [K, T, J]
        paths = np.repeat(line[:, None], c.seeds, axis=1)
        if c.seeds > 1:
            rng = np.random.default_rng(c.seed)
            delta = rng.normal(0.0, c.seed_noise, size=(K, c.seeds - 1, A))
            paths[:, 1:, :, :A] += np.sin(np.pi * s)[None, None, :, None] * delta[:, :, None, :]
        lo, hi = self.robot.joint_limits
        return np.clip(paths, lo, hi)

    # ---------------------------------------------------------------- costs
    def _activation_profile(self, T1: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
        """[2 (T-1)] activation scale of the waypoints 1..T-1 then of the midpoints before
        them: 1 along the path, shrinking linearly to ``final_activation_fraction`` over the
        last ``taper`` of it (the targets sit close to the object)."""
        c = self.config
        s_way = torch.arange(1, T1 + 1, dtype=dtype, device=device) / T1
        s_mid = s_way - 0.5 / T1
        s = torch.cat([s_way, s_mid])
        f = c.final_activation_fraction
        if c.taper <= 0:
            return torch.ones_like(s)
        return f + (1.0 - f) * ((1.0 - s) / c.taper).clamp(max=1.0)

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
        scale = self._activation_profile(T1, x.dtype, x.device)  # [2 (T-1)] per point set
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

    # ---------------------------------------------------------------- plan
    def _plan(
        self, q_start: np.ndarray, targets: PlanTargets, world: object, checker: object
    ) -> tuple[np.ndarray, float, dict[str, float]]:
        c = self.config
        assert isinstance(checker, CollisionChecker)
        timings: dict[str, float] = {}
        K, J, A = len(targets), self.robot.n_joints, self.robot.n_arm
        S, T = c.seeds, c.n_waypoints
        B = K * S
        lo_np, hi_np = self.robot.joint_limits
        t = self.tkin._t

        t0 = time.perf_counter()
        q_goal, ik_converged = self._goal_configurations(q_start, targets, checker)
        timings["ik_s"] = time.perf_counter() - t0
        paths = self._seed_paths(q_start, q_goal)  # [K, S, T, J]

        t1 = time.perf_counter()
        if self.backend == "fused":
            best_x_np, best_key_np, clear_np, it, evaluated = self._optimize_fused(
                q_start, targets, paths, ik_converged, checker
            )
            timings["optimize_s"] = time.perf_counter() - t1
            timings["iterations"] = float(it)
            timings["trajectory_evaluations"] = float(evaluated)
            return self._finish(q_start, best_x_np, best_key_np, clear_np, checker, timings)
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
        timings["optimize_s"] = time.perf_counter() - t1
        timings["iterations"] = float(it)
        timings["trajectory_evaluations"] = float(evaluated)

        return self._finish(
            q_start,
            best_x.detach().cpu().numpy().astype(np.float64),
            best_key.cpu().numpy().astype(np.float64),
            best_clear.cpu().numpy().astype(np.float64),
            checker,
            timings,
        )

    def _optimize_fused(
        self,
        q_start: np.ndarray,
        targets: PlanTargets,
        paths: np.ndarray,
        ik_converged: np.ndarray,
        checker: CollisionChecker,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
        """The compiled loop: (best waypoints [B, T-1, J], their keys [B], clearances [B],
        the last iteration, path evaluations)."""
        c = self.config
        assert self._packed is not None
        tree = self._packed
        K, J, A = len(targets), self.robot.n_joints, self.robot.n_arm
        S, T = c.seeds, c.n_waypoints
        lo, hi = self.robot.joint_limits
        pairs = SelfPairs.from_checker(checker, torch.float64, torch.device("cpu"))
        pw = PackedWorld.from_checker(checker, tree, pairs)
        th = self.threshold
        cfg = trajopt_config_vector(
            c,
            th.position_m,
            math.radians(th.rotation_deg_per_axis),
            c.activation_distance + 0.02,
            checker.margin,
        )
        scale = self._activation_profile(T - 1, torch.float64, torch.device("cpu")).numpy()
        f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
        x = f64(paths.reshape(K * S, T, J)[:, 1:])
        best_x = np.empty_like(x)
        best_key = np.empty(K * S)
        best_clear = np.empty(K * S)
        it_end = np.zeros(K, dtype=np.int64)
        evaluated = np.zeros(K, dtype=np.int64)
        Tw = targets.Ts_world_palm
        optimize(  # type: ignore[call-arg]
            x, f64(q_start), f64(Tw[:, :3, 3]), f64(Tw[:, :3, :3]),
            f64(np.clip(targets.thetas_pre, lo[A:], hi[A:])),
            np.ascontiguousarray(ik_converged, dtype=np.bool_), scale, S, c.iterations, c.check_every,
            c.min_iterations,
            *tree.kernel_args,
            *pw.kernel_args,
            f64(lo), f64(hi), A, cfg, best_x, best_key, best_clear, it_end, evaluated,
        )  # fmt: skip
        return best_x, best_key, best_clear, int(it_end.max()) if K else 0, int(evaluated.sum())

    def _finish(
        self,
        q_start: np.ndarray,
        best_x: np.ndarray,
        best_key: np.ndarray,
        best_clear: np.ndarray,
        checker: CollisionChecker,
        timings: dict[str, float],
    ) -> tuple[np.ndarray, float, dict[str, float]]:
        """Best seed per goal, retimed, cut before a collision."""
        c = self.config
        S = c.seeds
        K = len(best_key) // S
        pick = best_key.reshape(K, S).argmin(-1)
        rows = np.arange(K) * S + pick
        x_best = best_x[rows]
        clear_best = best_clear[rows]
        wp = np.concatenate([np.repeat(q_start[None, None], K, axis=0), x_best], 1)  # [K, T, J]
        traj = retime(wp, self.robot.velocity_limits, c.dt, speed_scale=c.speed_scale)
        timings["retime_T"] = float(traj.shape[1])
        if c.hold_before_collision:
            t2 = time.perf_counter()
            suspect = (clear_best < c.suspect_clearance) | np.asarray(checker.in_collision(traj[:, -1]))
            traj, cut = hold_before_first_collision(traj, checker, candidates=suspect)
            timings["hold_check_s"] = time.perf_counter() - t2
            timings["n_cut"] = float(cut.sum())
        return traj, c.dt, timings

"""A reactive, second-order planner in the spirit of geometric fabrics, rolled out for K targets.

Every target gets its own copy of the robot, and all K copies are integrated together as one
batch in PyTorch. At each step the joint acceleration is the metric-weighted blend of a few
leaf policies (Ratliff et al.'s RMPs / Van Wyk et al.'s geometric fabrics, simplified):

* **palm attractor** (task space, 6-D: position and the rotation vector of
  ``R_target R_palm^T``): a soft-saturated spring with task-space damping, pulled back through
  the analytic palm Jacobian with metric ``J^T W J``;
* **obstacles**: one 1-D leaf per robot collision sphere, ``x = signed distance - margin``
  (the `CollisionChecker`'s world, its margin included; distances and surface normals in
  closed form by `world_distances`), with a barrier push ``k (1/x - 1/r)`` inside
  ``push_range`` and a
  braking term ``k xdot^2 / x`` that acts only while the sphere approaches; the leaf's metric
  grows near contact and while approaching, so it dominates the blend there and vanishes when
  the sphere moves away or rests far off;
* **self collision**: the same leaf for every arm sphere and its nearest allowed partner
  (the checker's self-collision pair list), so the wrist does not fold the hand into the arm;
* **joint-limit barriers** (the same shape of leaf in joint space);
* **hand** joints driven to ``theta_p`` by a joint-space spring, and a weak arm posture
  regularizer toward ``q_start`` (resolves the redundant 7th DoF, keeps the blend invertible);

Then ``qdd = (sum_i M_i)^-1 sum_i M_i a_i - beta qd`` with a speed-dependent damping ``beta``
(extra braking above ``speed_fraction`` of the joint speed limits),
semi-implicit Euler with ``dt``, and the joint velocities scaled into ``velocity_scale`` times
``RobotModel.velocity_limits`` (as `retime` does for the other planners, so a position-controlled
arm tracks the result to millimetres). A copy that has come to rest (all joints still, or its palm
and hand still while only the redundant arm posture drifts) is frozen and no longer computed; the
rollout ends when every copy rests (or at ``horizon_s``). Copies that stop short of their target
are kept: FPTE evaluates the terminal configuration. With ``hold_before_collision`` a trajectory that still
touched something is cut at its last collision-free waypoint and holds there, so returned
trajectories are executable.

Jacobians are analytic (hinge axes and anchors from the differentiable FK) and contracted with
the surface normals by two batched matrix products, so nothing of size K x S x J x 3 is formed
and nothing loops over K.

Two backends run this policy (``FabricsConfig.backend``): the batched tensor rollout below
(CUDA, and the data jobs made before the compiled core) and, on a CPU with numba, the compiled
rollout of `fpte.planning.fabrics_fused` (each copy in a loop of its own, float64), which
equals it step for step to round-off.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
import torch

from fpte._validate import check_config_numbers
from fpte.errors import ConfigError
from fpte.planning.collision import CollisionChecker
from fpte.planning.collision_fused import PackedWorld
from fpte.planning.distances import SelfPairs, planning_checker, resolve_device, world_distances
from fpte.planning.fabrics_fused import config_vector, rollout
from fpte.planning.planner import (
    Planner,
    PlanTargets,
    ReachThreshold,
    hold_before_first_collision,
    register_planner,
)
from fpte.robot.numba_kinematics import HAVE_NUMBA, PackedTree
from fpte.robot.robot_model import RobotModel
from fpte.robot.rotations import rotation_vector_torch
from fpte.robot.torch_kinematics import HingeJacobians as HingeJacobians
from fpte.robot.torch_kinematics import TorchKinematics


@dataclass(frozen=True)
class FabricsConfig:
    """Gains of the reactive planner. Units: metres, radians, seconds."""

    # integration step (s): 0.03 reached the same targets as 0.02 with every trajectory
    # collision-free, in 2/3 of the steps; 0.04 cut trajectories short (docs/planning.md)
    dt: float = 0.03
    horizon_s: float = 5.0  # longest rollout (s)
    # palm attractor (task space)
    position_gain: float = 40.0  # 1/s^2
    rotation_gain: float = 40.0  # 1/s^2
    position_saturation: float = 0.15  # m: beyond this error the pull no longer grows
    rotation_saturation: float = 1.0  # rad
    task_damping: float = 12.0  # 1/s, on the palm's task-space velocity
    rotation_weight: float = 0.1  # metric weight of the rotation rows (m^2/rad^2)
    # obstacle and self-collision leaves
    obstacle_margin: float = 0.001  # m kept free beyond the sphere radii (world)
    self_margin: float = 0.001  # m between robot spheres
    push_range: float = 0.004  # m: the barrier push acts within this distance (world)
    self_push_range: float = 0.004  # m: the same between robot spheres
    push_gain: float = 0.01  # m^2/s^2 (push = gain * (1/x - 1/range))
    approach_speed: float = 0.02  # m/s: braking and its metric switch on above this speed
    brake_range: float = 0.06  # m: braking acts within this distance
    brake_gain: float = 1.5  # dimensionless (brake = gain * xdot^2 / x)
    distance_metric: float = 0.05  # metric scale of the distance leaves (m)
    # joint limits
    limit_margin: float = 0.02  # rad: the joint-limit barrier acts within this distance
    limit_gain: float = 0.5  # rad^2/s^2
    limit_metric: float = 0.05
    # hand joints and arm posture
    hand_gain: float = 60.0  # 1/s^2
    hand_damping: float = 15.0  # 1/s
    posture_gain: float = 1.0  # 1/s^2, arm joints toward q_start (null space)
    posture_metric: float = 0.003
    # damping of the whole blend (speed-dependent)
    damping: float = 1.0  # 1/s everywhere on the arm
    velocity_scale: float = 0.5  # joint speeds are kept within this fraction of the limits
    speed_fraction: float = 0.9  # of those speeds, above which extra braking acts
    speed_damping: float = 20.0  # 1/s per unit of excess speed ratio
    # stopping, output
    rest_velocity: float = 0.01  # rad/s: a copy rests below this joint speed ...
    rest_acceleration: float = 0.2  # rad/s^2: ... and this joint acceleration,
    rest_palm_speed: float = 0.005  # m/s: ... or once its palm moves slower than this ...
    rest_palm_angular_speed: float = 0.02  # rad/s: ... and turns slower than this ...
    rest_hand_velocity: float = 0.05  # rad/s: ... with its hand joints slower than this
    min_time_s: float = 0.3  # never stop before this
    # arrival: a copy also stops once its palm is within arrive_position (m) and
    # arrive_rotation (rad, the angle of the error) of its target, moving slower than
    # arrive_palm_speed (m/s), its hand joints within arrive_hand (rad) of theta_p: the end
    # state is then well inside the reach threshold, and the ~1 s a reached copy spends
    # settling is not simulated (docs/planning.md).
    arrive_position: float = 0.0025
    arrive_rotation: float = 0.087
    arrive_palm_speed: float = 0.02
    arrive_hand: float = 0.02
    check_every: int = 5  # steps between rest checks
    max_waypoints: int = 101  # output subsampled to at most this many states
    hold_before_collision: bool = True
    dtype: str = "float32"  # "float32" | "float64" (the torch backend's; "fused" is float64)
    device: str = "cpu"  # "cpu" | "cuda" | "auto"
    # "fused": the compiled CPU rollout (`fabrics_fused`, numba; every copy in a loop of its
    # own, float64); "torch": the batched tensor rollout (CUDA, and bit-for-bit replays of
    # data made with it); "auto": fused on a CPU where numba is installed, else torch
    backend: str = "auto"

    def __post_init__(self) -> None:
        positive = (
            "dt horizon_s position_gain rotation_gain position_saturation rotation_saturation "
            "push_range self_push_range brake_range approach_speed limit_margin rest_velocity "
            "rest_acceleration rest_palm_speed rest_palm_angular_speed rest_hand_velocity "
            "speed_fraction velocity_scale arrive_position arrive_rotation arrive_palm_speed arrive_hand"
        ).split()
        nonneg = (
            "task_damping rotation_weight obstacle_margin self_margin push_gain brake_gain "
            "distance_metric limit_gain limit_metric hand_gain hand_damping posture_gain "
            "posture_metric damping speed_damping "
            "min_time_s"
        ).split()
        check_config_numbers(self, positive, nonneg)
        if self.velocity_scale > 1.0:
            raise ConfigError(f"FabricsConfig.velocity_scale must be <= 1, got {self.velocity_scale}")
        if self.check_every < 1 or self.max_waypoints < 2:
            raise ConfigError("FabricsConfig: check_every >= 1 and max_waypoints >= 2 are required")
        if self.dtype not in ("float32", "float64"):
            raise ConfigError(f"FabricsConfig.dtype must be float32 or float64, got {self.dtype!r}")
        if self.device not in ("cpu", "cuda", "auto"):
            raise ConfigError(f"FabricsConfig.device must be cpu, cuda or auto, got {self.device!r}")
        if self.backend not in ("auto", "fused", "torch"):
            raise ConfigError(f"FabricsConfig.backend must be auto, fused or torch, got {self.backend!r}")


@dataclass(frozen=True)
class _Episode:
    """Per-call tensors of one rollout."""

    target_p: torch.Tensor  # [K, 3]
    target_R: torch.Tensor  # [K, 3, 3]
    theta_p: torch.Tensor  # [K, H]
    q_rest: torch.Tensor  # [K, J] posture (q_start)
    world: CollisionChecker  # distances to the world (its margin and object rule)
    reach: float  # object spheres are compared exactly within this distance (m)
    self_pairs: SelfPairs | None  # arm spheres vs their nearest allowed partner
    inv_push_range: torch.Tensor  # [S (+ Sa)] 1 / push range of each distance leaf

    def select(self, rows: torch.Tensor) -> _Episode:
        """The episode of the copies ``rows`` only."""
        return replace(
            self,
            target_p=self.target_p[rows],
            target_R=self.target_R[rows],
            theta_p=self.theta_p[rows],
            q_rest=self.q_rest[rows],
        )


# ---------------------------------------------------------------------- the planner
@register_planner("fabrics")
class FabricsPlanner(Planner):
    """Reactive, batched second-order rollout to all K targets (see the module docstring)."""

    def __init__(
        self,
        robot: RobotModel,
        T_world_base: np.ndarray | None = None,
        threshold: ReachThreshold | None = None,
        config: FabricsConfig | None = None,
        world_margin: float = 0.005,
    ) -> None:
        super().__init__(robot, T_world_base, threshold, world_margin)
        self.config = config or FabricsConfig()
        self.device = resolve_device(self.config.device)
        self.dtype = torch.float32 if self.config.dtype == "float32" else torch.float64
        self.tkin = TorchKinematics(robot, self.T_world_base, dtype=self.dtype, device=self.device)
        self.jac = HingeJacobians(robot, self.tkin)
        t = self.tkin._t
        lo, hi = robot.joint_limits
        self._lo, self._hi = t(lo), t(hi)
        self._vmax = t(robot.velocity_limits * self.config.velocity_scale)
        self._arm = torch.zeros(robot.n_joints, dtype=torch.bool, device=self.device)
        self._arm[: robot.n_arm] = True
        c = self.config
        w = [1.0, 1.0, 1.0] + [c.rotation_weight] * 3
        self._task_w = torch.tensor(w, dtype=self.dtype, device=self.device)
        self._reg = t(np.where(np.arange(robot.n_joints) < robot.n_arm, c.posture_metric, 1.0))
        self.backend = self._resolve_backend()
        self._packed = PackedTree.from_tree(self.tkin.tree) if self.backend == "fused" else None

    def _resolve_backend(self) -> str:
        c = self.config
        can_fuse = HAVE_NUMBA and self.device.type == "cpu" and PackedTree.supported(self.tkin.tree)
        if c.backend == "fused" and not can_fuse:
            why = "numba is not installed" if not HAVE_NUMBA else "it runs on the CPU only"
            if HAVE_NUMBA and self.device.type == "cpu":
                why = "a body of this robot has more than one hinge"
            raise ConfigError(f"FabricsConfig.backend='fused' is not available: {why}; use 'torch' or 'auto'")
        if c.backend == "auto":
            return "fused" if can_fuse else "torch"
        return c.backend

    # ---------------------------------------------------------------- leaves
    def _distance_leaves(
        self,
        M: torch.Tensor,
        f: torch.Tensor,
        x: torch.Tensor,
        Jx: torch.Tensor,
        qd: torch.Tensor,
        inv_range: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Add 1-D distance leaves x [K, n] (> 0 apart) with Jacobians Jx [K, n, J];
        inv_range [n] is 1 / the push range of each leaf."""
        c = self.config
        xdot = (Jx @ qd[..., None])[..., 0]  # [K, n]
        x = x.clamp(min=1e-3)
        # ~1 while approaching faster than ~3 cm/s, ~0.02 at rest, 0 moving away
        approaching = 0.5 * (1.0 - torch.tanh((xdot + c.approach_speed) / (0.5 * c.approach_speed)))
        inv_push = (1.0 / x - inv_range).clamp(min=0)
        inv_brake = (1.0 / x - 1.0 / c.brake_range).clamp(min=0)
        brake = approaching * (x < c.brake_range).to(x.dtype) * xdot.square() / x
        accel = c.push_gain * inv_push + c.brake_gain * brake
        g = (c.distance_metric * (inv_push + approaching * inv_brake)).clamp(max=1e3)
        gJ = Jx * g[..., None]
        return M + gJ.transpose(1, 2) @ Jx, f + (gJ.transpose(1, 2) @ accel[..., None])[..., 0]

    # ---------------------------------------------------------------- one step
    def _accel(
        self, q: torch.Tensor, qd: torch.Tensor, ep: _Episode
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Joint accelerations [K, J], the clearance [K] (min over world and self distances,
        margins excluded) and the palm poses [K, 4, 4] at state (q, qd)."""
        c = self.config
        A = self.robot.n_arm
        fk = self.tkin.forward(q)
        axes, a_x_p = self.jac.joint_frames(fk.Ts_world_body)
        p = fk.palm[:, :3, 3]
        Jp = self.jac.palm(axes, a_x_p, p)  # [K, 6, J]
        spheres = fk.spheres
        d_w, normal = world_distances(ep.world, spheres, ep.reach)
        clearance = d_w.amin(-1)
        # --- palm attractor
        e_pos = ep.target_p - p
        e_rot = rotation_vector_torch(ep.target_R @ fk.palm[:, :3, :3].transpose(1, 2))
        n_pos = e_pos.norm(dim=-1, keepdim=True)
        n_rot = e_rot.norm(dim=-1, keepdim=True)
        sat_p = c.position_saturation / n_pos.clamp(min=c.position_saturation)
        sat_r = c.rotation_saturation / n_rot.clamp(min=c.rotation_saturation)
        a_att = torch.cat([c.position_gain * sat_p * e_pos, c.rotation_gain * sat_r * e_rot], -1)
        a_att = a_att - c.task_damping * (Jp @ qd[..., None])[..., 0]
        JtW = Jp.transpose(1, 2) * self._task_w
        M = JtW @ Jp  # [K, J, J]
        f = (JtW @ a_att[..., None])[..., 0]  # [K, J]
        # --- world obstacles: one leaf per robot sphere; a leaf beyond both the push and the
        # brake range adds exactly nothing, so only spheres some copy has within range are built
        x_w = d_w - c.obstacle_margin
        near = ((x_w < max(c.brake_range, c.push_range)).any(0)).nonzero()[:, 0]
        Jd = self.jac.along(axes, a_x_p, spheres[:, near], normal[:, near], self.jac.sphere_mask[near])
        x_all, J_all = x_w[:, near], Jd
        S = spheres.shape[1]
        inv_range = torch.cat([ep.inv_push_range[near], ep.inv_push_range[S:]])
        # --- self collision: each arm sphere and its nearest allowed partner
        if ep.self_pairs is not None:
            sp = ep.self_pairs
            d_self, partner, n_ab = sp.nearest(spheres)
            clearance = torch.minimum(clearance, d_self.amin(-1))
            xa = spheres.index_select(1, sp.arm)
            xb = torch.gather(spheres, 1, partner[..., None].expand(-1, -1, 3))
            mask = self.jac.sphere_mask
            Js = self.jac.along(axes, a_x_p, xa, n_ab, mask[sp.arm]) - self.jac.along(
                axes, a_x_p, xb, n_ab, mask[partner]
            )
            x_all = torch.cat([x_all, d_self - c.self_margin], 1)
            J_all = torch.cat([J_all, Js], 1)
        M, f = self._distance_leaves(M, f, x_all, J_all, qd, inv_range)
        # --- joint limits: leaves x = q - lo and x = hi - q (Jacobians +-1)
        x_lo = (q - self._lo).clamp(min=1e-3)
        x_hi = (self._hi - q).clamp(min=1e-3)
        inv_m = 1.0 / c.limit_margin
        b_lo = (1.0 / x_lo - inv_m).clamp(min=0)
        b_hi = (1.0 / x_hi - inv_m).clamp(min=0)
        g_lo = c.limit_metric * b_lo * (1.5 - 0.5 * torch.tanh(qd / 0.05))
        g_hi = c.limit_metric * b_hi * (1.5 + 0.5 * torch.tanh(qd / 0.05))
        a_lo = c.limit_gain * b_lo + qd.clamp(max=0).square() / x_lo
        a_hi = c.limit_gain * b_hi + qd.clamp(min=0).square() / x_hi
        diag = g_lo + g_hi + self._reg
        f = f + g_lo * a_lo - g_hi * a_hi
        # --- hand spring to theta_p, arm posture (null space)
        a_hand = c.hand_gain * (ep.theta_p - q[:, A:]) - c.hand_damping * qd[:, A:]
        a_post = c.posture_gain * (ep.q_rest[:, :A] - q[:, :A]) - 2.0 * math.sqrt(c.posture_gain) * qd[:, :A]
        f = f + self._reg * torch.cat([a_post, a_hand], -1)
        M = M + torch.diag_embed(diag)
        # M is a sum of PSD leaf metrics plus a positive diagonal: Cholesky
        qdd = torch.cholesky_solve(f[..., None], torch.linalg.cholesky_ex(M).L)[..., 0]
        # --- speed-dependent damping of the arm
        excess = ((qd.abs() / self._vmax).amax(-1) - c.speed_fraction).clamp(min=0)
        beta = c.damping + c.speed_damping * excess
        qdd = qdd - torch.where(self._arm, beta[:, None], torch.zeros_like(qd)) * qd
        return qdd, clearance, fk.palm

    # ---------------------------------------------------------------- rollout
    def _plan(
        self, q_start: np.ndarray, targets: PlanTargets, world: object, checker: object
    ) -> tuple[np.ndarray, float, dict[str, float]]:
        c = self.config
        assert isinstance(checker, CollisionChecker)
        if self.backend == "fused":
            traj, touched_np, timings = self._rollout_fused(q_start, targets, checker)
        else:
            traj, touched_np, timings = self._rollout_torch(q_start, targets, world, checker)
        K, J = len(targets), self.robot.n_joints
        stride = max(1, int(math.ceil((traj.shape[1] - 1) / (c.max_waypoints - 1))))
        idx = np.arange(0, traj.shape[1], stride)
        if idx[-1] != traj.shape[1] - 1:  # keep the terminal state; a shorter last gap is
            idx = np.append(idx, traj.shape[1] - 1)  # only a slower last segment
        traj = traj[:, idx]
        if c.hold_before_collision:
            t1 = time.perf_counter()
            # the costly dense check only where the rollout came close to something, or where
            # the terminal state collides (finger-finger pairs are not watched during the rollout)
            suspect = touched_np | np.asarray(checker.in_collision(traj[:, -1]))
            traj, cut = hold_before_first_collision(traj, checker, candidates=suspect)
            timings["hold_check_s"] = time.perf_counter() - t1
            timings["n_cut"] = float(cut.sum())
        assert traj.shape[0] == K and traj.shape[2] == J
        return traj, c.dt * stride, timings

    def _rollout_fused(
        self, q_start: np.ndarray, targets: PlanTargets, checker: CollisionChecker
    ) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
        """The compiled rollout: (states [K, steps + 1, J], touched [K], timings)."""
        c = self.config
        assert self._packed is not None
        t_setup = time.perf_counter()
        tree = self._packed
        K, J, A = len(targets), self.robot.n_joints, self.robot.n_arm
        lo, hi = self.robot.joint_limits
        pairs = SelfPairs.from_checker(checker, torch.float64, torch.device("cpu"))
        pw = PackedWorld.from_checker(checker, tree, pairs)
        cfg = config_vector(c, reach=c.brake_range + c.obstacle_margin + 0.01, margin=checker.margin)
        n_steps = int(math.ceil(c.horizon_s / c.dt))
        min_steps = int(math.ceil(c.min_time_s / c.dt))
        states = np.empty((K, n_steps + 1, J))
        end = np.zeros(K, dtype=np.int64)
        touched = np.zeros(K, dtype=np.bool_)
        f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
        T = targets.Ts_world_palm
        reg = np.where(np.arange(J) < A, c.posture_metric, 1.0)
        task_w = np.array([1.0, 1.0, 1.0] + [c.rotation_weight] * 3)
        t0 = time.perf_counter()
        rollout(  # type: ignore[call-arg]
            f64(q_start), f64(T[:, :3, 3]), f64(T[:, :3, :3]),
            f64(np.clip(targets.thetas_pre, lo[A:], hi[A:])),
            *tree.kernel_args,
            *pw.kernel_args,
            f64(lo), f64(hi), f64(self.robot.velocity_limits * c.velocity_scale), reg, task_w, A, cfg,
            n_steps, min_steps, c.check_every, states, end, touched,
        )  # fmt: skip
        t1 = time.perf_counter()
        steps = int(end.max()) if K else 0
        for k in range(K):  # a copy that came to rest holds its state
            states[k, end[k] + 1 : steps + 1] = states[k, end[k]]
        timings = {
            "setup_s": t0 - t_setup,
            "rollout_s": t1 - t0,
            "steps": float(steps),
            "copy_steps": float(end.sum()),
        }
        return states[:, : steps + 1], touched, timings

    def _rollout_torch(
        self, q_start: np.ndarray, targets: PlanTargets, world: object, checker: CollisionChecker
    ) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
        """The batched tensor rollout: (states [K, steps + 1, J], touched [K], timings)."""
        c = self.config
        timings: dict[str, float] = {}
        t_setup = time.perf_counter()
        K, A = len(targets), self.robot.n_arm
        world_chk = planning_checker(checker, world, self.device, self.dtype)
        t = self.tkin._t
        lo, hi = self.robot.joint_limits
        q = t(np.tile(q_start, (K, 1)))
        pairs = SelfPairs.from_checker(checker, self.dtype, self.device)
        S = len(self.robot.collision_spheres)
        inv_range = np.full(S, 1.0 / c.push_range)
        if pairs is not None:
            inv_range = np.concatenate([inv_range, np.full(len(pairs), 1.0 / c.self_push_range)])
        ep = _Episode(
            target_p=t(targets.Ts_world_palm[:, :3, 3]),
            target_R=t(targets.Ts_world_palm[:, :3, :3]),
            theta_p=t(np.clip(targets.thetas_pre, lo[A:], hi[A:])),
            q_rest=q.clone(),
            world=world_chk,
            reach=c.brake_range + c.obstacle_margin + 0.01,
            self_pairs=pairs,
            inv_push_range=t(inv_range),
        )
        qd = torch.zeros_like(q)
        resting = torch.zeros(K, dtype=torch.bool, device=self.device)
        touched = torch.zeros(K, dtype=torch.bool, device=self.device)
        n_steps = int(math.ceil(c.horizon_s / c.dt))
        min_steps = int(math.ceil(c.min_time_s / c.dt))
        states = [q]
        palm_prev = self.tkin.forward(q).palm
        window = c.check_every * c.dt
        act = torch.arange(K, device=self.device)  # copies still moving: only these are computed
        ep_act = ep
        t0 = time.perf_counter()
        timings["setup_s"] = t0 - t_setup
        steps, copy_steps = 0, 0
        with torch.inference_mode():  # the trajectories leave as numpy
            for step in range(1, n_steps + 1):
                qa, qda = q[act], qd[act]
                qdd, clearance, palm = self._accel(qa, qda, ep_act)
                copy_steps += len(act)
                touched[act] |= clearance < 1e-3
                qda = qda + qdd * c.dt
                over = (qda.abs() / self._vmax).amax(-1, keepdim=True).clamp(min=1.0)
                qda = qda / over  # scaled into the velocity limits, direction kept
                q_new = qa + qda * c.dt
                q_cl = torch.minimum(torch.maximum(q_new, self._lo), self._hi)
                qda = torch.where(q_cl != q_new, torch.zeros_like(qda), qda)
                q, qd = q.index_copy(0, act, q_cl), qd.index_copy(0, act, qda)
                states.append(q)
                steps = step
                if step % c.check_every == 0:
                    prev = palm_prev[act]
                    palm_prev = palm_prev.index_copy(0, act, palm)
                    if step < min_steps:
                        continue
                    still = qda.abs().amax(-1) < c.rest_velocity
                    still &= qdd.abs().amax(-1) < c.rest_acceleration
                    # the palm has stopped (null-space drift of the arm does not change the grasp)
                    moved = (palm[:, :3, 3] - prev[:, :3, 3]).norm(dim=-1)
                    dR = palm[:, :3, :3] @ prev[:, :3, :3].transpose(1, 2)
                    turned = rotation_vector_torch(dR).norm(dim=-1)
                    parked = moved < c.rest_palm_speed * window
                    parked &= turned < c.rest_palm_angular_speed * window
                    parked &= qda[:, A:].abs().amax(-1) < c.rest_hand_velocity
                    calm = still | parked
                    # arrived (see FabricsConfig.arrive_position)
                    e_pos = (ep_act.target_p - palm[:, :3, 3]).norm(dim=-1)
                    e_rot = rotation_vector_torch(ep_act.target_R @ palm[:, :3, :3].transpose(1, 2))
                    e_hand = (q_cl[:, A:] - ep_act.theta_p).abs().amax(-1)
                    arrived = (e_pos < c.arrive_position) & (e_rot.norm(dim=-1) < c.arrive_rotation)
                    arrived &= (moved < c.arrive_palm_speed * window) & (e_hand < c.arrive_hand)
                    calm |= arrived
                    if bool(calm.any()):
                        resting[act[calm]] = True
                        qd[act[calm]] = 0.0
                        act = act[~calm]
                        if not len(act):
                            break
                        ep_act = ep.select(act)
        timings["rollout_s"] = time.perf_counter() - t0
        timings["steps"] = float(steps)
        timings["copy_steps"] = float(copy_steps)
        traj = torch.stack(states, 1).cpu().numpy().astype(np.float64)  # [K, steps + 1, J]
        return traj, touched.cpu().numpy(), timings

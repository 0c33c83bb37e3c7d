"""The fabrics rollout's torch backend: all K copies integrated together as one batch of
tensors (CUDA, and the reference the compiled CPU rollout is tested against).

The policy is the package's (`fpte.planning.fabrics`). Jacobians are analytic (hinge axes and
anchors from the differentiable FK of the robot core) and contracted with the surface normals
by two batched matrix products, so nothing of size K x S x J x 3 is formed and nothing loops
over K.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
import torch

from fpte.planning.collision.checker import CollisionChecker
from fpte.planning.collision.torch import SelfPairs, planning_checker, world_distances
from fpte.planning.fabrics.config import FabricsConfig
from fpte.planning.planner import PlanTargets
from fpte.robot.core import RobotCore
from fpte.robot.rotations import rotation_vector_torch
from fpte.robot.torch_kinematics import HingeJacobians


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


class TorchFabrics:
    """The tensor rollout of one planner's robot core, config, device and dtype."""

    def __init__(
        self, core: RobotCore, config: FabricsConfig, device: torch.device, dtype: torch.dtype
    ) -> None:
        robot = core.robot
        self.robot, self.config, self.device, self.dtype = robot, config, device, dtype
        self.tkin = core.torch(dtype, device)
        self.jac = HingeJacobians(robot, self.tkin)
        t = self.tkin._t
        lo, hi = robot.joint_limits
        self._lo, self._hi = t(lo), t(hi)
        self._vmax = t(robot.velocity_limits * config.velocity_scale)
        self._arm = torch.zeros(robot.n_joints, dtype=torch.bool, device=device)
        self._arm[: robot.n_arm] = True
        c = config
        w = [1.0, 1.0, 1.0] + [c.rotation_weight] * 3
        self._task_w = torch.tensor(w, dtype=dtype, device=device)
        self._reg = t(np.where(np.arange(robot.n_joints) < robot.n_arm, c.posture_metric, 1.0))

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

    def rollout(
        self,
        q_start: np.ndarray,
        targets: PlanTargets,
        world: object,
        checker: CollisionChecker,
        vias: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
        """The batched tensor rollout: (states [K, steps + 1, J], touched [K], timings);
        ``vias`` as `fpte.planning.fabrics.cpu.rollout_cpu` takes them."""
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
        # the poses each copy is pulled to in turn: its vias, then its target
        n_via = np.zeros(K, dtype=np.int64) if vias is None else np.asarray(vias[1], dtype=np.int64)
        V = targets.Ts_world_palm[:, None] if vias is None else vias[0]
        seq = np.concatenate([V, targets.Ts_world_palm[:, None]], axis=1)  # [K, V + 1, 4, 4]
        seq[np.arange(K), n_via] = targets.Ts_world_palm
        seq_p, seq_R = t(seq[:, :, :3, 3]), t(seq[:, :, :3, :3])
        vi = torch.zeros(K, dtype=torch.long, device=self.device)
        n_via_t = torch.as_tensor(n_via, device=self.device)
        T_goal = seq[:, 0]

        def next_pose(ep: _Episode, rows: torch.Tensor) -> _Episode:
            """The episode with the copies ``rows`` pulled to the pose after their current one."""
            vi[rows] += 1
            return replace(
                ep,
                target_p=ep.target_p.index_copy(0, rows, seq_p[rows, vi[rows]]),
                target_R=ep.target_R.index_copy(0, rows, seq_R[rows, vi[rows]]),
            )

        ep = _Episode(
            target_p=t(T_goal[:, :3, 3]),
            target_R=t(T_goal[:, :3, :3]),
            theta_p=t(np.clip(targets.thetas_pre, lo[A:], hi[A:])),
            q_rest=q.clone(),
            world=world_chk,
            reach=c.distance_reach,
            self_pairs=pairs,
            inv_push_range=t(inv_range),
        )
        qd = torch.zeros_like(q)
        resting = torch.zeros(K, dtype=torch.bool, device=self.device)
        touched = torch.zeros(K, dtype=torch.bool, device=self.device)
        horizon = c.horizon_s + (c.via.extra_horizon_s if vias is not None and c.via is not None else 0.0)
        n_steps = int(math.ceil(horizon / c.dt))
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
                on_via = vi[act] < n_via_t[act] if vias is not None else None
                if on_via is not None and bool(on_via.any()):  # near its via: on to the next pose
                    assert c.via is not None
                    e_p = (ep_act.target_p - palm[:, :3, 3]).norm(dim=-1)
                    dR = ep_act.target_R @ palm[:, :3, :3].transpose(1, 2)
                    e_r = rotation_vector_torch(dR).norm(dim=-1)
                    switch = on_via & (e_p < c.via.switch_position) & (e_r < c.via.switch_rotation)
                    if bool(switch.any()):
                        ep = next_pose(ep, act[switch])
                        ep_act = ep.select(act)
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
                    stalled = calm & (vi[act] < n_via_t[act])  # short of a via: on to the next pose
                    if vias is not None and bool(stalled.any()):
                        ep = next_pose(ep, act[stalled])
                        ep_act = ep.select(act)
                        calm &= ~stalled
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

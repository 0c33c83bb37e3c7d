"""Execute grasps in physics, K copies of the scene at once through `mujoco.batch`.

Each copy tracks its own arm + hand joint trajectory with the position actuators, closes the
hand along a cubic spline theta_p -> theta_g, raises the finger stiffness, lifts the palm
straight up and holds. A copy succeeds when its object ends the hold at least
``success_height`` above where it started and still touches the hand. Contacts are recorded
from the scene's contact sensors: robot-object before closing (unintended contact), hand-table
and robot-obstacle at any time, and the deepest penetration. A copy whose simulation diverges
(NaN, blow-up, MuJoCo's instability reset) is reported as diverged and never as a success.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from mujoco.batch import Batch

from fpte.errors import ConfigError, JointLimitError, ShapeError, TrajectoryError
from fpte.robot.kinematics import BatchKinematics
from fpte.scene.scene import Scene


@dataclass(frozen=True)
class ExecutionConfig:
    """Timing and thresholds of the grasp-execution script (seconds, metres)."""

    control_dt: float = 0.004  # controls are updated every control_dt
    settle_after_approach: float = 0.2
    close_time: float = 0.5
    settle_after_close: float = 0.15
    stiffness_gain: float = 4.0  # finger kp multiplier once the hand has closed
    lift_height: float = 0.15
    lift_time: float = 0.8
    hold_time: float = 0.6
    success_height: float = 0.10  # object z rise at the end of the hold
    max_speed: float = 50.0  # |qvel| above this (rad/s or m/s) counts as a blow-up
    lift_damping: float = 0.02  # damped least squares lambda of the lift's differential IK
    nthread: int = 0  # threads of the batch (0: all CPUs)

    def validate(self) -> None:
        for name in ("control_dt", "close_time", "lift_time", "lift_height", "success_height"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"ExecutionConfig.{name} must be positive")
        if self.success_height > self.lift_height:
            raise ConfigError("ExecutionConfig.success_height cannot exceed lift_height")


@dataclass(frozen=True)
class ExecutionResult:
    """Per-copy outcome of K executed grasps."""

    success: np.ndarray  # [K] bool: lifted and held, not diverged
    diverged: np.ndarray  # [K] bool
    object_rise: np.ndarray  # [K] m, object z at the end minus at the start (NaN if diverged)
    object_in_hand: np.ndarray  # [K] bool: hand touches the object at the end
    unintended_contact: np.ndarray  # [K] bool: robot touched the object before closing
    hand_table_contact: np.ndarray  # [K] bool: hand touched the table at any time
    robot_obstacle_contact: np.ndarray  # [K] bool
    robot_table_contact_approach: np.ndarray  # [K] bool: robot touched the table while approaching
    max_penetration: np.ndarray  # [K] m, deepest robot penetration into object/table/obstacles
    q_terminal: np.ndarray  # [K, J] measured joints at the end of the approach
    Ts_world_palm_terminal: np.ndarray  # [K, 4, 4] measured palm pose at the end of the approach
    tracking_error: np.ndarray  # [K] rad, max |q - q_cmd| at the end of the approach
    diverged_reason: tuple[str, ...] = field(default=())

    def __len__(self) -> int:
        return len(self.success)

    @property
    def success_rate(self) -> float:
        return float(np.mean(self.success)) if len(self) else 0.0


def _check_trajectories(scene: Scene, qs: np.ndarray, thetas_grasp: np.ndarray) -> None:
    J, H = scene.robot.n_joints, scene.robot.n_hand
    if qs.ndim != 3 or qs.shape[2] != J or qs.shape[1] < 1:
        raise TrajectoryError(f"trajectories must be [K, T, J={J}] with T >= 1, got {qs.shape}")
    if thetas_grasp.shape != (qs.shape[0], H):
        raise TrajectoryError(f"thetas_grasp must be [K={qs.shape[0]}, H={H}], got {thetas_grasp.shape}")
    if not np.all(np.isfinite(qs)) or not np.all(np.isfinite(thetas_grasp)):
        raise TrajectoryError("trajectories and thetas_grasp must be finite (found NaN or inf)")
    try:
        scene.robot.check_configuration(qs, "trajectory")
        lo, hi = scene.robot.joint_limits
        scene.robot.check_configuration(
            np.concatenate(
                [
                    np.broadcast_to(lo[: scene.robot.n_arm], (len(qs), scene.robot.n_arm)),
                    thetas_grasp,
                ],
                1,
            ),
            "thetas_grasp",
        )
    except (JointLimitError, ShapeError) as exc:
        raise TrajectoryError(str(exc)) from exc


def smoothstep_cubic(s: np.ndarray) -> np.ndarray:
    """The cubic spline with zero end velocities on [0, 1]: 3 s^2 - 2 s^3."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


class GraspExecutor:
    """Runs grasp attempts in K physics copies of one scene."""

    def __init__(self, scene: Scene, cfg: ExecutionConfig | None = None) -> None:
        self.scene = scene
        self.cfg = cfg or ExecutionConfig()
        self.cfg.validate()
        m = scene.model
        self.dt = float(m.opt.timestep)
        self.substeps = max(1, int(round(self.cfg.control_dt / self.dt)))
        self._kin = BatchKinematics(scene.robot, scene.T_world_base, nthread=1)
        self._batch: Batch | None = None
        self._nsim = 0
        r = scene.robot
        self._hand_acts = scene.robot_actuators[r.n_arm :]
        self._arm_acts = scene.robot_actuators[: r.n_arm]
        # position actuators apply kp (ctrl - q) - kv qdot; shifting the set-point by (kv / kp) v
        # turns that into kp (q_ref - q) + kv (v - qdot): velocity feed-forward, no ramp lag
        acts = scene.robot_actuators
        self._ff = -m.actuator_biasprm[acts, 2] / np.maximum(m.actuator_gainprm[acts, 0], 1e-9)

    def _batch_for(self, K: int) -> Batch:
        if self._batch is None or self._nsim != K:
            self._batch = Batch(self.scene.model, nsim=K, nthread=self.cfg.nthread)
            self._nsim = K
        return self._batch

    def execute(
        self,
        trajectories: np.ndarray,
        traj_dt: float,
        thetas_grasp: np.ndarray,
        object_index: int = 0,
        qpos_start: np.ndarray | None = None,
        approach_only: bool = False,
    ) -> ExecutionResult:
        """Execute K grasps.

        trajectories [K, T, J]: arm + hand joint waypoints ``traj_dt`` seconds apart, starting at
        the robot's start state; the hand part of the last waypoint is theta_p.
        thetas_grasp [K, H]: the grasp joints the hand closes to.
        qpos_start [nq]: the full scene state to start from (default: the settled scene with the
        robot at the trajectory's first waypoint).
        approach_only: track the trajectories and stop (no closing or lifting; success is False).
        """
        qs = np.asarray(trajectories, dtype=float)
        thetas_grasp = np.asarray(thetas_grasp, dtype=float)
        _check_trajectories(self.scene, qs, thetas_grasp)
        if traj_dt <= 0 or not np.isfinite(traj_dt):
            raise TrajectoryError(f"traj_dt must be a positive number of seconds, got {traj_dt}")
        sc, cfg, r = self.scene, self.cfg, self.scene.robot
        K, T, _ = qs.shape
        b = self._batch_for(K)
        qpos, qvel, ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        time_, sens = b.bind("time"), b.bind("sensordata")
        act = b.bind("act") if sc.model.na else None
        gain = b.expand("actuator_gainprm")
        bias = b.expand("actuator_biasprm")
        gain[:] = sc.model.actuator_gainprm
        bias[:] = sc.model.actuator_biasprm
        q0 = sc.qpos_init if qpos_start is None else np.asarray(qpos_start, dtype=float)
        if q0.shape != (sc.model.nq,) or not np.all(np.isfinite(q0)):
            raise TrajectoryError(
                f"qpos_start must be a finite [nq={sc.model.nq}] scene state, got shape {q0.shape}"
            )
        qpos[:] = q0
        qpos[:, sc.robot_qadr] = qs[:, 0]
        qvel[:] = 0.0
        time_[:] = 0.0
        if act is not None:
            act[:] = 0.0
        ctrl[:] = 0.0
        ctrl[:, sc.robot_actuators] = qs[:, 0]
        b.forward()

        sa = sc.sensor_adr
        i_robj, i_hobj = sa[f"robot_obj{object_index}"], sa[f"hand_obj{object_index}"]
        i_rtab, i_htab, i_robs = sa["robot_table"], sa["hand_table"], sa["robot_obstacle"]
        oz = sc.object_qadr[object_index] + 2
        z_start = qpos[:, oz].copy()

        diverged = np.zeros(K, bool)
        reasons = [""] * K
        unintended = np.zeros(K, bool)
        hand_table = np.zeros(K, bool)
        robot_obst = np.zeros(K, bool)
        robot_table_approach = np.zeros(K, bool)
        max_pen = np.zeros(K)
        last_time = np.zeros(K)

        def step(approach: bool) -> None:
            # sensors and contacts come from the last substep's forward pass (as in mj_step)
            b.step(nstep=self.substeps)
            s = sens
            # divergence: NaN, blow-up, or MuJoCo's automatic reset (time goes back)
            bad = ~np.all(np.isfinite(qpos), axis=1) | ~np.all(np.isfinite(qvel), axis=1)
            bad |= np.max(np.abs(np.nan_to_num(qvel, nan=np.inf)), axis=1) > cfg.max_speed
            bad |= time_[:] < last_time - 1e-9
            for k in np.flatnonzero(bad & ~diverged):
                reasons[k] = b.error(int(k)) or "non-finite or exploding state"
            diverged[:] |= bad
            last_time[:] = time_
            if approach:
                unintended[:] |= s[:, i_robj] > 0
                robot_table_approach[:] |= s[:, i_rtab] > 0
                max_pen[:] = np.maximum(max_pen, np.where(s[:, i_robj] > 0, -s[:, i_robj + 1], 0.0))
            hand_table[:] |= s[:, i_htab] > 0
            robot_obst[:] |= s[:, i_robs] > 0
            for i in (i_rtab, i_robs):
                max_pen[:] = np.maximum(max_pen, np.where(s[:, i] > 0, -s[:, i + 1], 0.0))

        cdt = self.substeps * self.dt
        # 1. approach: linear interpolation of the waypoints at the control rate
        t_end = (T - 1) * traj_dt
        n_app = int(np.ceil(t_end / cdt)) if T > 1 else 0
        vel = np.diff(qs, axis=1) / traj_dt if T > 1 else np.zeros((K, 1, qs.shape[2]))
        for c in range(1, n_app + 1):
            u = min(c * cdt / traj_dt, T - 1 - 1e-12)
            i0 = int(np.floor(u))
            w = u - i0
            q_ref = (1 - w) * qs[:, i0] + w * qs[:, min(i0 + 1, T - 1)]
            v_ref = vel[:, min(i0, vel.shape[1] - 1)] if c < n_app else 0.0
            ctrl[:, sc.robot_actuators] = q_ref + self._ff * v_ref
            step(True)
        ctrl[:, sc.robot_actuators] = qs[:, -1]
        for _ in range(int(round(cfg.settle_after_approach / cdt))):
            step(True)
        q_terminal = qpos[:, sc.robot_qadr].copy()
        tracking_error = np.max(np.abs(q_terminal - qs[:, -1]), axis=1)
        T_palm_terminal = self._kin.forward(q_terminal).Ts_world_palm
        if approach_only:
            return ExecutionResult(
                success=np.zeros(K, bool),
                diverged=diverged.copy(),
                object_rise=np.where(diverged, np.nan, qpos[:, oz] - z_start),
                object_in_hand=(sens[:, i_hobj] > 0) & ~diverged,
                unintended_contact=unintended,
                hand_table_contact=hand_table,
                robot_obstacle_contact=robot_obst,
                robot_table_contact_approach=robot_table_approach,
                max_penetration=max_pen,
                q_terminal=q_terminal,
                Ts_world_palm_terminal=T_palm_terminal,
                tracking_error=tracking_error,
                diverged_reason=tuple(reasons),
            )
        # 2. close along a cubic spline theta_p -> theta_g
        theta_p = qs[:, -1, r.n_arm :]
        n_close = max(1, int(round(cfg.close_time / cdt)))
        for c in range(1, n_close + 1):
            s = smoothstep_cubic(np.array(c / n_close))
            ctrl[:, self._hand_acts] = theta_p + s * (thetas_grasp - theta_p)
            step(False)
        for _ in range(int(round(cfg.settle_after_close / cdt))):
            step(False)
        # 3. raise the finger stiffness
        gain[:, self._hand_acts, 0] *= cfg.stiffness_gain
        bias[:, self._hand_acts, 1] *= cfg.stiffness_gain
        bias[:, self._hand_acts, 2] *= np.sqrt(cfg.stiffness_gain)
        for _ in range(int(round(0.1 / cdt))):
            step(False)
        # 4. lift the palm straight up with differential IK on the commanded arm joints
        q_cmd = qs[:, -1].copy()
        q_cmd[:, r.n_arm :] = thetas_grasp
        n_lift = max(1, int(round(cfg.lift_time / cdt)))
        vz = cfg.lift_height / (n_lift * cdt)
        lo, hi = r.joint_limits
        for _ in range(n_lift):
            jac = self._kin.jacobians(q_cmd).jac_palm[:, :, : r.n_arm]  # [K, 6, A]
            v = np.zeros((K, 6))
            v[:, 2] = vz * cdt
            JJt = jac @ np.swapaxes(jac, 1, 2) + cfg.lift_damping**2 * np.eye(6)
            dq = np.einsum("kij,kj->ki", np.swapaxes(jac, 1, 2), np.linalg.solve(JJt, v[..., None])[..., 0])
            q_cmd[:, : r.n_arm] = np.clip(q_cmd[:, : r.n_arm] + dq, lo[: r.n_arm], hi[: r.n_arm])
            ctrl[:, self._arm_acts] = q_cmd[:, : r.n_arm] + self._ff[: r.n_arm] * dq / cdt
            step(False)
        # 5. hold
        ctrl[:, self._arm_acts] = q_cmd[:, : r.n_arm]
        for _ in range(int(round(cfg.hold_time / cdt))):
            step(False)
        rise = np.where(diverged, np.nan, qpos[:, oz] - z_start)
        in_hand = (sens[:, i_hobj] > 0) & ~diverged
        success = ~diverged & in_hand & (np.nan_to_num(rise, nan=-1.0) >= cfg.success_height)
        return ExecutionResult(
            success=success,
            diverged=diverged.copy(),
            object_rise=rise,
            object_in_hand=in_hand,
            unintended_contact=unintended,
            hand_table_contact=hand_table,
            robot_obstacle_contact=robot_obst,
            robot_table_contact_approach=robot_table_approach,
            max_penetration=max_pen,
            q_terminal=q_terminal,
            Ts_world_palm_terminal=T_palm_terminal,
            tracking_error=tracking_error,
            diverged_reason=tuple(reasons),
        )

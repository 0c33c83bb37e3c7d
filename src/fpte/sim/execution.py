"""Execute grasps in physics, K copies of the scene at once through `mujoco.batch`.

Each copy tracks its own arm + hand joint trajectory with the position actuators, closes the
hand along a cubic spline theta_p -> theta_g, raises the finger stiffness, lifts the palm
straight up, holds, and is then disturbed: a force of ``disturb_accel`` times the object's
mass pushes the object along +-x, +-y, +-z in turn (what moving the arm briskly does to a held
object). Hand-object contacts run at the pair coefficients of `fpte.sim.materials`, lowered
to ``margin_friction`` of them from the start of the hold on, and MuJoCo's noslip solver makes
that friction Coulomb's (no creep inside the cone). A copy succeeds when, at the end of the
disturbance, its object

* is at least ``success_height`` above where it started and does not touch the table,
* touches at least ``min_finger_contacts`` fingers (a palm alone carries nothing sideways),
* has moved no more than ``max_slip`` relative to the palm during the disturbance,
* is not penetrated by the hand deeper than ``max_end_penetration`` (a deep overlap holds by
  solver artefact, not by friction).

The same criteria at the end of the hold, before the disturbance, are kept as
``held_before_disturbance``. Contacts are recorded
from the scene's contact sensors: robot-object before closing (unintended contact), hand-table
and robot-obstacle at any time, and the deepest penetration. A copy whose simulation diverges
(NaN, blow-up, MuJoCo's instability reset) is reported as diverged and never as a success.

Every copy runs on its own clock: its approach ends at its own last moving waypoint (planners
pad short trajectories by repeating the last one), and its remaining phases follow at once. At
each control tick only the copies that still have work are stepped, so a copy costs the
physics steps of its own script (``ExecutionResult.sim_steps``), whatever the other copies do.

Reading order: `GraspExecutor.execute` checks the attempts and hands them to a `_ScriptRun`,
which resets the copies, runs the ticks (`_ScriptRun.run`: each tick sets the controls of every
running copy by its phase, steps, observes contacts) and reads the label (`_ScriptRun.result`).
The phases are its methods in script order (`track`, `settle`, `close`, `stiffen`, `lift`,
`hold`, `disturb`); what each copy has done so far is one `CopyState`.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import numpy as np
from mujoco.batch import Batch

from fpte.errors import ConfigError, JointLimitError, ShapeError, TrajectoryError
from fpte.robot.kinematics import BatchKinematics
from fpte.robot.lbr4_allegro import FINGERS
from fpte.robot.numba_kinematics import PackedTree
from fpte.scene.scene import Scene
from fpte.sim.materials import HandMaterials
from fpte.sim.overhead import lift_joint_step

# the phases of a copy's script, in order
APPROACH, SETTLE, CLOSE, SETTLE_CLOSED, STIFFEN, LIFT, HOLD, DISTURB = range(8)
PHASES = ("approach", "settle", "close", "settle_closed", "stiffen", "lift", "hold", "disturb")
# the disturbance's push directions (world frame), one after another
DISTURB_DIRECTIONS = np.array(
    [[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]]
)
STIFFEN_TIME = 0.1  # s between raising the finger stiffness and the lift
# the version of the success labels this script writes: 3 = hand-object friction per pair of
# materials, a 0.7x friction margin from the hold on, 1 g pushes of 0.5 s, noslip, <= 3 mm
# overlap (docs/physics.md). Data jobs store it beside their records.
LABELS_VERSION = 3
MOVING_TOL = 1e-9  # a waypoint this close (max over joints) to the final one is padding


@dataclass(frozen=True)
class ExecutionConfig:
    """Timing and thresholds of the grasp-execution script (seconds, metres)."""

    control_dt: float = 0.004  # controls are updated every control_dt
    settle_after_approach: float = 0.2
    close_time: float = 0.5
    settle_after_close: float = 0.15
    # finger kp multiplier once the hand has closed: the squeeze; the torque stays capped at
    # the joint rating (Gains.hand_force_limit), see docs/physics.md
    stiffness_gain: float = 4.0
    lift_height: float = 0.15
    lift_time: float = 0.8
    hold_time: float = 0.6
    success_height: float = 0.10  # object z rise at the end of the disturbance
    # under an obstacle (a shelf's top board, `fpte.sim.overhead.lift_room`): the lift rises
    # until the robot or the object would come within lift_clearance of an obstacle (at least
    # min_lift, at most lift_height), then the palm withdraws withdraw_distance horizontally
    # toward the robot's base in the rest of lift_time (0: it stays); such a copy's success
    # height is success_height scaled by its lift's share of lift_height. False: the straight
    # lift everywhere
    adapt_lift_to_obstacles: bool = True
    lift_clearance: float = 0.02
    min_lift: float = 0.03
    withdraw_distance: float = 0.0
    # disturbance: disturb_accel * object mass along each of DISTURB_DIRECTIONS for
    # disturb_step_time seconds each (0: no disturbance). 1 g: an arm that starts or stops a
    # 1 m/s motion in 0.1 s, or turns the object over
    disturb_accel: float = 9.81
    disturb_step_time: float = 0.5
    max_slip: float = 0.03  # m, object motion relative to the palm during the disturbance
    min_finger_contacts: int = 2  # fingers (thumb included) touching the object at the end
    max_end_penetration: float = 0.003  # m, deepest hand-object overlap allowed at the end
    # the friction margin: from the start of the hold on, every hand-object coefficient is
    # this fraction of its pair value (fpte.sim.materials), so a positive holds and survives
    # the disturbance with 30 % less friction than it was lifted with
    margin_friction: float = 0.7
    # iterations of MuJoCo's noslip solver after the main solver: it removes the slow creep
    # of soft frictional constraints, so a contact inside its friction cone sticks and one
    # outside it slides (Coulomb), whatever impratio does
    noslip_iterations: int = 10
    friction_scale: float = 1.0  # all hand-object pair coefficients x this (sensitivity)
    friction_cap: float = float("inf")  # and at most this (a harsh re-run: 0.5)
    max_speed: float = 50.0  # |qvel| above this (rad/s or m/s) counts as a blow-up
    lift_damping: float = 0.02  # damped least squares lambda of the lift's differential IK
    nthread: int = 0  # threads of the batch (0: all CPUs)
    # stop stepping a copy once its label is decided (diverged, or no hand-object contact
    # before or after the lift): see GraspExecutor.execute
    early_stop: bool = True

    def validate(self) -> None:
        for name in ("control_dt", "close_time", "lift_time", "lift_height", "success_height", "min_lift"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"ExecutionConfig.{name} must be positive")
        for name in (
            "disturb_accel",
            "disturb_step_time",
            "max_slip",
            "max_end_penetration",
            "noslip_iterations",
            "lift_clearance",
            "withdraw_distance",
        ):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"ExecutionConfig.{name} must be a finite number >= 0, got {v}")
        if not 0 <= self.min_finger_contacts <= 4:
            raise ConfigError(
                f"ExecutionConfig.min_finger_contacts must lie in 0..4, got {self.min_finger_contacts}"
            )
        for name in ("margin_friction", "friction_scale", "friction_cap"):
            v = getattr(self, name)
            if not v > 0:
                raise ConfigError(f"ExecutionConfig.{name} must be > 0, got {v}")
        if self.success_height > self.lift_height:
            raise ConfigError("ExecutionConfig.success_height cannot exceed lift_height")
        if self.min_lift > self.lift_height:
            raise ConfigError("ExecutionConfig.min_lift cannot exceed lift_height")


@dataclass(frozen=True)
class ExecutionResult:
    """Per-copy outcome of K executed grasps."""

    success: np.ndarray  # [K] bool: lifted, held through the disturbance, not diverged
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
    # [K, 4] fingers (index, middle, ring, thumb) touching the object at the end
    finger_contacts: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), bool))
    palm_only_contact: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    object_table_contact_end: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    end_penetration: np.ndarray = field(default_factory=lambda: np.zeros(0))  # [K] m, >= 0
    slip: np.ndarray = field(default_factory=lambda: np.zeros(0))  # [K] m during the disturbance
    # [K] the success criteria held at the end of the hold, before the disturbance
    held_before_disturbance: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    # [K] physics steps (mj_step calls) each copy took; "the end" above is where it stopped
    sim_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    physics_s: float = 0.0  # wall time spent inside MuJoCo's batched step, all copies together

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


def _check_start_index(start_index: np.ndarray | None, K: int, T: int) -> np.ndarray:
    if start_index is None:
        return np.zeros(K, int)
    s = np.asarray(start_index)
    if s.shape != (K,) or not np.issubdtype(s.dtype, np.integer):
        raise TrajectoryError(f"start_index must be [K={K}] integers, got {s.dtype} {s.shape}")
    if np.any(s < 0) or np.any(s > T - 1):
        raise TrajectoryError(f"start_index must lie in [0, T-1={T - 1}], got {s.min()}..{s.max()}")
    return s.astype(int)


def motion_end(qs: np.ndarray, tol: float = MOVING_TOL) -> np.ndarray:
    """qs [K, T, J] -> [K] index of each trajectory's last moving waypoint.

    That is the waypoint where the motion arrives: one past the last waypoint that differs
    from the final one by more than ``tol`` in any joint, 0 for a trajectory that never moves.
    The waypoints after it only repeat the final one (padding).
    """
    moving = np.any(np.abs(qs - qs[:, -1:]) > tol, axis=2)  # [K, T]
    T = qs.shape[1]
    last = T - 1 - np.argmax(moving[:, ::-1], axis=1)  # last moving index where any
    return np.where(moving.any(axis=1), last + 1, 0)


def smoothstep_cubic(s: np.ndarray) -> np.ndarray:
    """The cubic spline with zero end velocities on [0, 1]: 3 s^2 - 2 s^3."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


@dataclass(frozen=True)
class PhaseSchedule:
    """Per-copy phase table, in control ticks: copy k runs phase p (`PHASES`) during the global
    ticks ``[bounds[k, p], bounds[k, p + 1])`` and has no work left from ``bounds[k, -1]`` on."""

    bounds: np.ndarray  # [K, len(PHASES) + 1] int

    @classmethod
    def build(cls, n_approach: np.ndarray, lengths: tuple[int, ...]) -> PhaseSchedule:
        """n_approach [K] approach ticks per copy; lengths: ticks of the later phases."""
        n = np.column_stack([n_approach, np.broadcast_to(lengths, (len(n_approach), len(lengths)))])
        return cls(np.concatenate([np.zeros((len(n), 1), int), np.cumsum(n, axis=1)], axis=1))

    @property
    def end(self) -> np.ndarray:
        return self.bounds[:, -1]

    def phase(self, t: int) -> np.ndarray:
        """[K] the phase each copy runs at tick t (meaningful where t < end)."""
        return np.sum(self.bounds[:, 1:-1] <= t, axis=1)

    def starts(self, t: int, p: int) -> np.ndarray:
        """[K] whether phase p begins at tick t (also when it lasts no tick)."""
        return self.bounds[:, p] == t

    def ends_after(self, t: int, p: int) -> np.ndarray:
        """[K] whether tick t is the last before phase p ends (also when it lasts no tick)."""
        return self.bounds[:, p + 1] == t + 1


@dataclass(frozen=True)
class _ContactSensors:
    """Addresses in ``sensordata`` of the contact sensors about one object (`Scene.sensor_adr`).
    Each sensor's first value is > 0 when the contact is found; where kept, the next one is the
    signed distance of its deepest contact (negative: penetration)."""

    robot_obj: int
    hand_obj: int
    robot_table: int
    hand_table: int
    robot_obstacle: int
    table_obj: int
    fingers: np.ndarray  # [4] each finger subtree (FINGERS) with the object

    @classmethod
    def of(cls, scene: Scene, i: int) -> _ContactSensors:
        sa = scene.sensor_adr
        return cls(
            robot_obj=sa[f"robot_obj{i}"],
            hand_obj=sa[f"hand_obj{i}"],
            robot_table=sa["robot_table"],
            hand_table=sa["hand_table"],
            robot_obstacle=sa["robot_obstacle"],
            table_obj=sa[f"table_obj{i}"],
            fingers=np.array([sa[f"{f}_obj{i}"] for f in FINGERS]),
        )

    @property
    def found(self) -> np.ndarray:
        """[5] the sensors read after every step: robot-object, robot-table, hand-table,
        robot-obstacle, hand-object."""
        return np.array(
            [self.robot_obj, self.robot_table, self.hand_table, self.robot_obstacle, self.hand_obj]
        )


@dataclass(frozen=True)
class _Attempts:
    """The K attempts of one `GraspExecutor.execute` call, fixed while it runs."""

    qs: np.ndarray  # [K, T, J] waypoints
    vel: np.ndarray  # [K, T-1, J] the approach's velocity reference, per segment
    traj_dt: float
    start: np.ndarray  # [K] first waypoint simulated
    motion_end: np.ndarray  # [K] last moving waypoint (`motion_end`)
    thetas_grasp: np.ndarray  # [K, H]
    sched: PhaseSchedule
    approach_only: bool

    @property
    def thetas_pre(self) -> np.ndarray:  # [K, H] the hand at the end of the approach
        return self.qs[:, -1, -self.thetas_grasp.shape[1] :]


@dataclass
class CopyState:
    """What each of the K copies has done so far; updated in place as the copies are stepped."""

    z_start: np.ndarray  # [K] object height at the start
    q_cmd: np.ndarray  # [K, J] commanded joints once closed: the lift moves its arm part
    q_terminal: np.ndarray  # [K, J] measured joints at the end of the approach + settle
    at_terminal: np.ndarray  # [K] bool: q_terminal is recorded
    touching: np.ndarray  # [K] bool: hand-object contact at the copy's last step
    diverged: np.ndarray  # [K] bool
    reasons: list[str]  # [K] why a copy diverged ("" where it did not)
    stopped: np.ndarray  # [K] bool: early stop, no longer stepped before its script's end
    last_time: np.ndarray  # [K] the copy's simulation time after its last step
    unintended: np.ndarray  # [K] bool: robot-object contact before closing
    robot_table_approach: np.ndarray  # [K] bool: robot-table contact before closing
    hand_table: np.ndarray  # [K] bool
    robot_obstacle: np.ndarray  # [K] bool
    max_penetration: np.ndarray  # [K] m
    held_before: np.ndarray  # [K] bool: the success criteria at the end of the hold
    rel_start: np.ndarray  # [K, 3] object in the palm frame when the disturbance starts
    sim_steps: np.ndarray  # [K] physics steps taken
    physics_s: float = 0.0

    @classmethod
    def start(cls, z_start: np.ndarray, q_cmd: np.ndarray, q_now: np.ndarray, touching: np.ndarray,
              at_terminal: np.ndarray) -> CopyState:  # fmt: skip
        K = len(z_start)
        return cls(
            z_start=z_start,
            q_cmd=q_cmd,
            q_terminal=q_now,
            at_terminal=at_terminal,
            touching=touching,
            diverged=np.zeros(K, bool),
            reasons=[""] * K,
            stopped=np.zeros(K, bool),
            last_time=np.zeros(K),
            unintended=np.zeros(K, bool),
            robot_table_approach=np.zeros(K, bool),
            hand_table=np.zeros(K, bool),
            robot_obstacle=np.zeros(K, bool),
            max_penetration=np.zeros(K),
            held_before=np.zeros(K, bool),
            rel_start=np.full((K, 3), np.nan),
            sim_steps=np.zeros(K, int),
        )


@dataclass(frozen=True)
class _TickPlan:
    """Which copies a tick steps and which phase each runs. It changes only at a bound of the
    phase table or when a copy stops, so it is rebuilt then and reused in between."""

    run: np.ndarray  # [K] bool
    ids: np.ndarray  # the running copies
    pre_close: np.ndarray  # [K] bool: the copy runs its approach or the settle after it
    by_phase: tuple[np.ndarray, ...]  # the running copies in each phase of PHASES

    @classmethod
    def at(cls, sched: PhaseSchedule, stopped: np.ndarray, t: int) -> _TickPlan:
        run = ~stopped & (t < sched.end)
        phase = np.where(run, sched.phase(t), -1)  # -1: not stepped at this tick
        by_phase = tuple(np.flatnonzero(phase == p) for p in range(len(PHASES)))
        return cls(run, np.flatnonzero(run), phase <= SETTLE, by_phase)


class _ScriptRun:
    """One execution of the script on K copies of a batch: the phases, each a method that
    writes the controls (or forces) of the copies it concerns, the step, and the label."""

    def __init__(self, ex: GraspExecutor, b: Batch, att: _Attempts, object_index: int) -> None:
        sc = ex.scene
        self.ex, self.b, self.att, self.cfg = ex, b, att, ex.cfg
        self.cdt = ex.substeps * ex.dt
        self.sensors = _ContactSensors.of(sc, object_index)
        self.object_index = object_index
        self.qpos, self.qvel, self.ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        self.time, self.sens, self.qfrc = b.bind("time"), b.bind("sensordata"), b.bind("qfrc_applied")
        self.site_xpos, self.site_xmat = b.bind("site_xpos"), b.bind("site_xmat")
        self.gain, self.bias = b.expand("actuator_gainprm"), b.expand("actuator_biasprm")
        self.friction = b.expand("geom_friction")
        mu_object = float(sc.model.geom_friction[np.atleast_1d(sc.object_geoms[object_index])[0], 0])
        self.pair_friction = tuple(
            min(self.cfg.friction_scale * mu, self.cfg.friction_cap)
            for mu in ex.materials.pair_friction(mu_object)
        )  # (fingertip pad, link or palm) against this object
        self.palm_site = sc.model.site(sc.robot.palm_site).id
        body = sc.object_body_ids[object_index]
        self.oq = sc.object_qadr[object_index]  # the object's free joint: position, quaternion
        self.odof = int(sc.model.body_dofadr[body])
        self.push = self.cfg.disturb_accel * float(sc.model.body_mass[body])
        self.n_push = max(ex._n_disturb_step(), 1)  # ticks per push direction
        bounds = att.sched.bounds
        self.n_close = bounds[:, CLOSE + 1] - bounds[:, CLOSE]
        self._plan_lift(bounds[:, LIFT + 1] - bounds[:, LIFT])
        self.state: CopyState

    def _plan_lift(self, n_lift: np.ndarray) -> None:
        """Per copy: the palm's displacement per lift tick, straight up for the first n_up
        ticks and then withdrawing (`ExecutionConfig.adapt_lift_to_obstacles`), and the height
        its object must rise."""
        cfg, att, K = self.cfg, self.att, len(n_lift)
        n = np.maximum(n_lift, 1)
        self.up_step = np.zeros((K, 6))  # palm displacement per tick, straight up
        self.up_step[:, 2] = cfg.lift_height / (n * self.cdt) * self.cdt
        self.withdraw_step = np.zeros((K, 6))
        self.n_up = n.copy()
        self.success_height = np.full(K, cfg.success_height)
        if not cfg.adapt_lift_to_obstacles or att.approach_only or len(self.ex.scene.obstacle_geoms) == 0:
            return
        from fpte.sim.overhead import lift_room, world_boxes

        sc = self.ex.scene
        q_grasp = att.qs[:, -1].copy()
        q_grasp[:, sc.robot.n_arm :] = att.thetas_grasp
        b_lo, b_hi = world_boxes(sc, np.asarray(sc.object_geoms[self.object_index]))
        room = lift_room(
            sc.robot, q_grasp, world_boxes(sc, np.asarray(sc.obstacle_geoms)), (b_lo.min(0), b_hi.max(0)),
            cfg.lift_height, int(n.max()), cfg.lift_damping, cfg.lift_clearance, self.ex._palm_jacobian,
            self.ex._kin,
        )  # fmt: skip
        lift = np.clip(room, cfg.min_lift, cfg.lift_height)
        short = lift < cfg.lift_height
        if not short.any():
            return
        k = np.flatnonzero(short)
        total = lift[k] + cfg.withdraw_distance
        self.n_up[k] = np.clip(np.round(n[k] * lift[k] / total), 1, n[k]).astype(int)
        self.up_step[k, 2] = lift[k] / self.n_up[k]
        palm = self.ex._palm_poses(att.qs[k, -1])[:, :2, 3]
        back = sc.T_world_base[:2, 3] - palm  # toward the robot's base, horizontally
        back /= np.maximum(np.linalg.norm(back, axis=1, keepdims=True), 1e-9)
        n_back = np.maximum(n[k] - self.n_up[k], 1)
        self.withdraw_step[k, :2] = back * (cfg.withdraw_distance / n_back)[:, None]
        self.success_height[k] = cfg.success_height * lift[k] / cfg.lift_height

    def reset(self, q0: np.ndarray) -> None:
        """All copies at the scene state q0 with the robot at its first simulated waypoint
        (moving with the trajectory's velocity there), actuators at their model gains."""
        sc, att, b = self.ex.scene, self.att, self.b
        qs, s0 = att.qs, att.start
        rows = np.arange(len(qs))
        self.gain[:] = sc.model.actuator_gainprm
        self.bias[:] = sc.model.actuator_biasprm
        self.friction[:] = sc.model.geom_friction
        self.friction[:, self.ex.materials.tip_geoms, 0] = self.pair_friction[0]
        self.friction[:, self.ex.materials.link_geoms, 0] = self.pair_friction[1]
        self.qpos[:] = q0
        self.qpos[:, sc.robot_qadr] = qs[rows, s0]
        self.qvel[:] = 0.0
        starts_moving = (s0 > 0) & (s0 < att.motion_end)
        if starts_moving.any():
            k = np.flatnonzero(starts_moving)
            self.qvel[k[:, None], sc.robot_dofadr] = att.vel[k, s0[k]]
        self.time[:] = 0.0
        if sc.model.na:
            b.bind("act")[:] = 0.0
        b.bind("qacc_warmstart")[:] = 0.0  # a reused batch must not remember the last call
        self.qfrc[:] = 0.0
        self.ctrl[:] = 0.0
        self.ctrl[:, sc.robot_actuators] = qs[rows, s0]
        b.forward()
        q_cmd = qs[:, -1].copy()
        q_cmd[:, sc.robot.n_arm :] = att.thetas_grasp
        self.state = CopyState.start(
            z_start=self.qpos[:, self.oq + 2].copy(),
            q_cmd=q_cmd,
            q_now=self.qpos[:, sc.robot_qadr].copy(),
            touching=self.sens[:, self.sensors.hand_obj] > 0,
            at_terminal=att.sched.bounds[:, SETTLE + 1] == 0,
        )

    # the phases, in script order -------------------------------------------------------------

    def track(self, t: int, k: np.ndarray) -> None:
        """Approach: the waypoints linearly interpolated at the control rate, with velocity
        feed-forward; at the last tick the velocity reference is zero."""
        att, T = self.att, self.att.qs.shape[1]
        c = t + 1
        u = np.minimum(att.start[k] + c * self.cdt / att.traj_dt, att.motion_end[k] - 1e-12)
        i0 = np.floor(u).astype(int)
        w = (u - i0)[:, None]
        q_ref = (1 - w) * att.qs[k, i0] + w * att.qs[k, np.minimum(i0 + 1, T - 1)]
        last = (c >= att.sched.bounds[k, APPROACH + 1])[:, None]
        v_ref = np.where(last, 0.0, att.vel[k, np.minimum(i0, T - 2)])
        self.ctrl[k[:, None], self.ex.scene.robot_actuators] = q_ref + self.ex._ff * v_ref

    def settle(self, k: np.ndarray) -> None:
        """Hold the final waypoint (from the start of the settle on)."""
        self.ctrl[k[:, None], self.ex.scene.robot_actuators] = self.att.qs[k, -1]

    def close(self, t: int, k: np.ndarray) -> None:
        """Close the hand along the cubic spline theta_p -> theta_g."""
        att = self.att
        sp = smoothstep_cubic((t - att.sched.bounds[k, CLOSE] + 1) / self.n_close[k])[:, None]
        th_p = att.thetas_pre[k]
        self.ctrl[k[:, None], self.ex._hand_acts] = th_p + sp * (att.thetas_grasp[k] - th_p)

    def stiffen(self, k: np.ndarray) -> None:
        """Raise the finger stiffness (kp x gain, kv x sqrt(gain)); the torque cap stays."""
        g, acts, k2 = self.cfg.stiffness_gain, self.ex._hand_acts, k[:, None]
        self.gain[k2, acts, 0] *= g
        self.bias[k2, acts, 1] *= g
        self.bias[k2, acts, 2] *= np.sqrt(g)

    def lift(self, t: int, k: np.ndarray) -> None:
        """Move the palm straight up, then (a lift shortened by an obstacle overhead)
        horizontally toward the robot: damped least squares on the commanded arm joints."""
        ex, A, q_cmd = self.ex, self.ex.scene.robot.n_arm, self.state.q_cmd
        lo, hi = ex.scene.robot.joint_limits
        jac = ex._palm_jacobian(q_cmd[k])[:, :, :A]  # [n, 6, A]
        rising = (t - self.att.sched.bounds[k, LIFT]) < self.n_up[k]
        step = np.where(rising[:, None], self.up_step[k], self.withdraw_step[k])
        dq = lift_joint_step(jac, step, self.cfg.lift_damping)
        q_cmd[k, :A] = np.clip(q_cmd[k, :A] + dq, lo[:A], hi[:A])
        self.ctrl[k[:, None], ex._arm_acts] = q_cmd[k, :A] + ex._ff[:A] * dq / self.cdt

    def hold(self, k: np.ndarray) -> None:
        """Stay where the lift ended, with the hand's friction lowered to the margin."""
        self.ctrl[k[:, None], self.ex._arm_acts] = self.state.q_cmd[k, : self.ex.scene.robot.n_arm]
        self.friction[k[:, None], self.ex.materials.hand_geoms, 0] *= self.cfg.margin_friction

    def disturb(self, t: int, k: np.ndarray) -> None:
        """Push the object along each of DISTURB_DIRECTIONS in turn (the others: no force)."""
        self.qfrc[:, self.odof : self.odof + 3] = 0.0
        if len(k):
            j = np.minimum(
                (t - self.att.sched.bounds[k, DISTURB]) // self.n_push, len(DISTURB_DIRECTIONS) - 1
            )
            self.qfrc[k, self.odof : self.odof + 3] = self.push * DISTURB_DIRECTIONS[j]

    # stepping and observing ----------------------------------------------------------------

    def run(self) -> None:
        """Step the copies tick by tick until none has work left (see `GraspExecutor.execute`)."""
        sched, st = self.att.sched, self.state
        n_ticks = int(sched.end.max(initial=0))
        # whether a phase starts or ends at a tick changes only at a bound of the phase table
        at_bound = np.zeros(n_ticks + 2, bool)
        at_bound[np.clip(sched.bounds.ravel(), 0, n_ticks + 1)] = True
        plan: _TickPlan | None = None
        for t in range(n_ticks):
            if plan is None or at_bound[t]:
                plan = _TickPlan.at(sched, st.stopped, t)
                if not plan.run.any():
                    break
            self._controls(t, plan, bool(at_bound[t]))
            t_step = time.perf_counter()
            self.b.step(ids=plan.ids, nstep=self.ex.substeps)
            st.physics_s += time.perf_counter() - t_step
            st.sim_steps[plan.ids] += self.ex.substeps
            newly_diverged = self._observe(plan.run, plan.pre_close)
            if at_bound[t + 1]:  # some copy ends a phase after this tick
                self._record_phase_ends(t, plan.run)
            if self.cfg.early_stop and self._stop_decided(t, plan.run, newly_diverged, bool(at_bound[t + 1])):
                plan = None

    def _controls(self, t: int, plan: _TickPlan, at_bound: bool) -> None:
        """Each running copy's controls for tick t, by its phase. A phase that sets a value
        once does so at its first tick, which is a bound."""
        sched, ph = self.att.sched, plan.by_phase
        if len(ph[APPROACH]):
            self.track(t, ph[APPROACH])
        if at_bound and (m := plan.run & sched.starts(t, SETTLE)).any():
            self.settle(np.flatnonzero(m))
        if len(ph[CLOSE]):
            self.close(t, ph[CLOSE])
        if at_bound and (m := plan.run & sched.starts(t, STIFFEN)).any():
            self.stiffen(np.flatnonzero(m))
        if len(ph[LIFT]):
            self.lift(t, ph[LIFT])
        if at_bound and (m := plan.run & sched.starts(t, HOLD)).any():
            self.hold(np.flatnonzero(m))
        self.disturb(t, ph[DISTURB])

    def _observe(self, stepped: np.ndarray, pre_close: np.ndarray) -> bool:
        """Divergence and contacts of the copies just stepped (stepped [K]; pre_close [K]: the
        copy has not started closing). The others' derived fields are stale (unchanged since
        their last step) and masked out. Returns whether a copy newly diverged."""
        st, s, qvel = self.state, self.sensors, self.qvel
        # sensors and contacts come from the last substep's forward pass (as in mj_step)
        # divergence: NaN, blow-up, or MuJoCo's automatic reset (time goes back)
        bad = ~np.isfinite(self.qpos).all(axis=1) | ~np.isfinite(qvel).all(axis=1)
        bad |= np.abs(qvel).max(axis=1) > self.cfg.max_speed
        bad |= self.time < st.last_time - 1e-9
        bad &= stepped
        new = np.flatnonzero(bad & ~st.diverged).tolist()
        for k in new:
            st.reasons[k] = self.b.error(k) or "non-finite or exploding state"
        st.diverged |= bad
        np.copyto(st.last_time, self.time, where=stepped)
        f = (self.sens[:, s.found] > 0) & stepped[:, None]  # [K, 5] robj, rtab, htab, robs, hobj
        st.unintended |= f[:, 0] & pre_close
        st.robot_table_approach |= f[:, 1] & pre_close
        st.hand_table |= f[:, 2]
        st.robot_obstacle |= f[:, 3]
        np.copyto(st.touching, f[:, 4], where=stepped)
        f[:, 0] &= pre_close  # object penetration only before closing
        dist = self.sens[:, [s.robot_obj + 1, s.robot_table + 1, s.robot_obstacle + 1]]
        pen = np.where(f[:, [0, 1, 3]], -dist, 0.0)
        np.maximum(st.max_penetration, pen.max(axis=1), out=st.max_penetration)
        return bool(new)

    def _record_phase_ends(self, t: int, run: np.ndarray) -> None:
        """The measured joints of copies whose settle ends after tick t; the criteria and the
        object's place in the palm of copies whose hold ends (the disturbance starts)."""
        sched, st = self.att.sched, self.state
        done = run & sched.ends_after(t, SETTLE)
        st.q_terminal[done] = self.qpos[done][:, self.ex.scene.robot_qadr]
        st.at_terminal |= done
        if (held := run & sched.ends_after(t, HOLD)).any():
            st.held_before[held] = self.criteria()[0][held]
            st.rel_start[held] = self.object_in_palm()[held]

    def _stop_decided(self, t: int, run: np.ndarray, newly_diverged: bool, bound_next: bool) -> bool:
        """Stop the copies whose label is decided (`GraspExecutor.execute`); whether any did."""
        st, sched = self.state, self.att.sched
        changed = False
        if newly_diverged:
            st.stopped |= st.diverged
            changed = True
        if not self.att.approach_only and bound_next:
            ends = sched.ends_after(t, STIFFEN) | sched.ends_after(t, LIFT) | sched.ends_after(t, HOLD)
            if (stop := run & ~st.touching & ends).any():
                st.stopped |= stop
                changed = True
        return changed

    # the label -------------------------------------------------------------------------------

    def object_in_palm(self) -> np.ndarray:
        """[K, 3] object position in the palm frame (from the last forward pass)."""
        R = self.site_xmat[:, self.palm_site].reshape(-1, 3, 3)
        return np.einsum(
            "kji,kj->ki", R, self.qpos[:, self.oq : self.oq + 3] - self.site_xpos[:, self.palm_site]
        )

    def criteria(self) -> tuple[np.ndarray, ...]:
        """Success criteria at the current state, all copies (see the module doc): (ok,
        fingers [K, 4], palm only, object on the table, hand-object penetration)."""
        cfg, s, sens = self.cfg, self.sensors, self.sens
        fingers = sens[:, s.fingers] > 0
        hand = sens[:, s.hand_obj] > 0
        pen = np.where(hand, np.maximum(-sens[:, s.hand_obj + 1], 0.0), 0.0)
        on_table = sens[:, s.table_obj] > 0
        rise_now = np.nan_to_num(self.qpos[:, self.oq + 2] - self.state.z_start, nan=-1.0)
        ok = (
            ~self.state.diverged
            & hand
            & (rise_now >= self.success_height)
            & ~on_table
            & (fingers.sum(axis=1) >= cfg.min_finger_contacts)
            & (pen <= cfg.max_end_penetration)
        )
        return ok, fingers, hand & ~fingers.any(axis=1), on_table, pen

    def result(self) -> ExecutionResult:
        """The outcome of every copy where it stopped."""
        st, sc, att = self.state, self.ex.scene, self.att
        div = st.diverged
        # a copy that stopped before the end of its settle: its state where it stopped
        st.q_terminal[~st.at_terminal] = self.qpos[~st.at_terminal][:, sc.robot_qadr]
        tracking_error = np.max(np.abs(st.q_terminal - att.qs[:, -1]), axis=1)
        ok_end, fingers, palm_only, on_table, pen_end = self.criteria()
        slip = np.linalg.norm(self.object_in_palm() - st.rel_start, axis=1)
        slip = np.where(np.isfinite(slip), slip, np.inf)  # never reached the disturbance: inf
        if att.approach_only:
            success = np.zeros(len(div), bool)
        else:
            success = ok_end & (slip <= self.cfg.max_slip) & ~div
        return ExecutionResult(
            success=success,
            diverged=div.copy(),
            object_rise=np.where(div, np.nan, self.qpos[:, self.oq + 2] - st.z_start),
            object_in_hand=st.touching & ~div,
            unintended_contact=st.unintended,
            hand_table_contact=st.hand_table,
            robot_obstacle_contact=st.robot_obstacle,
            robot_table_contact_approach=st.robot_table_approach,
            max_penetration=st.max_penetration,
            q_terminal=st.q_terminal,
            Ts_world_palm_terminal=self.ex._palm_poses(st.q_terminal),
            tracking_error=tracking_error,
            diverged_reason=tuple(st.reasons),
            sim_steps=st.sim_steps,
            physics_s=st.physics_s,
            finger_contacts=fingers & ~div[:, None],
            palm_only_contact=palm_only & ~div,
            object_table_contact_end=on_table & ~div,
            end_penetration=np.where(div, 0.0, pen_end),
            slip=slip,
            held_before_disturbance=st.held_before & ~div,
        )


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
        self.materials = HandMaterials.of(scene)
        self._model = copy.copy(m)  # the scene's model with this script's solver options
        self._model.opt.noslip_iterations = self.cfg.noslip_iterations
        # the lift's palm Jacobian from the compiled tree: microseconds, not a MuJoCo forward pass
        self._palm_jacobian = PackedTree.from_robot(scene.robot, scene.T_world_base).palm_jacobian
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
            self._batch = Batch(self._model, nsim=K, nthread=self.cfg.nthread)
            self._nsim = K
        return self._batch

    def _n_disturb_step(self) -> int:
        if self.cfg.disturb_accel <= 0:
            return 0
        return int(round(self.cfg.disturb_step_time / (self.substeps * self.dt)))

    def _palm_poses(self, q: np.ndarray) -> np.ndarray:
        """q [K, J] -> [K, 4, 4] palm poses; NaN where q is not finite (a diverged copy)."""
        T_palm = np.full((len(q), 4, 4), np.nan)
        finite = np.isfinite(q).all(axis=1)
        if finite.all():
            T_palm = self._kin.forward(q).Ts_world_palm
        elif finite.any():
            T_palm[finite] = self._kin.forward(q[finite]).Ts_world_palm
        return T_palm

    def schedule(
        self, qs: np.ndarray, traj_dt: float, start_index: np.ndarray, approach_only: bool = False
    ) -> PhaseSchedule:
        """The per-copy phase table of trajectories qs [K, T, J] started at start_index [K]."""
        cfg = self.cfg
        cdt = self.substeps * self.dt
        moving = motion_end(qs) - start_index
        n_app = np.ceil(np.maximum(moving, 0) * traj_dt / cdt).astype(int)
        lengths: tuple[int, ...] = (
            int(round(cfg.settle_after_approach / cdt)),
            max(1, int(round(cfg.close_time / cdt))),
            int(round(cfg.settle_after_close / cdt)),
            int(round(STIFFEN_TIME / cdt)),
            max(1, int(round(cfg.lift_time / cdt))),
            int(round(cfg.hold_time / cdt)),
            self._n_disturb_step() * len(DISTURB_DIRECTIONS),
        )
        if approach_only:
            lengths = lengths[:1] + (0,) * (len(lengths) - 1)
        return PhaseSchedule.build(n_app, lengths)

    def execute(
        self,
        trajectories: np.ndarray,
        traj_dt: float,
        thetas_grasp: np.ndarray,
        object_index: int = 0,
        qpos_start: np.ndarray | None = None,
        approach_only: bool = False,
        start_index: np.ndarray | None = None,
    ) -> ExecutionResult:
        """Execute K grasps.

        trajectories [K, T, J]: arm + hand joint waypoints ``traj_dt`` seconds apart, starting at
        the robot's start state; the hand part of the last waypoint is theta_p. Copy k's
        approach ends at its last moving waypoint (`motion_end`); the repeated final waypoints
        of a padded trajectory cost nothing.
        thetas_grasp [K, H]: the grasp joints the hand closes to.
        qpos_start [nq]: the full scene state to start from (default: the settled scene with the
        robot at the trajectory's first waypoint).
        approach_only: track the trajectories and stop (no closing or lifting; success is False).
        start_index [K] ints in [0, T-1]: copy k starts at waypoint ``start_index[k]``, with the
        trajectory's velocity there (the finite difference to the next waypoint; 0 at waypoint
        0, where the robot is at rest, and from the last moving waypoint on), instead of at
        waypoint 0 at rest. For skipping a free-space part of the approach that the caller
        knows to be collision-free: the object and table are not simulated against it.

        With ``ExecutionConfig.early_stop`` a copy is no longer stepped once its label is
        decided, and its outcome (object_rise, object_in_hand, contacts, ...) is the one where it
        stopped; contacts after that are not recorded. It stops (a) as soon as it diverges,
        which is never a success; (b) at the end of stiffening, right before the lift, if the
        hand does not touch the object; (c) at the end of the lift, or (d) of the hold, if the hand
        does not touch the object (the same argument as (c): nothing moves the hand up after it).
        Why (b) and (c) cannot change a label: a success needs the object at least
        ``success_height`` above its start and touching the hand at the end of the hold, and
        only the robot can raise it. From the end of stiffening on, the fingers hold their final
        stiffened closing command and the hand only moves straight up (lift), then stays put
        (hold). (b) A closed hand that does not touch the object carries nothing, and moving up,
        away from an object that rests on the table below it, it does not reach it again. (c) An
        object the raised hand does not touch at the end of the lift is not carried: it falls or
        lies on the table, below a hand that no longer moves. The only way around both is an
        object caught from below without touching it first (fingers hooked under a handle at a
        distance), which closing the fingers onto the object's surface does not produce.
        """
        qs = np.asarray(trajectories, dtype=float)
        thetas_grasp = np.asarray(thetas_grasp, dtype=float)
        _check_trajectories(self.scene, qs, thetas_grasp)
        if traj_dt <= 0 or not np.isfinite(traj_dt):
            raise TrajectoryError(f"traj_dt must be a positive number of seconds, got {traj_dt}")
        sc = self.scene
        K, T, _ = qs.shape
        s0 = _check_start_index(start_index, K, T)
        q0 = sc.qpos_init if qpos_start is None else np.asarray(qpos_start, dtype=float)
        if q0.shape != (sc.model.nq,) or not np.all(np.isfinite(q0)):
            raise TrajectoryError(
                f"qpos_start must be a finite [nq={sc.model.nq}] scene state, got shape {q0.shape}"
            )
        att = _Attempts(
            qs=qs,
            vel=np.diff(qs, axis=1) / traj_dt,
            traj_dt=traj_dt,
            start=s0,
            motion_end=motion_end(qs),
            thetas_grasp=thetas_grasp,
            sched=self.schedule(qs, traj_dt, s0, approach_only),
            approach_only=approach_only,
        )
        script = _ScriptRun(self, self._batch_for(K), att, object_index)
        script.reset(q0)
        script.run()
        return script.result()

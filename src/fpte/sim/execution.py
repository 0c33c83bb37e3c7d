"""Execute grasps in physics, K copies of the scene at once through `mujoco.batch`.

Each copy tracks its own arm + hand joint trajectory with the position actuators, closes the
hand along a cubic spline theta_p -> theta_g, raises the finger stiffness, lifts the palm
straight up, holds, and is then disturbed: a force of ``disturb_accel`` times the object's
mass pushes the object along +-x, +-y, +-z in turn (what moving the arm briskly does to a held
object). A copy succeeds when, at the end of the disturbance, its object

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

Size: over 500 lines because one batched execution: the closing script, stiffening, lift, hold,
disturbance and the label read the same per-copy state.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from mujoco.batch import Batch

from fpte.errors import ConfigError, JointLimitError, ShapeError, TrajectoryError
from fpte.robot.kinematics import BatchKinematics
from fpte.robot.lbr4_allegro import FINGERS
from fpte.robot.numba_kinematics import HAVE_NUMBA, PackedTree
from fpte.scene.scene import Scene

# the phases of a copy's script, in order
APPROACH, SETTLE, CLOSE, SETTLE_CLOSED, STIFFEN, LIFT, HOLD, DISTURB = range(8)
PHASES = ("approach", "settle", "close", "settle_closed", "stiffen", "lift", "hold", "disturb")
# the disturbance's push directions (world frame), one after another
DISTURB_DIRECTIONS = np.array(
    [[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]]
)
STIFFEN_TIME = 0.1  # s between raising the finger stiffness and the lift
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
    # disturbance: disturb_accel * object mass along each of DISTURB_DIRECTIONS for
    # disturb_step_time seconds each (0: no disturbance). 5 m/s^2 is about 0.5 g, what a
    # held object feels when the arm starts or stops a 0.5 m/s motion in 0.1 s
    disturb_accel: float = 5.0
    disturb_step_time: float = 0.15
    max_slip: float = 0.03  # m, object motion relative to the palm during the disturbance
    min_finger_contacts: int = 2  # fingers (thumb included) touching the object at the end
    max_end_penetration: float = 0.01  # m, deepest hand-object overlap allowed at the end
    max_speed: float = 50.0  # |qvel| above this (rad/s or m/s) counts as a blow-up
    lift_damping: float = 0.02  # damped least squares lambda of the lift's differential IK
    nthread: int = 0  # threads of the batch (0: all CPUs)
    # the lift's palm Jacobian from the compiled tree (fpte.robot.numba_kinematics, where numba
    # is installed; the same numbers to ~1e-15), not a MuJoCo forward pass per control tick.
    # False: MuJoCo's, as data jobs made before it (their labels replay bit for bit)
    compiled_lift: bool = True
    # stop stepping a copy once its label is decided (diverged, or no hand-object contact
    # before or after the lift): see GraspExecutor.execute
    early_stop: bool = True

    def validate(self) -> None:
        for name in ("control_dt", "close_time", "lift_time", "lift_height", "success_height"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"ExecutionConfig.{name} must be positive")
        for name in ("disturb_accel", "disturb_step_time", "max_slip", "max_end_penetration"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"ExecutionConfig.{name} must be a finite number >= 0, got {v}")
        if not 0 <= self.min_finger_contacts <= 4:
            raise ConfigError(
                f"ExecutionConfig.min_finger_contacts must lie in 0..4, got {self.min_finger_contacts}"
            )
        if self.success_height > self.lift_height:
            raise ConfigError("ExecutionConfig.success_height cannot exceed lift_height")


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
        self._palm_jacobian: Callable[[np.ndarray], np.ndarray] = self._kin.palm_jacobian
        if self.cfg.compiled_lift and HAVE_NUMBA:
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
            self._batch = Batch(self.scene.model, nsim=K, nthread=self.cfg.nthread)
            self._nsim = K
        return self._batch

    def _n_disturb_step(self) -> int:
        if self.cfg.disturb_accel <= 0:
            return 0
        return int(round(self.cfg.disturb_step_time / (self.substeps * self.dt)))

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
        sc, cfg, r = self.scene, self.cfg, self.scene.robot
        K, T, _ = qs.shape
        s0 = _check_start_index(start_index, K, T)
        q0 = sc.qpos_init if qpos_start is None else np.asarray(qpos_start, dtype=float)
        if q0.shape != (sc.model.nq,) or not np.all(np.isfinite(q0)):
            raise TrajectoryError(
                f"qpos_start must be a finite [nq={sc.model.nq}] scene state, got shape {q0.shape}"
            )
        sched = self.schedule(qs, traj_dt, s0, approach_only)
        E = motion_end(qs)
        cdt = self.substeps * self.dt
        # the approach's velocity reference, per segment
        vel = np.diff(qs, axis=1) / traj_dt  # [K, T-1, J]
        rows = np.arange(K)

        b = self._batch_for(K)
        qpos, qvel, ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        time_, sens = b.bind("time"), b.bind("sensordata")
        act = b.bind("act") if sc.model.na else None
        gain = b.expand("actuator_gainprm")
        bias = b.expand("actuator_biasprm")
        gain[:] = sc.model.actuator_gainprm
        bias[:] = sc.model.actuator_biasprm
        qpos[:] = q0
        qpos[:, sc.robot_qadr] = qs[rows, s0]
        qvel[:] = 0.0
        starts_moving = (s0 > 0) & (s0 < E)
        if starts_moving.any():
            k = np.flatnonzero(starts_moving)
            qvel[k[:, None], sc.robot_dofadr] = vel[k, s0[k]]
        time_[:] = 0.0
        if act is not None:
            act[:] = 0.0
        b.bind("qacc_warmstart")[:] = 0.0  # a reused batch must not remember the last call
        qfrc = b.bind("qfrc_applied")
        qfrc[:] = 0.0
        ctrl[:] = 0.0
        ctrl[:, sc.robot_actuators] = qs[rows, s0]
        b.forward()

        sa = sc.sensor_adr
        i_robj, i_hobj = sa[f"robot_obj{object_index}"], sa[f"hand_obj{object_index}"]
        i_rtab, i_htab, i_robs = sa["robot_table"], sa["hand_table"], sa["robot_obstacle"]
        i_fingers = np.array([sa[f"{f}_obj{object_index}"] for f in FINGERS])
        i_tobj = sa[f"table_obj{object_index}"]
        oq = sc.object_qadr[object_index]
        oz = oq + 2
        odof = int(sc.model.body_dofadr[sc.object_body_ids[object_index]])
        push = cfg.disturb_accel * float(sc.model.body_mass[sc.object_body_ids[object_index]])
        n_push = max(self._n_disturb_step(), 1)
        palm_site = sc.model.site(r.palm_site).id
        site_xpos, site_xmat = b.bind("site_xpos"), b.bind("site_xmat")
        z_start = qpos[:, oz].copy()

        diverged = np.zeros(K, bool)
        stopped = np.zeros(K, bool)  # early stop: no longer stepped before its script's end
        reasons = [""] * K
        unintended = np.zeros(K, bool)
        hand_table = np.zeros(K, bool)
        robot_obst = np.zeros(K, bool)
        robot_table_approach = np.zeros(K, bool)
        max_pen = np.zeros(K)
        last_time = np.zeros(K)
        touching = sens[:, i_hobj] > 0  # hand-object contact at each copy's last step
        sim_steps = np.zeros(K, int)
        physics_s = 0.0
        # measured joints at the end of each copy's approach + settle
        at_terminal = sched.bounds[:, SETTLE + 1] == 0
        q_terminal = qpos[:, sc.robot_qadr].copy()

        def object_in_palm() -> np.ndarray:
            """[K, 3] object position in the palm frame (from the last forward pass)."""
            R = site_xmat[:, palm_site].reshape(-1, 3, 3)
            return np.einsum("kji,kj->ki", R, qpos[:, oq : oq + 3] - site_xpos[:, palm_site])

        def criteria() -> tuple[np.ndarray, ...]:
            """Success criteria at the current state, all copies (see the module doc)."""
            fingers = sens[:, i_fingers] > 0
            hand = sens[:, i_hobj] > 0
            pen = np.where(hand, np.maximum(-sens[:, i_hobj + 1], 0.0), 0.0)
            on_table = sens[:, i_tobj] > 0
            rise_now = np.nan_to_num(qpos[:, oz] - z_start, nan=-1.0)
            ok = (
                ~diverged
                & hand
                & (rise_now >= cfg.success_height)
                & ~on_table
                & (fingers.sum(axis=1) >= cfg.min_finger_contacts)
                & (pen <= cfg.max_end_penetration)
            )
            return ok, fingers, hand & ~fingers.any(axis=1), on_table, pen

        held_before = np.zeros(K, bool)
        rel_start = np.full((K, 3), np.nan)

        # contact sensors: "found" flags and (where kept) the distance after each
        found_cols = np.array([i_robj, i_rtab, i_htab, i_robs, i_hobj])

        def observe(stepped: np.ndarray, pre_close: np.ndarray) -> bool:
            """Divergence and contacts of the copies just stepped (stepped [K] bool; pre_close [K]:
            the copy has not started closing). The others' derived fields are stale (unchanged
            since their last step) and masked out. Returns whether a copy newly diverged."""
            # sensors and contacts come from the last substep's forward pass (as in mj_step)
            # divergence: NaN, blow-up, or MuJoCo's automatic reset (time goes back)
            bad = ~np.isfinite(qpos).all(axis=1) | ~np.isfinite(qvel).all(axis=1)
            bad |= np.abs(qvel).max(axis=1) > cfg.max_speed
            bad |= time_ < last_time - 1e-9
            bad &= stepped
            new = np.flatnonzero(bad & ~diverged).tolist()
            for k in new:
                reasons[k] = b.error(k) or "non-finite or exploding state"
            diverged[:] |= bad
            np.copyto(last_time, time_, where=stepped)
            f = (sens[:, found_cols] > 0) & stepped[:, None]  # [K, 5] robj, rtab, htab, robs, hobj
            unintended[:] |= f[:, 0] & pre_close
            robot_table_approach[:] |= f[:, 1] & pre_close
            hand_table[:] |= f[:, 2]
            robot_obst[:] |= f[:, 3]
            np.copyto(touching, f[:, 4], where=stepped)
            f[:, 0] &= pre_close  # object penetration only before closing
            pen = np.where(f[:, [0, 1, 3]], -sens[:, [i_robj + 1, i_rtab + 1, i_robs + 1]], 0.0)
            np.maximum(max_pen, pen.max(axis=1), out=max_pen)
            return bool(new)

        theta_p = qs[:, -1, r.n_arm :]
        q_cmd = qs[:, -1].copy()  # the lift's commanded joints
        q_cmd[:, r.n_arm :] = thetas_grasp
        n_close = sched.bounds[:, CLOSE + 1] - sched.bounds[:, CLOSE]
        n_lift = sched.bounds[:, LIFT + 1] - sched.bounds[:, LIFT]
        lift_step = np.zeros((K, 6))  # palm displacement per tick, straight up
        lift_step[:, 2] = cfg.lift_height / (np.maximum(n_lift, 1) * cdt) * cdt
        lo, hi = r.joint_limits
        A = r.n_arm
        robot_acts, arm_acts, hand_acts = sc.robot_actuators, self._arm_acts, self._hand_acts

        # Which copies run and in which phase changes only at a tick in the phase table (a
        # bound) or when a copy stops: the masks are recomputed then and reused in between.
        # ``starts(t, p)`` can hold only at a bound t and ``ends_after(t, p)`` only where t + 1
        # is one, so those tests run only there (the same per-tick numbers, fewer numpy calls).
        n_ticks = int(sched.end.max(initial=0))
        at_bound = np.zeros(n_ticks + 2, bool)
        at_bound[np.clip(sched.bounds.ravel(), 0, n_ticks + 1)] = True
        stale = True
        run = ids = pre_close = k_app = k_close = k_lift = k_dist = np.zeros(0, int)
        for t in range(n_ticks):
            if stale or at_bound[t]:
                run = ~stopped & (t < sched.end)
                if not run.any():
                    break
                phase = np.where(run, sched.phase(t), -1)  # -1: not stepped at this tick
                ids = np.flatnonzero(run)
                pre_close = phase <= SETTLE
                k_app, k_close = np.flatnonzero(phase == APPROACH), np.flatnonzero(phase == CLOSE)
                k_lift, k_dist = np.flatnonzero(phase == LIFT), np.flatnonzero(phase == DISTURB)
                stale = False
            # 1. approach: linear interpolation of the waypoints at the control rate
            if len(k := k_app):
                c = t + 1
                u = np.minimum(s0[k] + c * cdt / traj_dt, E[k] - 1e-12)
                i0 = np.floor(u).astype(int)
                w = (u - i0)[:, None]
                q_ref = (1 - w) * qs[k, i0] + w * qs[k, np.minimum(i0 + 1, T - 1)]
                last = (c >= sched.bounds[k, APPROACH + 1])[:, None]
                v_ref = np.where(last, 0.0, vel[k, np.minimum(i0, T - 2)])
                ctrl[k[:, None], robot_acts] = q_ref + self._ff * v_ref
            # then hold the final waypoint
            if at_bound[t] and (m := run & sched.starts(t, SETTLE)).any():
                k = np.flatnonzero(m)
                ctrl[k[:, None], robot_acts] = qs[k, -1]
            # 2. close along a cubic spline theta_p -> theta_g
            if len(k := k_close):
                sp = smoothstep_cubic((t - sched.bounds[k, CLOSE] + 1) / n_close[k])[:, None]
                ctrl[k[:, None], hand_acts] = theta_p[k] + sp * (thetas_grasp[k] - theta_p[k])
            # 3. raise the finger stiffness
            if at_bound[t] and (m := run & sched.starts(t, STIFFEN)).any():
                k2 = np.flatnonzero(m)[:, None]
                gain[k2, hand_acts, 0] *= cfg.stiffness_gain
                bias[k2, hand_acts, 1] *= cfg.stiffness_gain
                bias[k2, hand_acts, 2] *= np.sqrt(cfg.stiffness_gain)
            # 4. lift the palm straight up with differential IK on the commanded arm joints
            if len(k := k_lift):
                jac = self._palm_jacobian(q_cmd[k])[:, :, :A]  # [n, 6, A]
                JJt = jac @ np.swapaxes(jac, 1, 2) + cfg.lift_damping**2 * np.eye(6)
                y = np.linalg.solve(JJt, lift_step[k][..., None])[..., 0]
                dq = np.einsum("kij,kj->ki", np.swapaxes(jac, 1, 2), y)
                q_cmd[k, :A] = np.clip(q_cmd[k, :A] + dq, lo[:A], hi[:A])
                ctrl[k[:, None], arm_acts] = q_cmd[k, :A] + self._ff[:A] * dq / cdt
            # 5. hold
            if at_bound[t] and (m := run & sched.starts(t, HOLD)).any():
                k = np.flatnonzero(m)
                ctrl[k[:, None], arm_acts] = q_cmd[k, :A]
            # 6. disturb: push the object along each direction in turn
            qfrc[:, odof : odof + 3] = 0.0
            if len(k := k_dist):
                j = np.minimum((t - sched.bounds[k, DISTURB]) // n_push, len(DISTURB_DIRECTIONS) - 1)
                qfrc[k, odof : odof + 3] = push * DISTURB_DIRECTIONS[j]

            t_step = time.perf_counter()
            b.step(ids=ids, nstep=self.substeps)
            physics_s += time.perf_counter() - t_step
            sim_steps[ids] += self.substeps
            newly_diverged = observe(run, pre_close)
            if at_bound[t + 1]:  # some copy ends a phase after this tick
                done = run & sched.ends_after(t, SETTLE)  # the end of the approach + settle
                q_terminal[done] = qpos[done][:, sc.robot_qadr]
                at_terminal |= done
                if (held := run & sched.ends_after(t, HOLD)).any():  # the disturbance starts
                    held_before[held] = criteria()[0][held]
                    rel_start[held] = object_in_palm()[held]
            if cfg.early_stop:
                if newly_diverged:
                    stopped |= diverged
                    stale = True
                if not approach_only and at_bound[t + 1]:
                    ends = sched.ends_after(t, STIFFEN) | sched.ends_after(t, LIFT)
                    if (stop := run & ~touching & (ends | sched.ends_after(t, HOLD))).any():
                        stopped |= stop
                        stale = True

        # a copy that stopped before the end of its settle: its state where it stopped
        q_terminal[~at_terminal] = qpos[~at_terminal][:, sc.robot_qadr]
        tracking_error = np.max(np.abs(q_terminal - qs[:, -1]), axis=1)
        # a copy that diverged may hold no finite joints: its palm pose is NaN, not an error
        T_palm_terminal = np.full((K, 4, 4), np.nan)
        finite = np.isfinite(q_terminal).all(axis=1)
        if finite.all():
            T_palm_terminal = self._kin.forward(q_terminal).Ts_world_palm
        elif finite.any():
            T_palm_terminal[finite] = self._kin.forward(q_terminal[finite]).Ts_world_palm
        rise = np.where(diverged, np.nan, qpos[:, oz] - z_start)
        in_hand = touching & ~diverged
        ok_end, fingers, palm_only, on_table, pen_end = criteria()
        slip = np.linalg.norm(object_in_palm() - rel_start, axis=1)
        slip = np.where(np.isfinite(slip), slip, np.inf)  # never reached the disturbance: inf
        if approach_only:
            success = np.zeros(K, bool)
        else:
            success = ok_end & (slip <= cfg.max_slip) & ~diverged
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
            sim_steps=sim_steps,
            physics_s=physics_s,
            finger_contacts=fingers & ~diverged[:, None],
            palm_only_contact=palm_only & ~diverged,
            object_table_contact_end=on_table & ~diverged,
            end_penetration=np.where(diverged, 0.0, pen_end),
            slip=slip,
            held_before_disturbance=held_before & ~diverged,
        )

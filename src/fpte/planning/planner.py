"""The planner interface: plan(start, K targets, world) -> PlanResult, and the registry.

Every planner plans to all K grasp targets (palm pose T_world_palm plus pre-grasp hand joints
theta_p) at once and returns one trajectory per target, also those that stop short: FPTE
evaluates the grasp at each trajectory's terminal configuration. `reached` says whether the
terminal palm pose is within the threshold (cuRobo's defaults: 0.5 cm, 14 degrees per axis).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple

import numpy as np

from fpte._registry import Registry
from fpte._validate import as_array, config_overrides
from fpte.errors import ConfigError, JointLimitError, PlanningError, ShapeError, StartStateError
from fpte.grasp.frames import as_transform, rotation_error_per_axis_deg
from fpte.planning.backend import resolve_backend
from fpte.robot.core import robot_core
from fpte.robot.robot_model import RobotModel

if TYPE_CHECKING:
    from fpte.planning.collision.checker import CollisionChecker


@dataclass(frozen=True)
class ReachThreshold:
    """A terminal palm pose 'reaches' its target within these errors (cuRobo's defaults)."""

    position_m: float = 0.005
    rotation_deg_per_axis: float = 14.0


@dataclass(frozen=True)
class PlanTargets:
    """K grasp targets in the world frame."""

    Ts_world_palm: np.ndarray  # [K, 4, 4]
    thetas_pre: np.ndarray  # [K, H]

    @classmethod
    def create(cls, Ts_world_palm: np.ndarray, thetas_pre: np.ndarray, n_hand: int) -> PlanTargets:
        T = as_array(Ts_world_palm, (None, 4, 4), "Ts_world_palm")
        try:
            T = as_transform(T, "Ts_world_palm")
        except ShapeError as exc:
            raise PlanningError(f"targets: {exc}") from exc
        th = as_array(thetas_pre, (T.shape[0], n_hand), "thetas_pre")
        if T.shape[0] == 0:
            raise PlanningError("targets: K must be at least 1")
        return cls(T, th)

    def __len__(self) -> int:
        return self.Ts_world_palm.shape[0]


@dataclass(frozen=True)
class PlanResult:
    """One trajectory per target. Trajectories are time-parameterized with a uniform step."""

    planner: str
    trajectories: np.ndarray  # [K, T, J], waypoints dt apart; padded with the terminal state
    dt: float  # seconds between waypoints
    q_terminal: np.ndarray  # [K, J]
    Ts_world_palm_terminal: np.ndarray  # [K, 4, 4]
    position_error: np.ndarray  # [K] m, terminal palm vs target
    rotation_error_deg: np.ndarray  # [K, 3] per axis, terminal palm vs target
    reached: np.ndarray  # [K] bool under `threshold`
    collision_free: np.ndarray  # [K] bool: the whole trajectory is collision-free
    threshold: ReachThreshold
    wall_s: float  # total planning time
    # the backend the plan ran on (`fpte.planning.backend`): "cpu" (the compiled kernels) or
    # "torch" (the tensor code, on the device in ``device``)
    backend: str
    device: str
    timings: dict[str, float] = field(default_factory=dict)
    # the robot is placed at the terminal state instead of moving there (planner "teleport",
    # simulation only): execution starts at the last waypoint, and collision_free is the
    # terminal state's verdict; the trajectory shows the straight line for pictures only
    teleported: bool = False
    # [K] bool: the trajectories whose final dense check has run; None: every one. A plan made
    # with ``defer_check`` leaves the check to `check` / `first_free` (FPTE checks in score
    # order and stops at the first free one); ``collision_free`` is True only where checked
    checked: np.ndarray | None = None
    # the deferred check: trajectory indices [n] -> their collision-free verdicts [n] bool
    deferred: Callable[[np.ndarray], np.ndarray] | None = field(default=None, repr=False, compare=False)

    def __len__(self) -> int:
        return self.trajectories.shape[0]

    @property
    def all_checked(self) -> bool:
        return self.checked is None or bool(self.checked.all())

    def check(self, indices: np.ndarray | Sequence[int]) -> np.ndarray:
        """The collision-free verdicts [n] of trajectories ``indices``, running the deferred
        final check on those not yet checked (its time is added to
        ``timings["deferred_check_s"]``, the count to ``timings["deferred_checked"]``)."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= len(self)):
            raise PlanningError(f"check: indices must be in 0..{len(self) - 1}")
        if self.checked is not None:
            todo = np.unique(idx[~self.checked[idx]])
            if todo.size:
                assert self.deferred is not None
                t0 = time.perf_counter()
                self.collision_free[todo] = np.asarray(self.deferred(todo), dtype=bool)
                self.checked[todo] = True
                self.timings["deferred_check_s"] = (
                    self.timings.get("deferred_check_s", 0.0) + time.perf_counter() - t0
                )
                self.timings["deferred_checked"] = self.timings.get("deferred_checked", 0.0) + todo.size
        return self.collision_free[idx].copy()

    def first_free(self, order: np.ndarray | Sequence[int], batch: int = 8) -> int | None:
        """The first trajectory of ``order`` that is collision-free (None: none is), checking
        the unchecked ones ``batch`` at a time in that order."""
        order = np.asarray(order, dtype=np.int64).reshape(-1)
        batch = max(int(batch), 1)
        for start in range(0, order.size, batch):
            chunk = order[start : start + batch]
            free = self.check(chunk)
            if free.any():
                return int(chunk[int(np.argmax(free))])
        return None

    def check_all(self) -> np.ndarray:
        """Every trajectory's collision-free verdict [K], checking those not yet checked."""
        if self.checked is not None:
            self.check(np.flatnonzero(~self.checked))
        return self.collision_free

    @property
    def executable(self) -> np.ndarray:
        """Trajectories FPTE may execute: collision-free, reached or not (checks them all)."""
        return self.check_all()

    @property
    def duration(self) -> float:
        return (self.trajectories.shape[1] - 1) * self.dt

    def execution_start(self) -> np.ndarray | None:
        """`GraspExecutor.execute`'s ``start_index`` for these trajectories: the last waypoint
        of each when the robot is teleported there, else None (from the start)."""
        if not self.teleported:
            return None
        return np.full(len(self), self.trajectories.shape[1] - 1)


class Planned(NamedTuple):
    """What a planner's `_plan` returns: trajectories [K, T, J] within the joint limits, their
    dt, timings, and, where the planner already ran `CollisionChecker.in_collision_path` on
    exactly these trajectories, its verdict negated (collision-free [K]; None: not run); or,
    instead of that verdict, ``check``: the planner's own final check of these trajectories,
    indices [n] -> collision-free [n] (run on all K, or deferred: `Planner.plan`)."""

    trajectories: np.ndarray
    dt: float
    timings: dict[str, float]
    collision_free: np.ndarray | None = None
    check: Callable[[np.ndarray], np.ndarray] | None = None


class Planner(ABC):
    """Base class: subclasses implement `_plan`; `plan` validates input and finishes results."""

    name: str = ""
    # the planner's config dataclass (its constructor's ``config``), for `planner_config`
    config_type: ClassVar[type] = object
    # True: the robot is placed at each trajectory's end in simulation (`PlanResult.teleported`)
    teleports: bool = False

    def __init__(
        self,
        robot: RobotModel,
        T_world_base: np.ndarray | None = None,
        threshold: ReachThreshold | None = None,
        world_margin: float = 0.005,
        backend: str = "auto",
        device: str = "cpu",
        dtype: str = "float32",
    ) -> None:
        """``world_margin`` (m) pads the robot's spheres against the world, covering the sag of
        the sphere approximation; the start state only has to be collision-free without it.
        ``backend`` and ``device`` pick the backend by the rule of `fpte.planning.backend`;
        ``dtype`` is the torch backend's ("float32" or "float64"; the CPU kernels are float64)."""
        import torch

        if dtype not in ("float32", "float64"):
            raise ConfigError(f"dtype must be float32 or float64, got {dtype!r}")
        self.dtype = torch.float32 if dtype == "float32" else torch.float64
        self.world_margin = float(world_margin)
        self.robot = robot
        self.T_world_base = np.eye(4) if T_world_base is None else np.asarray(T_world_base, float)
        self.threshold = threshold or ReachThreshold()
        self.backend, self.device = resolve_backend(backend, device)
        # the one kinematic tree of this robot and base, and its backends (`fpte.robot.core`)
        self.core = robot_core(robot, self.T_world_base)

    def palm_poses(self, q: np.ndarray) -> np.ndarray:
        """q [B, J] -> T_world_palm [B, 4, 4], through this planner's backend."""
        if self.backend == "cpu":
            return self.core.palm_poses(q)
        import torch

        kin = self.core.torch(torch.float64, self.device)
        with torch.inference_mode():
            return kin.forward(torch.as_tensor(q, dtype=torch.float64, device=self.device)).palm.cpu().numpy()

    def _check_start(self, q0: np.ndarray, checker: CollisionChecker) -> None:
        """StartStateError unless q0 is free of the world (without the margin) and of itself."""
        if checker.fused is not None:
            if not bool(checker.fused.without_margin().in_collision(q0[None])[0]):
                return
        import torch

        with torch.inference_mode():
            q = torch.as_tensor(q0[None], dtype=checker.dtype, device=checker.device)
            fk = checker.kinematics.forward(q)
            sd = checker.signed_distances(fk.spheres)
        world, self_ = float(sd.world_min[0]) + self.world_margin, float(sd.self_min[0])
        if checker.fused is not None or world < 0 or self_ < 0:
            raise StartStateError(
                "start state is in collision with the world or itself "
                f"(world {world:+.4f} m, self {self_:+.4f} m); move the robot first"
            )

    def plan(
        self, q_start: np.ndarray, targets: PlanTargets, world: object, defer_check: bool = False
    ) -> PlanResult:
        """Plan to every target. ``defer_check``: leave the final dense collision check of the
        trajectories to the result's `PlanResult.check` / `first_free` (where the planner has
        not already run it), so that a caller who executes one trajectory checks only what it
        considers; `PlanResult.checked` says which were checked."""
        from fpte.planning.collision import CollisionChecker

        q0 = as_array(q_start, (self.robot.n_joints,), "q_start")
        try:
            self.robot.check_configuration(q0, "q_start")
        except JointLimitError as exc:
            raise PlanningError(f"start state outside the joint limits: {exc}") from exc
        if not isinstance(targets, PlanTargets):
            raise PlanningError("targets must be a PlanTargets (use PlanTargets.create)")
        checker = CollisionChecker(
            self.robot,
            world,  # type: ignore[arg-type]
            margin=self.world_margin,
            T_world_base=self.T_world_base,
            device=self.device,
            dtype=self.dtype,
            backend=self.backend,
        )
        self._check_start(q0, checker)
        t0 = time.perf_counter()
        out = Planned(*self._plan(q0, targets, world, checker))
        wall = time.perf_counter() - t0
        res = finish_result(
            self, out.trajectories, out.dt, targets, checker, wall, out.timings, out.collision_free,
            out.check, defer_check,
        )  # fmt: skip
        if "path_check_s" in res.timings:  # the planner's own final check is part of its plan
            res = replace(res, wall_s=wall + res.timings["path_check_s"])
        return res

    @abstractmethod
    def _plan(
        self, q_start: np.ndarray, targets: PlanTargets, world: object, checker: object
    ) -> Planned | tuple[np.ndarray, float, dict[str, float]]:
        """Return (trajectories [K, T, J] starting at q_start, dt, timings), or a `Planned`
        that also carries the final dense check's verdict where the planner ran it."""


_PEAK = 1.875  # peak / mean speed of the quintic time scaling


def _quintic(tau: np.ndarray) -> np.ndarray:
    return tau**3 * (10.0 + tau * (-15.0 + 6.0 * tau))


def retime(
    paths: np.ndarray,
    velocity_limits: np.ndarray,
    dt: float,
    min_steps: int = 2,
    speed_scale: float = 0.5,
    stop_at_vertices: bool = False,
) -> np.ndarray:
    """Resample K joint paths [K, N, J] (piecewise linear) to one uniform time grid.

    Each path is traversed along its arc with a quintic time scaling
    s = 10 tau^3 - 15 tau^4 + 6 tau^5: it starts and ends at rest with zero acceleration, and
    its peak joint speed is ``speed_scale`` times the tightest velocity limit (a real arm's
    position controller then tracks it to millimetres). All K
    trajectories share dt and the length T of the slowest one and hold their terminal state.

    ``stop_at_vertices`` applies the scaling to every segment instead, coming to rest at
    each vertex: for polylines with sharp corners (RRT paths), which a position-controlled arm
    cannot follow at speed without cutting the corners.
    """
    K, N, J = paths.shape
    if not 0 < speed_scale <= 1:
        raise ConfigError(f"speed_scale must be in (0, 1], got {speed_scale}")
    if N < 2:  # a single vertex: the robot stays there
        return np.repeat(np.asarray(paths, dtype=np.float64), min_steps, axis=1)
    seg = np.abs(np.diff(paths, axis=1)) / velocity_limits  # [K, N-1, J] seconds per joint
    seg_t = seg.max(axis=2) if N > 1 else np.zeros((K, 0))  # time per segment at full speed
    cum = np.concatenate([np.zeros((K, 1)), np.cumsum(seg_t, axis=1)], axis=1)  # [K, N]
    total = cum[:, -1]
    duration = _PEAK * total / speed_scale  # peak speed of the quintic is 1.875x its mean
    if stop_at_vertices:
        seg_d = _PEAK * seg_t / speed_scale  # [K, N-1] per-segment durations
        cum_d = np.concatenate([np.zeros((K, 1)), np.cumsum(seg_d, axis=1)], axis=1)
        T = max(min_steps, int(np.ceil(cum_d[:, -1].max() / dt)) + 1)
        t = np.arange(T) * dt
        out = np.empty((K, T, J))
        for k in range(K):
            tk = np.minimum(t, cum_d[k, -1])
            idx = np.clip(np.searchsorted(cum_d[k], tk, side="right") - 1, 0, N - 2)
            tau = np.clip((tk - cum_d[k, idx]) / np.maximum(seg_d[k, idx], 1e-12), 0.0, 1.0)
            w = _quintic(tau)[:, None]
            out[k] = (1 - w) * paths[k, idx] + w * paths[k, idx + 1]
        return out
    T = max(min_steps, int(np.ceil(duration.max() / dt)) + 1)
    t = np.arange(T) * dt
    out = np.empty((K, T, J))
    for k in range(K):
        if total[k] <= 0:
            out[k] = paths[k, -1]
            continue
        tau = np.clip(t / duration[k], 0.0, 1.0)
        tk = total[k] * _quintic(tau)
        idx = np.clip(np.searchsorted(cum[k], tk, side="right") - 1, 0, N - 2)
        denom = np.maximum(cum[k, idx + 1] - cum[k, idx], 1e-12)
        w = ((tk - cum[k, idx]) / denom)[:, None]
        out[k] = (1 - w) * paths[k, idx] + w * paths[k, idx + 1]
    return out


def finish_result(
    planner: Planner,
    trajectories: np.ndarray,
    dt: float,
    targets: PlanTargets,
    checker: object,
    wall_s: float,
    timings: dict[str, float],
    collision_free: np.ndarray | None = None,
    check: Callable[[np.ndarray], np.ndarray] | None = None,
    defer_check: bool = False,
) -> PlanResult:
    """Terminal errors, reach flags and a dense collision check of every trajectory (unless
    the planner passes its verdict on exactly these trajectories in ``collision_free``): the
    planner's own ``check`` where it has one, else `CollisionChecker.in_collision_path`;
    deferred to the result where ``defer_check``."""
    robot = planner.robot
    K = len(targets)
    if trajectories.ndim != 3 or trajectories.shape[0] != K or trajectories.shape[2] != robot.n_joints:
        raise ShapeError(
            f"planner {planner.name!r} returned trajectories of shape {trajectories.shape}, "
            f"expected [K={K}, T, J={robot.n_joints}]"
        )
    lo, hi = robot.joint_limits
    trajectories = np.clip(trajectories, lo, hi)
    q_term = trajectories[:, -1].copy()
    T_term = planner.palm_poses(q_term)
    pos_err = np.linalg.norm(T_term[:, :3, 3] - targets.Ts_world_palm[:, :3, 3], axis=1)
    rot_err = rotation_error_per_axis_deg(targets.Ts_world_palm[:, :3, :3], T_term[:, :3, :3])
    th = planner.threshold
    reached = (pos_err <= th.position_m) & np.all(rot_err <= th.rotation_deg_per_axis, axis=1)
    t0 = time.perf_counter()
    teleported = bool(planner.teleports)
    checked: np.ndarray | None = None
    deferred: Callable[[np.ndarray], np.ndarray] | None = None
    # a teleported robot never travels its line: only where it is placed has to be free
    own_check = check is not None and not teleported  # the planner's (fabrics: `path_check_s`)
    if collision_free is None or teleported:
        if check is None or teleported:
            paths = np.repeat(q_term[:, None], 2, axis=1) if teleported else trajectories

            def check(idx: np.ndarray) -> np.ndarray:
                hit = checker.in_collision_path(paths[idx])  # type: ignore[attr-defined]
                return ~np.asarray(hit, dtype=np.bool_)

        if defer_check:
            collision_free, checked, deferred = np.zeros(K, dtype=bool), np.zeros(K, dtype=bool), check
        else:
            collision_free = check(np.arange(K))
    timings = dict(timings)
    timings["final_check_s"] = time.perf_counter() - t0
    if own_check and not defer_check:
        timings["path_check_s"] = timings["final_check_s"]
    return PlanResult(
        planner=planner.name,
        trajectories=trajectories,
        dt=float(dt),
        q_terminal=q_term,
        Ts_world_palm_terminal=T_term,
        position_error=pos_err,
        rotation_error_deg=rot_err,
        reached=reached,
        collision_free=np.asarray(collision_free, dtype=bool),
        threshold=th,
        wall_s=wall_s,
        backend=planner.backend,
        device=str(planner.device),
        timings=timings,
        teleported=teleported,
        checked=checked,
        deferred=deferred,
    )


def hold_before_first_collision(
    trajectories: np.ndarray,
    checker: CollisionChecker,
    substeps: int = 4,
    candidates: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Cut each trajectory [K, T, J] at its last collision-free waypoint and hold it there.

    Uses the same dense samples as ``CollisionChecker.in_collision_path`` (``substeps`` per
    segment), so a trajectory returned here passes that check whenever its first waypoint
    does. ``candidates`` [K] bool limits the (costly) check to those trajectories. Returns
    (trajectories, cut [K] bool: whether a trajectory was shortened)."""
    K, T, J = trajectories.shape
    out = np.array(trajectories, dtype=np.float64)
    cut = np.zeros(K, dtype=bool)
    ks = np.arange(K) if candidates is None else np.flatnonzero(candidates)
    if T < 2 or ks.size == 0:
        return out, cut
    qs = out[ks]
    s = np.arange(substeps) / substeps
    dense = qs[:, :-1, None] + s[:, None] * (qs[:, 1:, None] - qs[:, :-1, None])  # [k,T-1,s,J]
    hit = np.asarray(checker.in_collision(dense.reshape(-1, J))).reshape(len(ks), T - 1, substeps)
    hit_last = np.asarray(checker.in_collision(qs[:, -1]))
    for i in np.flatnonzero(hit.any(axis=(1, 2)) | hit_last):
        flat = hit[i].reshape(-1)
        if flat.any():
            seg, sub = divmod(int(np.argmax(flat)), substeps)
            keep = seg if sub > 0 else seg - 1  # the last waypoint whose samples are all free
        else:
            keep = T - 2  # only the final waypoint collides
        keep = max(keep, 0)
        k = ks[i]
        out[k, keep + 1 :] = out[k, keep]
        cut[k] = True
    return out, cut


_REGISTRY: Registry[type[Planner]] = Registry("planner")


def register_planner(name: str) -> Callable[[type[Planner]], type[Planner]]:
    return _REGISTRY.register(name)


def available_planners() -> list[str]:
    import fpte.planning  # noqa: F401  (registers the built-in planners)

    return _REGISTRY.names()


def make_planner(
    name: str, robot: RobotModel, T_world_base: np.ndarray | None = None, **kwargs: object
) -> Planner:
    available_planners()
    return _REGISTRY.get(name)(robot, T_world_base, **kwargs)  # type: ignore[arg-type]


def planner_config(name: str, items: Sequence[str], option: str = "--planner-option") -> Any:
    """Planner ``name``'s config with ``["KEY=VALUE", ...]`` overrides of its defaults (a
    command line's ``option`` items), for `make_planner`'s ``config``; ConfigError for an
    unknown planner, key or value."""
    available_planners()
    cls = _REGISTRY.get(name)
    return cls.config_type(**config_overrides(cls.config_type, items, option))

"""``rrt`` and ``ompl-one-by-one``: OMPL RRT-Connect in the arm's joint space, one plan per target.

Goals come from the collision-aware IK of :mod:`fpte.planning.goal_ik`. A target whose IK
converged to a collision-free configuration is planned to exactly; **a target whose IK did not
converge is planned to its best collision-free partial IK solution** (so it yields a
collision-free trajectory that stops short, which FPTE may still execute and evaluate); when
that partial solution is ``q_start`` itself the trajectory stays at ``q_start``.

Each plan is an RRT-Connect query over the 7 arm joints. The hand joints move linearly from
``q_start``'s hand to the target's ``theta_p`` along the path's arc length; while planning a
state is valid only if the robot is collision-free with the hand at *both* ends of that motion
(a conservative stand-in for the unknown blend). OMPL's discrete motion validator checks
edges every ``resolution_rad`` (joint-space L2); the simplified path is then re-checked densely
(``verify_resolution_rad``, with the actual hand blend) in one batched call and cut before its
first collision, so every returned trajectory is collision-free at that resolution. If
RRT-Connect finds no exact path within ``time_limit_s`` it returns its approximate path (the
start-tree branch closest to the goal), else the trajectory stays at ``q_start``.

``rrt`` spreads the K queries over a persistent process pool (``workers``; one pool per robot,
base pose, worker count and start method, reused across calls and shut down at exit). Each
worker builds a `CollisionChecker` once per world and checker setting it sees (keyed by the
world's contents and the caller's margin and flags, which every query carries, so pooled and
serial planning test states identically). ``workers=1`` plans serially in-process.
``ompl-one-by-one`` is the baseline a CPU user would write: goal IK for one target, then its
plan, then the next target, all in-process.

Speed: the search asks about one state at a time, so it uses `StateChecker` (the
`CollisionChecker`'s compiled verdicts, one kernel call per state); the returned path is
re-checked with the `CollisionChecker` itself.

Determinism: the OMPL seed is reset before every query from ``seed`` and the target's index,
so a query that finishes within its time limit is reproducible (a query that times out
depends on the machine's speed).

Length (over ~500 lines): the state checker, one query, the process pool and the two planners
share private types (`_Query`, `_Answer`, `CheckerSpec`, `_Worker`) that the pool pickles;
splitting them across modules would make those pickled types part of a wider internal surface.
The state checker is the first piece to move once collision lives in one package.

Process pools: with the default ``forkserver`` start method, a script that plans with
``workers > 1`` must guard its entry point with ``if __name__ == "__main__":`` (as for any
multiprocessing code that does not fork).

Size: over 500 lines because two planners (rrt, ompl-one-by-one) over one OMPL state checker and
one worker pool.
"""

from __future__ import annotations

import atexit
import hashlib
import multiprocessing
import multiprocessing.util
import os
import time
from collections import OrderedDict
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace

import numpy as np

from fpte.errors import ConfigError, PlanningError
from fpte.planning.collision import CollisionChecker
from fpte.planning.goal_ik import GoalIkConfig, solve_goal_ik
from fpte.planning.planner import (
    Planner,
    PlanTargets,
    ReachThreshold,
    hold_before_first_collision,
    register_planner,
    retime,
)
from fpte.planning.world_model import WorldModel
from fpte.robot.numba_kinematics import set_kernel_threads
from fpte.robot.robot_model import RobotModel

_START_METHODS = ("forkserver", "fork", "spawn")


@dataclass(frozen=True)
class RrtConfig:
    """Knobs of the RRT-Connect planners. Validated on construction (`ConfigError`)."""

    time_limit_s: float = 1.0  # per target
    workers: int | None = None  # None: os.cpu_count(); 1: serial, in-process
    simplify: bool = True  # OMPL path simplification (vertex reduction, partial shortcuts)
    range: float = 0.0  # RRT-Connect step (rad, joint-space L2); 0: OMPL's default
    seed: int = 0
    resolution_rad: float = 0.05  # motion validation step while planning (L2, rad)
    verify_resolution_rad: float = 0.01  # dense re-check of the final path (L2, rad)
    dt: float = 0.05  # s between trajectory samples
    start_method: str = "forkserver"  # process-pool start method: forkserver, fork or spawn
    ik: GoalIkConfig = field(default_factory=GoalIkConfig)  # goal configurations

    def __post_init__(self) -> None:
        for name in ("time_limit_s", "resolution_rad", "verify_resolution_rad", "dt"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"RrtConfig.{name} must be finite and > 0, got {v}")
        if not (np.isfinite(self.range) and self.range >= 0):
            raise ConfigError(f"RrtConfig.range must be >= 0 (0 = OMPL default), got {self.range}")
        if self.workers is not None and self.workers < 1:
            raise ConfigError(f"RrtConfig.workers must be >= 1 or None, got {self.workers}")
        if self.start_method not in _START_METHODS:
            raise ConfigError(
                f"RrtConfig.start_method must be one of {_START_METHODS}, got {self.start_method!r}"
            )
        if not 0 <= self.seed < 2**31 - 1:
            raise ConfigError(f"RrtConfig.seed must be in [0, 2^31 - 1), got {self.seed}")

    @property
    def n_workers(self) -> int:
        return self.workers if self.workers is not None else max(1, os.cpu_count() or 1)


# ------------------------------------------------------------------------------ state checks
class StateChecker:
    """The yes/no verdict of a `CollisionChecker` for one or a few configurations, fast.

    A sampling planner asks about one state at a time, where the tensor checker pays ~1 ms of
    per-call overhead; this hands the question to the checker's compiled verdicts
    (`collision.cpu`, one kernel call) on a CPU, and to the checker itself elsewhere. The
    planners use it only while searching; every returned path is re-checked with the
    `CollisionChecker` itself.
    """

    def __init__(self, checker: CollisionChecker, T_world_base: np.ndarray) -> None:
        self.checker = checker
        self.fused = checker.fused
        # Compile (or load from numba's cache) the kernels now: the first verdict otherwise
        # lands inside the planner's timed search and can use up a query's whole time limit.
        self.in_collision(np.asarray(checker.robot.q_home, dtype=np.float64)[None])

    def in_collision(self, q: np.ndarray) -> np.ndarray:
        """q [B, J] -> bool [B] (B small; no input validation: internal use)."""
        if self.fused is not None:
            return self.fused.in_collision(q)
        return np.asarray(self.checker.in_collision(q), dtype=bool)


# ------------------------------------------------------------------------------ one query
@dataclass(frozen=True)
class CheckerSpec:
    """The settings of the caller's `CollisionChecker` that a worker process must reproduce."""

    margin: float
    self_collision: bool
    ignore_object_for_hand: bool

    @classmethod
    def of(cls, checker: CollisionChecker) -> CheckerSpec:
        return cls(float(checker.margin), bool(checker.self_collision), bool(checker.ignore_object_for_hand))

    def build(self, robot: RobotModel, world: WorldModel, T_world_base: np.ndarray) -> CollisionChecker:
        return CollisionChecker(
            robot,
            world,
            margin=self.margin,
            self_collision=self.self_collision,
            ignore_object_for_hand=self.ignore_object_for_hand,
            T_world_base=T_world_base,
        )


@dataclass(frozen=True)
class _Query:
    world_key: str  # the world's digest and the checker settings: equal keys share a checker
    world: WorldModel
    spec: CheckerSpec
    q_start: np.ndarray  # [J]
    q_goal: np.ndarray  # [J]
    seed: int
    cfg: RrtConfig


@dataclass(frozen=True)
class _Answer:
    path: np.ndarray  # [N, J] collision-free at verify_resolution_rad, starts at q_start
    status: str  # exact, approximate, none, trivial
    plan_s: float
    verify_s: float
    truncated: bool  # the dense re-check cut the path
    n_checks: int  # single-state validity checks while planning


class _Worker:
    """What a process needs to answer queries: the robot and one checker per world."""

    _MAX_WORLDS = 4

    def __init__(self, robot: RobotModel, T_world_base: np.ndarray) -> None:
        self.robot = robot
        self.T_world_base = T_world_base
        self._checkers: OrderedDict[str, tuple[CollisionChecker, StateChecker]] = OrderedDict()

    def checkers(
        self, key: str, world: WorldModel, spec: CheckerSpec, checker: CollisionChecker | None = None
    ) -> tuple[CollisionChecker, StateChecker]:
        c = self._checkers.get(key)
        if c is None:
            full = checker or spec.build(self.robot, world, self.T_world_base)
            c = (full, StateChecker(full, self.T_world_base))
            self._checkers[key] = c
            while len(self._checkers) > self._MAX_WORLDS:
                self._checkers.popitem(last=False)
        else:
            self._checkers.move_to_end(key)
        return c

    def answer(self, query: _Query, checker: CollisionChecker | None = None) -> _Answer:
        if checker is not None and CheckerSpec.of(checker) != query.spec:
            raise PlanningError("internal: the query's checker settings differ from its checker")
        full, fast = self.checkers(query.world_key, query.world, query.spec, checker)
        return plan_one(self.robot, full, fast, query.q_start, query.q_goal, query.cfg, query.seed)


def _quiet_ompl() -> None:
    import ompl.util as ou

    ou.setLogLevel(ou.LogLevel.LOG_WARN)


def _reseed(seed: int) -> None:
    """Reset OMPL's seed generator (it warns that sampling already started; it still works)."""
    import ompl.util as ou

    level = ou.getLogLevel()
    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    ou.RNG.setSeed(seed)
    ou.setLogLevel(level)


def hand_blend(arm_path: np.ndarray, hand_a: np.ndarray, hand_b: np.ndarray) -> np.ndarray:
    """Full configurations [N, J] along an arm path [N, A]: the hand moves linearly from
    ``hand_a`` to ``hand_b`` with the arm path's arc length (by index when it has none)."""
    N = arm_path.shape[0]
    seg = np.linalg.norm(np.diff(arm_path, axis=0), axis=1)
    total = float(seg.sum())
    if total > 1e-12:
        s = np.concatenate([[0.0], np.cumsum(seg)]) / total
    else:
        s = np.linspace(0.0, 1.0, N) if N > 1 else np.ones(1)
    hand = hand_a[None] + s[:, None] * (hand_b - hand_a)[None]
    return np.concatenate([arm_path, hand], axis=1)


def densify(path: np.ndarray, step: float) -> np.ndarray:
    """Insert points so consecutive configurations of path [N, J] are at most ``step`` apart
    (L2 over all joints); keeps the original vertices."""
    if path.shape[0] < 2:
        return path.copy()
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        s = (np.arange(1, n + 1) / n)[:, None]
        out.append(a + s * (b - a))
    return np.concatenate(out)


def plan_one(
    robot: RobotModel,
    checker: CollisionChecker,
    fast: StateChecker,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    cfg: RrtConfig,
    seed: int,
) -> _Answer:
    """One RRT-Connect query from q_start to q_goal [J] (see the module doc).

    ``fast`` answers the planner's single-state questions; ``checker`` re-checks the result.
    """
    import ompl.base as ob
    import ompl.geometric as og

    _quiet_ompl()
    A = robot.n_arm
    lo, hi = robot.joint_limits
    hand_a, hand_b = q_start[A:].copy(), q_goal[A:].copy()
    hands = [hand_b] if np.allclose(hand_a, hand_b) else [hand_b, hand_a]
    n_checks = 0
    t0 = time.perf_counter()
    if np.allclose(q_start[:A], q_goal[:A], atol=1e-9):
        arm = np.stack([q_start[:A], q_goal[:A]])
        status = "trivial"
    else:
        _reseed(seed)
        space = ob.RealVectorStateSpace(A)
        bounds = ob.RealVectorBounds(A)
        for j in range(A):
            bounds.setLow(j, float(lo[j]))
            bounds.setHigh(j, float(hi[j]))
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)
        bufs = [np.concatenate([np.zeros(A), h])[None] for h in hands]

        def valid(state: object) -> bool:
            nonlocal n_checks
            n_checks += 1
            arm_q = [state[j] for j in range(A)]  # type: ignore[index]
            for buf in bufs:  # goal hand first: it is the one that meets the object
                buf[0, :A] = arm_q
                if fast.in_collision(buf)[0]:
                    return False
            return True

        ss.setStateValidityChecker(valid)
        si = ss.getSpaceInformation()
        si.setStateValidityCheckingResolution(min(1.0, cfg.resolution_rad / float(space.getMaximumExtent())))
        start, goal = space.allocState(), space.allocState()
        for j in range(A):
            start[j] = float(q_start[j])
            goal[j] = float(q_goal[j])
        ss.setStartAndGoalStates(start, goal)
        planner = og.RRTConnect(si)
        if cfg.range > 0:
            planner.setRange(cfg.range)
        ss.setPlanner(planner)
        ss.solve(cfg.time_limit_s)
        if ss.haveExactSolutionPath():
            status = "exact"
        elif ss.haveSolutionPath():
            status = "approximate"
        else:
            status = "none"
        if status == "none":
            arm = q_start[None, :A].copy()
        else:
            path = ss.getSolutionPath()
            if cfg.simplify and path.getStateCount() > 2:
                ps = og.PathSimplifier(si)
                ps.reduceVertices(path)
                ps.partialShortcutPath(path)
                ps.reduceVertices(path)
            arm = np.array([[path.getState(i)[j] for j in range(A)] for i in range(path.getStateCount())])
            arm[0] = q_start[:A]
            if status == "exact":
                arm[-1] = q_goal[:A]
    plan_s = time.perf_counter() - t0
    # hand blend, then the dense batched re-check; cut before the first collision
    t1 = time.perf_counter()
    if status in ("exact", "trivial"):
        full = hand_blend(arm, hand_a, hand_b)
    else:  # stops short: move the hand only as far as the arm got
        frac = _progress(arm, q_start[:A], q_goal[:A])
        full = hand_blend(arm, hand_a, hand_a + frac * (hand_b - hand_a))
    dense = densify(full, cfg.verify_resolution_rad)
    hit = np.asarray(checker.in_collision(dense), dtype=bool)
    truncated = bool(hit.any())
    if truncated:
        first = int(np.argmax(hit))
        dense = dense[: max(first, 1)]
        if first == 0:  # q_start itself collides (callers check it first): stay put
            dense = q_start[None].copy()
    return _Answer(dense, status, plan_s, time.perf_counter() - t1, truncated, n_checks)


def _progress(arm: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of the way from a to b (joint-space L2) that the arm path's end has come."""
    d = float(np.linalg.norm(b - a))
    if d < 1e-12:
        return 1.0
    return float(np.clip(1.0 - np.linalg.norm(b - arm[-1]) / d, 0.0, 1.0))


# ------------------------------------------------------------------------------ the pool
_WORKER: _Worker | None = None


def _init_worker(robot: RobotModel, T_world_base: np.ndarray) -> None:
    import torch

    torch.set_num_threads(1)
    set_kernel_threads(1)
    _quiet_ompl()
    global _WORKER
    _WORKER = _Worker(robot, T_world_base)


def _answer_in_worker(query: _Query) -> _Answer:
    assert _WORKER is not None, "worker not initialized"
    return _WORKER.answer(query)


def verdicts_in_worker(query: _Query, qs: np.ndarray) -> np.ndarray:
    """In a pool worker: its state checker's verdicts bool [B] for qs [B, J] under the query's
    world and checker settings, i.e. what the query's search sees (submit it to `get_pool`)."""
    assert _WORKER is not None, "worker not initialized"
    _, fast = _WORKER.checkers(query.world_key, query.world, query.spec)
    return fast.in_collision(qs)


_POOLS: dict[tuple[str, int, str, bytes], ProcessPoolExecutor] = {}


def _robot_key(robot: RobotModel) -> str:
    return hashlib.sha1(robot.mjcf.encode()).hexdigest()


def get_pool(
    robot: RobotModel, T_world_base: np.ndarray, workers: int, start_method: str
) -> ProcessPoolExecutor:
    """The persistent process pool for this robot, base pose, size and start method."""
    key = (start_method, workers, _robot_key(robot), np.asarray(T_world_base, float).tobytes())
    pool = _POOLS.get(key)
    if pool is None:
        ctx = multiprocessing.get_context(start_method)
        if start_method == "forkserver":
            ctx.set_forkserver_preload(["fpte.planning.rrt"])
        pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=ctx,
            initializer=_init_worker,
            initargs=(robot, np.asarray(T_world_base, float)),
        )
        _POOLS[key] = pool
        _stop_pools_at_exit()
    return pool


_FINALIZED_IN: set[int] = set()  # pids whose exit already stops their pools


def _stop_pools_at_exit() -> None:
    """Stop this process's pools when it exits, also where it is itself a multiprocessing
    worker (e.g. one of `fpte eval`'s): such a process skips atexit handlers and, before it
    exits, joins its live children, which a persistent pool's idle workers never stop being.
    A finalizer with an exit priority runs before that join."""
    pid = os.getpid()
    if pid not in _FINALIZED_IN:
        _FINALIZED_IN.add(pid)
        multiprocessing.util.Finalize(None, shutdown_pools, exitpriority=100)


def _drop_pool(pool: ProcessPoolExecutor) -> None:
    for key, p in list(_POOLS.items()):
        if p is pool:
            del _POOLS[key]
    pool.shutdown(wait=False, cancel_futures=True)


def shutdown_pools() -> None:
    """Stop every planning process pool (they restart on the next parallel plan)."""
    while _POOLS:
        _, pool = _POOLS.popitem()
        pool.shutdown(wait=True, cancel_futures=True)


atexit.register(shutdown_pools)


def world_key(world: WorldModel, spec: CheckerSpec | None = None) -> str:
    """A digest of the world's geometry (and of the checker settings, when given): equal keys
    share a worker's checker."""
    h = hashlib.sha1()
    if spec is not None:
        h.update(repr(spec).encode())
    for a in (
        world.box_centers,
        world.box_rotations,
        world.box_half_sizes,
        world.object_spheres_centers,
        world.object_spheres_radii,
    ):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        h.update(str(a.shape).encode())
    return h.hexdigest()


# ------------------------------------------------------------------------------ planners
@register_planner("rrt")
class RrtPlanner(Planner):
    """Goal IK for all K targets at once, then K RRT-Connect queries over a process pool."""

    config_type = RrtConfig

    def __init__(
        self,
        robot: RobotModel,
        T_world_base: np.ndarray | None = None,
        threshold: ReachThreshold | None = None,
        config: RrtConfig | None = None,
        world_margin: float = 0.005,
    ) -> None:
        super().__init__(robot, T_world_base, threshold, world_margin)
        self.config = config or RrtConfig()
        self._local = _Worker(robot, self.T_world_base)
        _quiet_ompl()

    def _plan(
        self, q_start: np.ndarray, targets: PlanTargets, world: object, checker: object
    ) -> tuple[np.ndarray, float, dict[str, float]]:
        assert isinstance(checker, CollisionChecker)
        if not isinstance(world, WorldModel):
            raise ConfigError(f"the rrt planner needs a WorldModel, got {type(world).__name__}")
        cfg = self.config
        t0 = time.perf_counter()
        ik = solve_goal_ik(
            self.core,
            targets.Ts_world_palm,
            targets.thetas_pre,
            q_start,
            checker,
            cfg.ik,
        )
        t1 = time.perf_counter()
        answers = self._solve_all(q_start, ik.qs, world, checker)
        t2 = time.perf_counter()
        traj = self._trajectories(answers, checker)
        timings = self._timings(answers)
        timings.update(ik_s=t1 - t0, plan_s=t2 - t1, retime_s=time.perf_counter() - t2)
        timings["ik_ok"] = float(ik.ok.mean())
        return traj, cfg.dt, timings

    def _trajectories(self, answers: list[_Answer], checker: CollisionChecker) -> np.ndarray:
        """Paths -> one time grid, resting at each vertex, each held before its first collision.

        The search validated motions at ``resolution_rad``; the hold catches a dip between
        validated states that the dense final check would see."""
        traj = retime(
            self._pad([a.path for a in answers]),
            self.robot.velocity_limits,
            self.config.dt,
            stop_at_vertices=True,
        )
        return hold_before_first_collision(traj, checker)[0]

    def _solve_all(
        self, q_start: np.ndarray, q_goals: np.ndarray, world: WorldModel, checker: CollisionChecker
    ) -> list[_Answer]:
        cfg = self.config
        spec = CheckerSpec.of(checker)
        key = world_key(world, spec)
        queries = [
            _Query(key, world, spec, q_start, q_goals[k], _query_seed(cfg.seed, k), cfg)
            for k in range(q_goals.shape[0])
        ]
        if cfg.n_workers == 1 or len(queries) == 1:
            return [self._local.answer(q, checker) for q in queries]
        pool = get_pool(self.robot, self.T_world_base, cfg.n_workers, cfg.start_method)
        try:
            return list(pool.map(_answer_in_worker, queries))
        except BrokenProcessPool as exc:
            _drop_pool(pool)
            raise PlanningError(
                f"an RRT worker process died ({exc}); the pool was discarded and the next plan "
                "starts a new one (workers=1 plans in-process)"
            ) from exc

    @staticmethod
    def _pad(paths: list[np.ndarray]) -> np.ndarray:
        """Stack paths of different lengths [N_k, J] into [K, N_max, J], repeating the last row."""
        n = max(p.shape[0] for p in paths)
        out = np.empty((len(paths), n, paths[0].shape[1]))
        for k, p in enumerate(paths):
            out[k, : p.shape[0]] = p
            out[k, p.shape[0] :] = p[-1]
        return out

    @staticmethod
    def _timings(answers: list[_Answer]) -> dict[str, float]:
        status = [a.status for a in answers]
        K = len(answers)
        return {
            "query_plan_s_sum": float(sum(a.plan_s for a in answers)),
            "query_verify_s_sum": float(sum(a.verify_s for a in answers)),
            "exact_frac": status.count("exact") / K,
            "approximate_frac": status.count("approximate") / K,
            "failed_frac": status.count("none") / K,
            "truncated_frac": sum(a.truncated for a in answers) / K,
            "state_checks_mean": float(np.mean([a.n_checks for a in answers])),
        }


@register_planner("ompl-one-by-one")
class OmplOneByOnePlanner(RrtPlanner):
    """The CPU baseline: for each target in turn, its goal IK then its RRT-Connect plan."""

    config_type = RrtConfig

    def __init__(
        self,
        robot: RobotModel,
        T_world_base: np.ndarray | None = None,
        threshold: ReachThreshold | None = None,
        config: RrtConfig | None = None,
        world_margin: float = 0.005,
    ) -> None:
        cfg = replace(config or RrtConfig(), workers=1)
        super().__init__(robot, T_world_base, threshold, cfg, world_margin)

    def _plan(
        self, q_start: np.ndarray, targets: PlanTargets, world: object, checker: object
    ) -> tuple[np.ndarray, float, dict[str, float]]:
        assert isinstance(checker, CollisionChecker)
        if not isinstance(world, WorldModel):
            raise ConfigError(f"the {self.name} planner needs a WorldModel, got {type(world).__name__}")
        cfg = self.config
        spec = CheckerSpec.of(checker)
        key = world_key(world, spec)
        answers: list[_Answer] = []
        ik_s = 0.0
        t0 = time.perf_counter()
        for k in range(len(targets)):
            ti = time.perf_counter()
            ik = solve_goal_ik(
                self.core,
                targets.Ts_world_palm[k : k + 1],
                targets.thetas_pre[k : k + 1],
                q_start,
                checker,
                replace(cfg.ik, seed=cfg.ik.seed + k),
            )
            ik_s += time.perf_counter() - ti
            query = _Query(key, world, spec, q_start, ik.qs[0], _query_seed(cfg.seed, k), cfg)
            answers.append(self._local.answer(query, checker))
        t1 = time.perf_counter()
        traj = self._trajectories(answers, checker)
        timings = self._timings(answers)
        timings.update(ik_s=ik_s, plan_s=t1 - t0 - ik_s, retime_s=time.perf_counter() - t1)
        return traj, cfg.dt, timings


def _query_seed(seed: int, k: int) -> int:
    """A positive OMPL seed per (config seed, target index)."""
    return int((seed * 1_000_003 + k) % (2**31 - 2)) + 1

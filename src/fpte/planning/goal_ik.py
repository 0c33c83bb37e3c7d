"""Collision-aware inverse kinematics of K palm goals, vectorized over K goals x S seeds.

For each goal (palm pose ``T_world_palm`` with the hand joints fixed to its ``theta_p``) the
solver runs S seeds at once: ``q_start`` itself, perturbations of it (short motions), and
uniform random arm configurations. Each seed follows Levenberg-Marquardt steps on the
weighted 6-D palm error (accept a step when the error drops, else reject it and raise the
damping), projected onto the joint limits. A seed stops as soon as its palm is within
``ik_tolerance`` (position, metres) and ``rotation_tolerance_deg`` (geodesic) of the goal: the
residual is *allowed* up to the tolerance, which is the knob of the paper's IK-error ablation
(set ``stop_at_tolerance=False`` to keep refining and only accept up to it).

Then one solution per goal is chosen, in this order of preference, with collision checks
(`CollisionChecker.in_collision`) spent lazily, best candidates first:

1. converged and collision-free: the one closest to ``q_start`` (arm joints, L2). Converged
   solutions count as tied on error (all are within tolerance; with ``stop_at_tolerance=False``
   those refined to ~1e-6 m tie and merely accepted ones follow by error), and the tie is
   broken by joint distance, which gives planners the shortest motions;
2. collision-free but not converged (the goal is out of reach, under the table, or every
   converged seed collides): the least weighted error among the ``partial_checks`` best
   candidates (final seeds and snapshots taken every ``checkpoint_every`` iterations of each
   descent) and the last collision-free point of the joint-space segment from ``q_start``
   toward the least-error candidate (``segment_checks`` points); else ``q_start`` itself (with
   the goal's hand) when that is collision-free;
3. nothing collision-free at all (only when ``q_start`` collides): the least-error candidate,
   ``collision_free`` False.

Goals still without a converged collision-free solution get ``restarts`` more rounds with
fresh random seeds. Unreachable goals come back ``converged=False``; they never raise.

The descent is the one IK of fpte, `fpte.robot.ik.PoseIk` (compiled, on the robot core's
tree: only the bodies on the palm's chain, analytic Jacobian); this module adds the seeding,
the collision-aware choice and the fallbacks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from fpte._validate import as_array
from fpte.errors import ConfigError, PlanningError, ShapeError
from fpte.grasp.frames import as_transform
from fpte.robot.ik import PalmIkSource, PoseIk


class SupportsInCollision(Protocol):
    def in_collision(self, q: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class GoalIkConfig:
    """Knobs of :func:`solve_goal_ik`. Validated on construction (`ConfigError`)."""

    seeds: int = 12  # S per goal, q_start included
    iterations: int = 100  # LM iterations per round
    ik_tolerance: float = 0.005  # m, accepted residual palm position error
    rotation_tolerance_deg: float = 2.0  # accepted residual geodesic rotation error
    stop_at_tolerance: bool = True  # stop a seed once within tolerance (the ablation)
    damping: float = 1e-3  # initial LM damping (lambda, added to J J^T)
    step_limit: float = 0.4  # rad: largest joint change per iteration (the step is scaled)
    rotation_weight: float = 0.2  # metres per radian in the error norm
    near_start_fraction: float = 0.25  # of the random seeds, perturbations of q_start
    near_start_std: float = 0.3  # rad, std of those perturbations
    restarts: int = 1  # extra rounds with fresh seeds for goals without a solution
    checkpoint_every: int = 10  # iterations between snapshots (partial-solution candidates)
    partial_checks: int = 4  # collision checks per unsolved goal on its best partial candidates
    segment_checks: int = 8  # checks along the segment q_start -> best candidate (unsolved goals)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.seeds < 1:
            raise ConfigError(f"seeds must be >= 1, got {self.seeds}")
        if self.iterations < 0:
            raise ConfigError(f"iterations must be >= 0, got {self.iterations}")
        if not (np.isfinite(self.ik_tolerance) and self.ik_tolerance >= 0):
            raise ConfigError(f"ik_tolerance must be a finite length >= 0 m, got {self.ik_tolerance}")
        if not (np.isfinite(self.rotation_tolerance_deg) and self.rotation_tolerance_deg >= 0):
            raise ConfigError(
                f"rotation_tolerance_deg must be finite and >= 0, got {self.rotation_tolerance_deg}"
            )
        for name in ("damping", "step_limit", "rotation_weight"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be finite and > 0, got {v}")
        if not 0.0 <= self.near_start_fraction <= 1.0:
            raise ConfigError(f"near_start_fraction must be in [0, 1], got {self.near_start_fraction}")
        if self.near_start_std < 0:
            raise ConfigError(f"near_start_std must be >= 0, got {self.near_start_std}")
        if self.restarts < 0:
            raise ConfigError(f"restarts must be >= 0, got {self.restarts}")
        if self.partial_checks < 0 or self.segment_checks < 0:
            raise ConfigError(
                f"partial_checks and segment_checks must be >= 0, got {self.partial_checks}, "
                f"{self.segment_checks}"
            )
        if self.checkpoint_every < 1:
            raise ConfigError(f"checkpoint_every must be >= 1, got {self.checkpoint_every}")


@dataclass(frozen=True)
class GoalIkResult:
    """One chosen solution per goal (hand joints = the goal's theta_p)."""

    qs: np.ndarray  # [K, J]
    position_error: np.ndarray  # [K] m, palm vs goal
    rotation_error: np.ndarray  # [K] rad, geodesic palm vs goal
    converged: np.ndarray  # [K] bool, within the configured tolerances
    collision_free: np.ndarray  # [K] bool, qs passes CollisionChecker.in_collision

    def __len__(self) -> int:
        return int(self.qs.shape[0])

    @property
    def ok(self) -> np.ndarray:
        """[K] bool: converged and collision-free (a goal a planner can aim at exactly)."""
        return self.converged & self.collision_free


# ------------------------------------------------------------------------------ the solver
@dataclass
class _Pool:
    """Candidate configurations collected across rounds, not yet collision-checked."""

    goal: list[np.ndarray]
    q: list[np.ndarray]
    key: list[np.ndarray]  # lower is better (joint distance or weighted error)

    def add(self, goal: np.ndarray, q: np.ndarray, key: np.ndarray) -> None:
        if goal.size:
            self.goal.append(goal)
            self.q.append(q)
            self.key.append(key)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not self.goal:
            return np.zeros(0, int), np.zeros((0, 0)), np.zeros(0)
        return np.concatenate(self.goal), np.concatenate(self.q), np.concatenate(self.key)


def _best_per_goal(goal: np.ndarray, key: np.ndarray, K: int) -> np.ndarray:
    """Index of the least-``key`` entry of each goal in 0..K-1 (-1 where a goal has none)."""
    out = np.full(K, -1)
    if goal.size:
        order = np.lexsort((key, goal))
        gg, first = np.unique(goal[order], return_index=True)
        out[gg] = order[first]
    return out


def first_free(
    checker: SupportsInCollision,
    goal: np.ndarray,
    q: np.ndarray,
    key: np.ndarray,
    K: int,
    per_round: int = 4,
    max_checks: int | None = None,
) -> np.ndarray:
    """Per goal, the index of its lowest-``key`` candidate that is collision-free (-1: none).

    Checks lazily: the ``per_round`` best unchecked candidates of every unresolved goal go
    through ``checker.in_collision`` in one batch per round, so most goals cost one or two
    checks instead of one per seed. At most ``max_checks`` candidates per goal are tried.
    """
    out = np.full(K, -1)
    if goal.size == 0:
        return out
    order = np.lexsort((key, goal))
    g = goal[order]
    start = np.searchsorted(g, np.arange(K))
    rank = np.arange(g.size) - start[g]
    r0 = 0
    limit = g.size if max_checks is None else max_checks
    while r0 < limit:
        hi = min(r0 + per_round, limit)
        sel = np.flatnonzero((rank >= r0) & (rank < hi) & (out[g] < 0))
        if sel.size == 0:
            break
        free = ~np.asarray(checker.in_collision(q[order[sel]]), dtype=bool)
        hit = sel[free]  # sorted by (goal, key): the first hit per goal is its best
        gg, first = np.unique(g[hit], return_index=True)
        out[gg] = order[hit[first]]
        r0 = hi
    return out


def validate_goals(
    Ts_world_palm: np.ndarray, thetas_pre: np.ndarray, n_hand: int
) -> tuple[np.ndarray, np.ndarray]:
    """Goals as arrays [K, 4, 4] and [K, H], or raise ShapeError / NonFiniteError / PlanningError."""
    T = as_array(Ts_world_palm, (None, 4, 4), "Ts_world_palm")
    if T.shape[0] == 0:
        raise PlanningError("goal IK: K must be at least 1 goal")
    try:
        T = as_transform(T, "Ts_world_palm")
    except ShapeError as exc:
        raise PlanningError(f"goal IK: {exc}") from exc
    th = as_array(thetas_pre, (T.shape[0], n_hand), "thetas_pre")
    return T, th


def solve_goal_ik(
    kin: PalmIkSource,
    Ts_world_palm: np.ndarray,
    thetas_pre: np.ndarray,
    q_start: np.ndarray,
    checker: SupportsInCollision,
    cfg: GoalIkConfig | None = None,
) -> GoalIkResult:
    """Collision-free arm configurations putting the palm at each of K goals (see module doc).

    Args:
        kin: the robot with its base placed: its `RobotCore` (or a `BatchKinematics`).
        Ts_world_palm: ``[K, 4, 4]`` goal palm poses in the world frame.
        thetas_pre: ``[K, H]`` hand joints at each goal (held fixed during IK).
        q_start: ``[J]`` the robot's current configuration; one seed, and the reference for
            the joint-distance tie break.
        checker: anything with ``in_collision(q [B, J]) -> bool [B]`` (a `CollisionChecker`).
        cfg: solver knobs.
    """
    cfg = cfg or GoalIkConfig()
    robot = kin.robot
    A, J = robot.n_arm, robot.n_joints
    Tg, th = validate_goals(Ts_world_palm, thetas_pre, robot.n_hand)
    q0 = as_array(q_start, (J,), "q_start")
    K = Tg.shape[0]
    lo, hi = robot.joint_limits
    th = np.clip(th, lo[A:], hi[A:])
    solver = PoseIk(
        kin.palm_ik,
        Tg,
        lo,
        hi,
        iterations=cfg.iterations,
        damping=cfg.damping,
        step_limit=cfg.step_limit,
        rotation_weight=cfg.rotation_weight,
        position_tolerance=cfg.ik_tolerance,
        rotation_tolerance=np.deg2rad(cfg.rotation_tolerance_deg),
        stop_at_tolerance=cfg.stop_at_tolerance,
        checkpoint_every=cfg.checkpoint_every,
    )
    partial = _Pool([], [], [])  # not converged: keyed by weighted error
    q_ok = np.zeros((K, J))
    ok = np.zeros(K, dtype=bool)
    aim_q = np.zeros((K, J))  # least-error candidate per goal, colliding or not
    aim_s = np.full(K, np.inf)

    def collect(goal: np.ndarray, q: np.ndarray) -> None:
        """Converged candidates of unresolved goals are checked now (closest to q_start
        first); the rest wait in the partial pool."""
        if goal.size == 0:
            return
        pe, re, _ = solver.errors(q, goal)
        key = pe + cfg.rotation_weight * re
        b = _best_per_goal(goal, key, K)
        g = np.flatnonzero(b >= 0)
        g = g[key[b[g]] < aim_s[g]]
        aim_q[g], aim_s[g] = q[b[g]], key[b[g]]
        conv = solver.converged_of(pe, re) & ~ok[goal]
        partial.add(goal[~conv], q[~conv], key[~conv])
        c = np.flatnonzero(conv)
        dist = np.linalg.norm(q[c, :A] - q0[:A], axis=1)
        # converged solutions tie on error; when refining, only those refined to the stop
        # tolerance tie, and merely accepted ones come after them by error
        precise = (pe[c] <= solver.stop_pos) & (re[c] <= solver.stop_rot)
        dist = np.where(precise, dist, 1e6 + key[c])
        best = first_free(checker, goal[c], q[c], dist, K)
        found = best >= 0
        q_ok[found] = q[c[best[found]]]
        ok[found] = True

    # q_start with each goal's hand: the collision-free fallback of every goal
    all_goals = np.arange(K)
    q_start_g = np.tile(q0, (K, 1))
    q_start_g[:, A:] = th
    start_free = ~np.asarray(checker.in_collision(q_start_g), dtype=bool)
    collect(all_goals, q_start_g)

    rng = np.random.default_rng(cfg.seed)
    for rnd in range(cfg.restarts + 1):
        pending = np.flatnonzero(~ok)
        if pending.size == 0:
            break
        q, goal = _seeds(rng, pending, th, q0, cfg, lo, hi, include_start=rnd == 0, n_arm=A)
        q, snap_goal, snap_q = solver.descend(q, goal)
        collect(goal, q)
        collect(snap_goal, snap_q)

    qs, free = _fill_unsolved(
        checker, solver, cfg, partial, q_ok, ok, aim_q, aim_s, q_start_g, start_free, K, J
    )
    pe, re, _ = solver.errors(qs, all_goals)
    return GoalIkResult(
        qs=qs,
        position_error=pe,
        rotation_error=re,
        converged=solver.converged_of(pe, re),
        collision_free=free,
    )


def _fill_unsolved(
    checker: SupportsInCollision,
    solver: PoseIk,
    cfg: GoalIkConfig,
    partial: _Pool,
    q_ok: np.ndarray,
    ok: np.ndarray,
    aim_q: np.ndarray,
    aim_s: np.ndarray,
    q_start_g: np.ndarray,
    start_free: np.ndarray,
    K: int,
    J: int,
) -> tuple[np.ndarray, np.ndarray]:
    """(solutions [K, J], collision-free [K]): the converged collision-free ones, and for the
    other goals the fallbacks (2) and (3) of the module doc, in that order."""
    qs = q_ok.copy()
    free = ok.copy()
    missing = ~ok
    if not np.any(missing):
        return qs, free
    pg, pq, pk = partial.arrays()
    keep = missing[pg]
    pg, pq, pk = pg[keep], pq[keep], pk[keep]
    # (1) the best few partial candidates, lazily checked
    best = first_free(checker, pg, pq, pk, K, max_checks=cfg.partial_checks)
    found = best >= 0
    qs[found] = pq[best[found]]
    score = np.full(K, np.inf)
    score[found] = pk[best[found]]
    # (2) the collision-free prefix of the joint-space segment from q_start toward the
    # least-error candidate (converged ones included): stops right before contact
    seg = np.flatnonzero(missing & start_free & np.isfinite(aim_s))
    if seg.size and cfg.segment_checks:
        n = cfg.segment_checks
        f = np.arange(1, n + 1) / n
        pts = q_start_g[seg, None] + f[None, :, None] * (aim_q[seg, None] - q_start_g[seg, None])
        hit = np.asarray(checker.in_collision(pts.reshape(-1, J)), dtype=bool).reshape(-1, n)
        prefix = np.argmax(np.concatenate([hit, np.ones((seg.size, 1), bool)], 1), axis=1)
        has = prefix > 0
        g_seg, q_seg = seg[has], pts[has, prefix[has] - 1]
        pe_s, re_s, _ = solver.errors(q_seg, g_seg)
        s_seg = pe_s + cfg.rotation_weight * re_s
        better = s_seg < score[g_seg]
        qs[g_seg[better]] = q_seg[better]
        score[g_seg[better]] = s_seg[better]
        found[g_seg[better]] = True
    free |= found
    # (3) stay at q_start (with the goal's hand) if that is free
    fallback = missing & ~found & start_free
    qs[fallback] = q_start_g[fallback]
    free[fallback] = True
    # (4) nothing collision-free at all (q_start collides): least error, flagged
    none = missing & ~free
    qs[none] = aim_q[none]
    return qs, free


def _seeds(
    rng: np.random.Generator,
    goals: np.ndarray,
    th: np.ndarray,
    q0: np.ndarray,
    cfg: GoalIkConfig,
    lo: np.ndarray,
    hi: np.ndarray,
    include_start: bool,
    n_arm: int,
) -> tuple[np.ndarray, np.ndarray]:
    """S seeds per goal, [len(goals) * S, J], and the goal index of each."""
    A, S, Kp = n_arm, cfg.seeds, goals.size
    q = np.empty((Kp, S, q0.shape[0]))
    q[:, :, :A] = rng.uniform(lo[:A], hi[:A], size=(Kp, S, A))
    first = 1 if include_start else 0
    n_near = min(int(round(cfg.near_start_fraction * (S - 1))), S - first)
    if n_near:
        noise = rng.normal(0.0, cfg.near_start_std, size=(Kp, n_near, A))
        q[:, first : first + n_near, :A] = np.clip(q0[:A] + noise, lo[:A], hi[:A])
    if first:
        q[:, 0, :A] = q0[:A]
    q[:, :, A:] = th[goals][:, None, :]
    return q.reshape(Kp * S, -1), np.repeat(goals, S)

"""The paper's main comparison: grasp success of FPTE against the traditional pipeline on the
same scenes (same object placements, same observations, same proposals' seeds).

Scene i places object ``objects[i % n]`` (the set in a seeded random order) by
``SceneConfig.seed = 1000 * seed + i`` (other seeds than the data generator's scenes use, which
draw placements from their own per-scene rng)."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from fpte._defaults import DEFAULT_K
from fpte._jsonsafe import finite_json
from fpte.errors import ConfigError, FpteError
from fpte.pipeline.episode import EpisodeResult


@dataclass(frozen=True)
class CompareConfig:
    objects: str = "train"  # object set, or a comma-separated list of object names
    n_scenes: int = 20
    strategies: tuple[str, ...] = ("fpte", "traditional")
    k: int = DEFAULT_K
    planner: str = "fabrics"
    max_plans: int = 3
    seed: int = 0
    n_cloud_points: int = 1024

    def __post_init__(self) -> None:
        if self.n_scenes < 1 or self.k < 1:
            raise ConfigError("CompareConfig: n_scenes and k must be >= 1")
        if not self.strategies:
            raise ConfigError("CompareConfig: at least one strategy")


@dataclass(frozen=True)
class EpisodeRow:
    scene: int
    object_name: str
    scene_seed: int
    strategy: str
    executed: bool
    success: bool
    diverged: bool
    abstained: bool
    score: float  # the evaluator's probability for the executed grasp (NaN: none)
    reached: bool  # the executed trajectory reached its target
    plan_calls: int
    reason: str
    decide_s: float
    wall_s: float
    error: str = ""  # the fpte error that ended the episode (then a failure), "" when none
    # the approach's contacts (`EpisodeResult`): the robot with the target before closing,
    # with the table, with the obstacles, and how many other objects it touched
    target_contact: bool = False
    table_contact: bool = False
    obstacle_contact: bool = False
    other_objects_touched: int = 0

    @classmethod
    def failed(cls, scene: int, object_name: str, scene_seed: int, strategy: str, error: str) -> EpisodeRow:
        """The row of an episode an `FpteError` ended: a failure, nothing executed."""
        nan = float("nan")
        return cls(
            scene,
            object_name,
            scene_seed,
            strategy,
            False,
            False,
            False,
            False,
            nan,
            False,
            0,
            error,
            nan,
            nan,
            error,
        )


def episode_row(
    scene: object,
    strategy: object,
    basis: object,
    scene_index: int,
    object_name: str,
    scene_seed: int,
    n_points: int,
) -> EpisodeRow:
    """Run one episode (`fpte.pipeline.run_episode`) and book it as a row."""
    from fpte.pipeline import run_episode

    res = run_episode(scene, strategy, basis, n_points=n_points, seed=scene_seed)  # type: ignore[arg-type]
    return book_row(res, scene_index, object_name, scene_seed)


def book_row(res: EpisodeResult, scene_index: int, object_name: str, scene_seed: int) -> EpisodeRow:
    """An executed (or unexecuted) episode as a row."""
    d = res.decision
    return EpisodeRow(
        scene=scene_index,
        object_name=object_name,
        scene_seed=scene_seed,
        strategy=d.strategy,
        executed=res.executed,
        success=res.success,
        diverged=res.diverged,
        abstained=d.abstained,
        score=d.score,
        reached=bool(d.index is not None and d.reached[d.index]),
        plan_calls=d.plan_calls,
        reason=d.reason,
        decide_s=d.timings.get("total_s", float("nan")),
        wall_s=res.wall_s,
        target_contact=res.unintended_contact,
        table_contact=res.table_contact,
        obstacle_contact=res.obstacle_contact,
        other_objects_touched=res.other_objects_touched,
    )


@dataclass
class CompareReport:
    config: dict[str, object]
    generator: str
    evaluator: str
    rows: list[EpisodeRow] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def summary(self) -> dict[str, dict[str, float]]:
        out = {}
        for s in dict.fromkeys(r.strategy for r in self.rows):
            rs = [r for r in self.rows if r.strategy == s]
            n, ok = len(rs), sum(r.success for r in rs)
            ex = [r for r in rs if r.executed]
            lo, hi = wilson(ok, n)
            out[s] = {
                "episodes": float(n),
                "success_rate": ok / n,
                "success_ci95_lo": lo,
                "success_ci95_hi": hi,
                "executed_rate": len(ex) / n,
                "success_when_executed": sum(r.success for r in ex) / len(ex) if ex else float("nan"),
                "mean_score_executed": float(np.mean([r.score for r in ex])) if ex else float("nan"),
                "reached_when_executed": sum(r.reached for r in ex) / len(ex) if ex else float("nan"),
                "mean_plan_calls": float(np.mean([r.plan_calls for r in rs])),
                "mean_decide_s": float(np.mean([r.decide_s for r in rs])),
            }
        return out

    def to_json(self) -> str:
        payload = {**asdict(self), "summary": self.summary()}
        return json.dumps(finite_json(payload), indent=2)


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a proportion k / n."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


def _object_names(objects: str) -> list[str]:
    from fpte.scene.objects import SPLITS, list_objects

    if objects in SPLITS:
        return list(list_objects(objects))
    names = [n.strip() for n in objects.split(",") if n.strip()]
    known = set(list_objects("all"))
    unknown = [n for n in names if n not in known]
    if not names or unknown:
        raise ConfigError(
            f"unknown objects {unknown or objects!r}; use an object set or names from `fpte scene --list`"
        )
    return names


def run_compare(
    cfg: CompareConfig,
    proposer: object,
    evaluator: object,
    progress: Callable[[EpisodeRow], None] | None = None,
    robot: object | None = None,
) -> CompareReport:
    """Every strategy on every scene; a scene whose episode raises an fpte error is recorded in
    ``errors`` (and counts for no strategy), never silently dropped."""
    from fpte.bps import BasisPointSet, BpsConfig
    from fpte.pipeline import StrategyConfig, make_strategy
    from fpte.robot import RobotModel
    from fpte.scene.scene import build_scene
    from fpte.scene.scene_config import ObjectPlacement, SceneConfig

    names = _object_names(cfg.objects)
    if len(names) > 1:  # a seeded order, so that a short run spans the object families
        names = [names[j] for j in np.random.default_rng(cfg.seed).permutation(len(names))]
    rob = robot if robot is not None else RobotModel.lbr4_allegro()
    basis = BasisPointSet.from_config(BpsConfig())
    scfg = StrategyConfig(k=cfg.k, planner=cfg.planner, max_plans=cfg.max_plans, seed=cfg.seed)
    strategies = [make_strategy(s, proposer, evaluator, rob, config=scfg) for s in cfg.strategies]  # type: ignore[arg-type]
    report = CompareReport(
        config=asdict(cfg),
        generator=getattr(proposer, "name", "?"),
        evaluator=getattr(evaluator, "name", "?"),
    )
    t_all = time.perf_counter()
    for i in range(cfg.n_scenes):
        name = names[i % len(names)]
        seed = 1000 * cfg.seed + i
        rows: list[EpisodeRow] = []
        try:
            for st in strategies:
                scene = build_scene(SceneConfig(objects=(ObjectPlacement(name),), seed=seed), robot=rob)  # type: ignore[arg-type]
                rows.append(episode_row(scene, st, basis, i, name, seed, cfg.n_cloud_points))
        except FpteError as exc:
            report.errors.append(f"scene {i} ({name}, seed {seed}): {type(exc).__name__}: {exc}")
            continue
        report.rows.extend(rows)
        if progress is not None:
            for r in rows:
                progress(r)
    report.seconds = time.perf_counter() - t_all
    return report


def format_summary(summary: dict[str, dict[str, float]]) -> str:
    """A fixed-width table of `CompareReport.summary`."""
    head = ("strategy", "episodes", "success", "95% CI", "executed", "succ|exec", "score|exec", "plans")
    lines = ["  ".join(f"{h:>11s}" for h in head)]
    for s, v in summary.items():
        ci = f"{v['success_ci95_lo']:.2f}-{v['success_ci95_hi']:.2f}"
        cells = (
            s,
            f"{int(v['episodes'])}",
            f"{v['success_rate']:.3f}",
            ci,
            f"{v['executed_rate']:.3f}",
            f"{v['success_when_executed']:.3f}",
            f"{v['mean_score_executed']:.3f}",
            f"{v['mean_plan_calls']:.2f}",
        )
        lines.append("  ".join(f"{c:>11s}" for c in cells))
    return "\n".join(lines)

"""Timing one FPTE decision, stage by stage (`fpte bench decision`; a benchmark, never a test).

One seeded table scene is observed once (camera ray cast -> object cloud -> object frame and
BPS, the planning world from the cloud); then, for every proposer and every K, one
`FpteStrategy` decision: propose K grasps, plan to all K, evaluate the terminal grasps, choose.
The learned proposers (cvae, diffusion, mdn) and the evaluator are the shipped models
(``models="shipped"``, what `fpte bench decision` runs by default: ``diffusion`` is the default
generator, `DEFAULT_GENERATOR`) or **freshly initialised** ones (``models="fresh"``); a weight
file given for a model (``weights``) overrides either. Fresh models' initial weights are seeded
by the scene seed, so a command proposes the same grasps in every run; their timings do not
depend on the weights, but their samples do (how many targets are reached, so how long the
plan takes), so the fresh models' grasp normalizers are fitted to the heuristic proposer's
grasps on this scene (samples spread like plausible grasps around the object instead of around
the object frame's origin in standard units). The heuristic proposer is reported separately.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from typing import TYPE_CHECKING

import numpy as np
import torch

from fpte.errors import ConfigError

if TYPE_CHECKING:
    from fpte.models import GraspModel

LEARNED = ("cvae", "diffusion", "mdn")
MODELS = ("shipped", "fresh")


def shipped_name(model: str) -> str:
    """The shipped model a bench model name stands for: ``diffusion`` is the default generator
    (`DEFAULT_GENERATOR`, the distilled sampler a decision uses), the others their own name."""
    from fpte._defaults import DEFAULT_GENERATOR

    return DEFAULT_GENERATOR if model == "diffusion" else model


@dataclass(frozen=True)
class DecisionBenchConfig:
    ks: tuple[int, ...] = (1, 32, 128)
    proposers: tuple[str, ...] = (*LEARNED, "heuristic")
    planner: str = "fabrics"
    seed: int = 0  # scene seed (object and placement), and the decisions' seed
    objects: str = "train"
    n_cloud_points: int = 1024
    sample_k: int = 512  # generator sampling alone is also timed at this K (0: skip)
    repeat: int = 1  # decisions per row; the one with the median total time is kept
    weights: tuple[tuple[str, str], ...] = ()  # (model name, weights file) pairs; override `models`
    models: str = "fresh"  # the models without a weights file: "shipped" or "fresh"
    # the decision's final path check (`StrategyConfig.check_paths`): "best-first" (FPTE's
    # default) or "all"; both may be given, each K then timed once with each
    check_paths: tuple[str, ...] = ("best-first",)
    planner_options: tuple[str, ...] = ()  # "KEY=VALUE" overrides of the planner's config

    def __post_init__(self) -> None:
        if self.models not in MODELS:
            raise ConfigError(f"DecisionBenchConfig.models must be one of {MODELS}, got {self.models!r}")
        if not self.ks or min(self.ks) < 1:
            raise ConfigError(f"DecisionBenchConfig.ks must be K values >= 1, got {self.ks}")
        unknown = sorted(set(self.proposers) - {*LEARNED, "heuristic"})
        if not self.proposers or unknown:
            raise ConfigError(
                f"DecisionBenchConfig.proposers: unknown {unknown}; choose from {(*LEARNED, 'heuristic')}"
            )
        from fpte.pipeline.strategy import CHECK_PATHS
        from fpte.planning.planner import planner_config

        planner_config(self.planner, self.planner_options)  # a ConfigError for a bad option

        if not self.check_paths or set(self.check_paths) - set(CHECK_PATHS):
            raise ConfigError(
                f"DecisionBenchConfig.check_paths: each of {CHECK_PATHS}, got {self.check_paths}"
            )
        if self.repeat < 1 or self.sample_k < 0 or self.n_cloud_points < 10:
            raise ConfigError("DecisionBenchConfig: repeat >= 1, sample_k >= 0, n_cloud_points >= 10")


@dataclass(frozen=True)
class DecisionRow:
    proposer: str
    k: int
    propose_s: float
    plan_s: float
    evaluate_s: float
    check_s: float  # the final path check after the evaluator (best-first), 0 where in plan_s
    choose_s: float  # the rest of the decision: targets, terminal grasps, the choice
    decision_s: float  # the whole decision (propose + plan + evaluate + check + choose)
    collision_free_rate: float  # of the checked trajectories
    reached_rate: float
    executes: bool
    check_paths: str = "best-first"
    checked: int = 0  # trajectories whose final check ran


@dataclass
class DecisionBenchReport:
    config: dict[str, object]
    scene_object: str
    weights: dict[str, str]  # model name -> "fresh" or its file (a shipped one's path included)
    observe_s: float  # depth camera ray cast -> object cloud
    bps_s: float  # object frame + BPS encoding of the cloud
    world_s: float  # planning world from the scene and the cloud
    rows: list[DecisionRow] = field(default_factory=list)
    sample_ms: dict[str, float] = field(default_factory=dict)  # generator sampling at sample_k
    evaluate_sample_ms: float = float("nan")  # the evaluator on sample_k grasps
    torch_threads: int = 0

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


def fresh_model(name: str, seed: int, bps: torch.Tensor, grasps: torch.Tensor) -> GraspModel:
    """A freshly initialised model (eval mode) with its normalizers fitted to ``grasps`` [G, D]
    on ``bps`` [1, P]. Its initial weights come from torch's global generator, seeded here from
    ``seed`` and the model's name (and restored after), so that the same bench command proposes
    the same grasps in every process."""
    from fpte.models import make_model

    with torch.random.fork_rng():
        torch.manual_seed(int(seed) * 1000 + sum(name.encode()))
        m = make_model(name)
    m.fit_normalizers(bps, grasps)
    return m.eval()


def _median_by_total(decide: Callable[[], object], repeat: int) -> object:
    runs = [decide() for _ in range(repeat)]
    totals = [r.timings["total_s"] for r in runs]  # type: ignore[attr-defined]
    return runs[int(np.argsort(totals)[len(totals) // 2])]


def _time_ms(fn: Callable[[], object], repeat: int = 5) -> float:
    fn()  # warm-up
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)) * 1e3


def run_decision_bench(
    cfg: DecisionBenchConfig, progress: Callable[[DecisionRow], None] | None = None
) -> DecisionBenchReport:
    """Every (proposer, K) decision on one observed scene; see the module doc."""
    from fpte.bps import BasisPointSet, BpsConfig
    from fpte.grasp.heuristic import HeuristicConfig, propose_grasps
    from fpte.models import GraspEvaluator, GraspGenerator, load_model
    from fpte.models.diffusion import DiffusionGenerator, sampling_in_bfloat16
    from fpte.pipeline import FpteStrategy, GeneratorProposer, HeuristicProposer, StrategyConfig
    from fpte.pipeline.observation import observation_from_cloud, planning_world
    from fpte.pipeline.proposers import Proposer
    from fpte.planning.world_model import WorldModel
    from fpte.scene.camera import DepthCamera
    from fpte.scene.objects import list_objects
    from fpte.scene.scene import build_scene
    from fpte.scene.scene_config import ObjectPlacement, SceneConfig

    rng = np.random.default_rng(cfg.seed)
    # library v3's sets: the benchmark's scene stays the same object as the library grows, so
    # its timings compare across versions
    names = list_objects(cfg.objects, 3)
    name = names[int(rng.integers(len(names)))]
    scene = build_scene(SceneConfig(objects=(ObjectPlacement(name),), seed=cfg.seed))
    robot = scene.robot
    d = scene.new_data()
    basis = BasisPointSet.from_config(BpsConfig())
    camera = DepthCamera(scene)
    camera.observe(d, n_points=cfg.n_cloud_points, rng=np.random.default_rng(cfg.seed))  # warm-up
    t0 = time.perf_counter()
    cloud = camera.observe(d, n_points=cfg.n_cloud_points, rng=np.random.default_rng(cfg.seed))
    t1 = time.perf_counter()
    obs = observation_from_cloud(cloud.points_world, basis, float(scene.table_top_z))
    t2 = time.perf_counter()
    world = planning_world(obs, WorldModel.from_scene(scene, include_objects=False))
    t3 = time.perf_counter()

    given = dict(cfg.weights)
    if cfg.models == "shipped":
        from fpte.models.pretrained import pretrained_path

        for m in (*LEARNED, "evaluator"):
            if m not in given and (m in cfg.proposers or m == "evaluator"):
                given[m] = str(pretrained_path(shipped_name(m)))
    popts: dict[str, object] = {}
    if cfg.planner_options:
        from fpte.planning.planner import planner_config

        popts["config"] = planner_config(cfg.planner, cfg.planner_options)
    learned = [p for p in cfg.proposers if p in LEARNED]
    fit_grasps: torch.Tensor | None = None

    def reference_grasps() -> torch.Tensor:
        """64 heuristic grasps of the scene: the fresh models' normalizers, the evaluator's
        timing input."""
        ref = propose_grasps(
            obs.points_world,
            obs.T_world_object,
            robot,
            HeuristicConfig(n_grasps=64, seed=cfg.seed),
            obs.table_z,
        )
        return torch.from_numpy(ref.to_vector().astype(np.float32))

    if any(m not in given for m in (*learned, "evaluator")):
        fit_grasps = reference_grasps()
    bps_row = torch.from_numpy(np.asarray(obs.bps, dtype=np.float32))[None]

    def model(name: str, kind: str) -> object:
        if name in given:
            return load_model(given[name], kind=kind)  # type: ignore[arg-type]
        assert fit_grasps is not None
        return fresh_model(name, cfg.seed, bps_row, fit_grasps)

    evaluator = model("evaluator", "evaluator")
    assert isinstance(evaluator, GraspEvaluator)
    report = DecisionBenchReport(
        config=asdict(cfg),
        scene_object=name,
        weights={m: given.get(m, "fresh") for m in (*learned, "evaluator")},
        observe_s=t1 - t0,
        bps_s=t2 - t1,
        world_s=t3 - t2,
        torch_threads=torch.get_num_threads(),
    )
    for pname in cfg.proposers:
        proposer: Proposer
        if pname == "heuristic":
            proposer = HeuristicProposer(robot)
        else:
            gen = model(pname, "generator")
            assert isinstance(gen, GraspGenerator)
            proposer = GeneratorProposer(gen, robot)
            if cfg.sample_k:
                report.sample_ms[pname] = _time_ms(partial(proposer.propose, obs, cfg.sample_k, cfg.seed))
                if isinstance(gen, DiffusionGenerator) and sampling_in_bfloat16(gen.sampling, gen.device):
                    # the same sampler in float32 beside it, where the default is bfloat16
                    default = gen.sampling
                    gen.sampling = replace(default, precision="float32")
                    report.sample_ms[f"{pname}@float32"] = _time_ms(
                        partial(proposer.propose, obs, cfg.sample_k, cfg.seed)
                    )
                    gen.sampling = default
        for k, check_paths in [(k, c) for k in cfg.ks for c in cfg.check_paths]:
            scfg = StrategyConfig(k=k, planner=cfg.planner, seed=cfg.seed, check_paths=check_paths)
            strategy = FpteStrategy(proposer, evaluator, robot, scfg, planner_options=popts)
            if (
                k == cfg.ks[0] and check_paths == cfg.check_paths[0]
            ):  # warm-up (planner caches, pools), not timed
                FpteStrategy(
                    proposer,
                    evaluator,
                    robot,
                    StrategyConfig(k=1, planner=cfg.planner),
                    planner_options=popts,
                ).decide(obs, world, robot.q_home, scene.T_world_base)
            dec = _median_by_total(
                partial(strategy.decide, obs, world, robot.q_home, scene.T_world_base), cfg.repeat
            )
            t = dec.timings  # type: ignore[attr-defined]
            checked, free = dec.path_checked, dec.collision_free  # type: ignore[attr-defined]
            check_s = t.get("check_s", 0.0)
            row = DecisionRow(
                proposer=pname,
                k=k,
                propose_s=t["propose_s"],
                plan_s=t["plan_s"],
                evaluate_s=t["evaluate_s"],
                check_s=check_s,
                choose_s=t["total_s"] - t["propose_s"] - t["plan_s"] - t["evaluate_s"] - check_s,
                decision_s=t["total_s"],
                collision_free_rate=float(np.mean(free[checked])) if checked.any() else float("nan"),
                reached_rate=float(np.mean(dec.reached)),  # type: ignore[attr-defined]
                executes=bool(dec.executes),  # type: ignore[attr-defined]
                check_paths=check_paths,
                checked=int(checked.sum()),
            )
            report.rows.append(row)
            if progress is not None:
                progress(row)
    if cfg.sample_k:  # with every model trained, the heuristic's grasps are drawn for this alone
        pool = fit_grasps if fit_grasps is not None else reference_grasps()
        g = pool[torch.randint(len(pool), (cfg.sample_k,), generator=torch.Generator().manual_seed(0))]
        report.evaluate_sample_ms = _time_ms(lambda: evaluator.predict(bps_row[0], g))
    return report


def format_report(report: DecisionBenchReport) -> str:
    """A fixed-width table of the report."""
    lines = [
        f"fpte bench decision: scene seed {report.config['seed']} ({report.scene_object}), "
        f"planner {report.config['planner']}, torch threads {report.torch_threads}",
        "models: "
        + ", ".join(f"{m} {w}" for m, w in report.weights.items())
        + (
            "  (fresh = freshly initialised; grasp normalizers fitted to heuristic grasps)"
            if "fresh" in report.weights.values()
            else ""
        ),
        f"observation: ray cast {report.observe_s * 1e3:.1f} ms, frame + BPS {report.bps_s * 1e3:.1f} ms, "
        f"planning world {report.world_s * 1e3:.1f} ms (once per scene, not in the decision)",
        f"{'proposer':10s} {'K':>4s} {'check':>10s} {'propose_s':>10s} {'plan_s':>8s} {'evaluate_s':>10s} "
        f"{'check_s':>8s} {'choose_s':>9s} {'decision_s':>10s} {'checked':>8s} {'coll_free':>9s} "
        f"{'reached':>8s}",
    ]
    for r in report.rows:
        lines.append(
            f"{r.proposer:10s} {r.k:4d} {r.check_paths:>10s} {r.propose_s:10.4f} {r.plan_s:8.3f} "
            f"{r.evaluate_s:10.4f} {r.check_s:8.4f} {r.choose_s:9.4f} {r.decision_s:10.3f} {r.checked:8d} "
            f"{r.collision_free_rate:9.2f} {r.reached_rate:8.2f}"
        )
    lines.append(
        "coll_free: of the checked trajectories (best-first checks in score order up to the first free one)"
    )
    if report.sample_ms:
        k = report.config["sample_k"]
        lines.append(
            f"sampling alone at K={k}: "
            + ", ".join(f"{n} {ms:.1f} ms" for n, ms in report.sample_ms.items())
            + f"; evaluator on {k} grasps {report.evaluate_sample_ms:.1f} ms"
        )
    return "\n".join(lines)

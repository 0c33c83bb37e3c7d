"""`fpte eval`: grasp success of several strategies on the same scenes, with Wilson intervals
and McNemar's exact test on each pair.

Scene i places object ``objects[i % n]`` (the set's order; a mesh directory's files in an order
drawn from the eval seed, `target_order`, so that fewer scenes than meshes still take their
targets from every kind of file, not from the first names in sorted order) the way the data
generator places objects: an rng seeded from ``scene_seed(seed, i)``
draws the `SceneConfig` seed, and the scene's placement config (table area, random yaw) does
the rest. The episode's camera (noise, holes, flying pixels, mask leak, calibration error) is
drawn from its scene seed (`episode_camera`: the data generator's camera model and ranges), or
is the nominal `CameraNoise()` with ``EvalConfig.camera = "nominal"``. Every strategy runs on
the same scene, camera, observation seed and proposal seed; an
`FpteError` ends that strategy's episode as a failure with the error in its row, never a
dropped row.

Size: a little over 500 lines because one study: its config, the per-scene runner, the three
ways of running scenes (in process, a process pool, Ray) and the report's summary and table
share the row and config types, and splitting them would spread one contract over modules.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fpte._defaults import DEFAULT_GENERATOR, DEFAULT_K, DEFAULT_MESH_DENSITY, DEFAULT_OVERSAMPLE
from fpte._jsonsafe import finite_json
from fpte.errors import ConfigError, FpteError, MeshError, SceneError, StartStateError
from fpte.experiments.compare import EpisodeRow, _object_names, book_row, wilson
from fpte.scene.environment import Environment as Environment
from fpte.scene.randomization import CAMERA_NOISE_FIELDS, CameraNoise, draw_camera

CAMERAS = ("drawn", "nominal")  # EvalConfig.camera
_CAMERA_STREAM = 0x63616D  # the episode camera's generator: (this, scene seed), apart from the rest


def episode_camera(scene_seed: int, camera: str = "drawn") -> CameraNoise:
    """The camera of the episode whose scene seed is ``scene_seed``: ``"drawn"`` draws it with
    `draw_camera` (the data generator's model and ranges) from a generator seeded by
    (``_CAMERA_STREAM``, ``scene_seed``), ``"nominal"`` is `CameraNoise()`. Every strategy of an
    episode sees the same one; the report's rows record it (`CameraNoise.to_vector`)."""
    if camera == "nominal":
        return CameraNoise()
    if camera != "drawn":
        raise ConfigError(f"camera must be one of {CAMERAS}, got {camera!r}")
    return draw_camera(np.random.default_rng((_CAMERA_STREAM, int(scene_seed))))


@dataclass(frozen=True)
class EvalConfig:
    objects: str = "test"  # object set (train, test, all), comma-separated names, or a mesh directory
    n_scenes: int = 20
    generator: str = DEFAULT_GENERATOR  # shipped model name, .safetensors file, or 'heuristic'
    evaluator: str = "evaluator"  # shipped model name or .safetensors file
    planner: str = "fabrics"
    strategies: tuple[str, ...] = ("fpte", "traditional")
    k: int = DEFAULT_K
    max_plans: int = 3
    seed: int = 0
    n_cloud_points: int = 1024
    environment: Environment = field(default_factory=Environment)
    reach_position_m: float = 0.005  # the planner's reach threshold (rotation: 14 deg per axis)
    save_decisions: str | None = None  # directory: one decision file per scene (fpte view decision)
    oversample: int = DEFAULT_OVERSAMPLE  # evaluator-guided: propose oversample * k, plan to the k best
    refine_steps: int = 0  # evaluator-guided refinement of the k kept (`RefineConfig`); 0: none
    mesh_rest_pose: str = "auto"  # a mesh directory's meshes: load_mesh_object's rest_pose
    mesh_density: float = DEFAULT_MESH_DENSITY  # a mesh directory's meshes: kg/m^3 (mass = density x volume)
    camera: str = "drawn"  # each episode's camera drawn from its seed, or "nominal" (`episode_camera`)
    # the believed camera pose refined against the table ("table") or the table and the robot
    # ("robot"): `fpte.scene.camera.refinement`
    camera_refine: str = "none"
    reach_screen: str = "auto"  # `fpte.pipeline.reach_screen`: "auto" (under a board), "on", "off"
    # FPTE under a board: candidates with room to lift preferred (`fpte.pipeline.lift_room_choice`)
    lift_room: bool = True
    # the planner's world fills the target's unseen side this deep (m; `planning_world`); None:
    # `OCCLUDED_DEPTH`
    occluded_depth: float | None = None
    # the planner's config: "KEY=VALUE" overrides of its defaults (`fpte.planning.planner_config`)
    planner_options: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        from fpte.pipeline.reach_screen import MODES
        from fpte.planning.planner import planner_config
        from fpte.scene.objects.rest_pose import REST_POSES

        planner_config(self.planner, self.planner_options)  # a ConfigError here, not in a worker

        if self.reach_screen not in MODES:
            raise ConfigError(f"EvalConfig.reach_screen {self.reach_screen!r} is not one of {MODES}")
        if self.camera not in CAMERAS:
            raise ConfigError(f"EvalConfig.camera {self.camera!r} is not one of {CAMERAS}")
        from fpte.scene.camera import CAMERA_REFINES

        if self.camera_refine not in CAMERA_REFINES:
            raise ConfigError(
                f"EvalConfig.camera_refine {self.camera_refine!r} is not one of {CAMERA_REFINES}"
            )
        if self.mesh_rest_pose not in REST_POSES:
            raise ConfigError(f"EvalConfig.mesh_rest_pose {self.mesh_rest_pose!r} is not one of {REST_POSES}")
        if not (math.isfinite(self.mesh_density) and self.mesh_density > 0.0):
            raise ConfigError(f"EvalConfig.mesh_density must be > 0 kg/m^3, got {self.mesh_density}")
        if self.refine_steps < 0:
            raise ConfigError(f"EvalConfig.refine_steps must be >= 0, got {self.refine_steps}")
        if self.occluded_depth is not None:
            from fpte.pipeline.observation import check_occluded_depth

            check_occluded_depth(self.occluded_depth, "EvalConfig.occluded_depth")
        if self.oversample < 1:
            raise ConfigError(f"EvalConfig.oversample must be >= 1, got {self.oversample}")
        if not 0.0 < self.reach_position_m <= 0.5:
            raise ConfigError(
                f"EvalConfig.reach_position_m must be in (0, 0.5] m, got {self.reach_position_m}"
            )
        if self.n_scenes < 1 or self.k < 1 or self.max_plans < 1 or self.n_cloud_points < 10:
            raise ConfigError(
                f"EvalConfig: scenes, k, max_plans must be >= 1 and cloud points >= 10, got "
                f"{self.n_scenes}, {self.k}, {self.max_plans}, {self.n_cloud_points}"
            )
        if not self.strategies:
            raise ConfigError("EvalConfig: name at least one strategy")


@dataclass(frozen=True)
class StrategySummary:
    episodes: int
    successes: int
    success_rate: float
    ci95: tuple[float, float]
    executed: int
    mean_score_executed: float  # NaN when nothing was executed
    # executed approaches that touched: the target before closing, another object, the table,
    # an obstacle (`EpisodeResult`)
    target_contacts: int = 0
    other_object_contacts: int = 0
    table_contacts: int = 0
    obstacle_contacts: int = 0


@dataclass(frozen=True)
class PairTest:
    """McNemar's exact test of two strategies on the scenes both ran."""

    a: str
    b: str
    a_only: int  # scenes a succeeded on and b failed
    b_only: int
    p_value: float


@dataclass
class EvalReport:
    config: EvalConfig
    objects: list[str]
    rows: list[EpisodeRow] = field(default_factory=list)
    seconds: float = 0.0

    def summary(self) -> dict[str, StrategySummary]:
        out = {}
        for s in self.config.strategies:
            rs = [r for r in self.rows if r.strategy == s]
            n, ok = len(rs), sum(r.success for r in rs)
            ex = [r.score for r in rs if r.executed]
            out[s] = StrategySummary(
                episodes=n,
                successes=ok,
                success_rate=ok / n if n else float("nan"),
                ci95=wilson(ok, n),
                executed=len(ex),
                mean_score_executed=float(np.mean(ex)) if ex else float("nan"),
                **contact_counts(rs),
            )
        return out

    def pair_tests(self) -> list[PairTest]:
        by = {(r.scene, r.strategy): r.success for r in self.rows}
        scenes = sorted({r.scene for r in self.rows})
        st = self.config.strategies
        out = []
        for i, a in enumerate(st):
            for b in st[i + 1 :]:
                both = [s for s in scenes if (s, a) in by and (s, b) in by]
                n10 = sum(by[s, a] and not by[s, b] for s in both)
                n01 = sum(by[s, b] and not by[s, a] for s in both)
                out.append(PairTest(a, b, n10, n01, mcnemar_exact(n10, n01)))
        return out

    def to_dict(self) -> dict[str, Any]:
        tests = self.pair_tests()
        summary: dict[str, Any] = {}
        for s, v in self.summary().items():
            summary[s] = {**asdict(v), "ci95": list(v.ci95)}
            summary[s]["mcnemar_p"] = {
                (t.b if t.a == s else t.a): t.p_value for t in tests if s in (t.a, t.b)
            }
        rows = []
        for r in self.rows:
            d = asdict(r)
            d["object"] = d.pop("object_name")
            # the episode's camera, in CameraNoise.to_vector order ("camera_fields")
            d["camera"] = [
                round(float(v), 7) for v in episode_camera(r.scene_seed, self.config.camera).to_vector()
            ]
            rows.append(d)
        return finite_json(
            {
                "summary": summary,
                "mcnemar": [asdict(t) for t in tests],
                "config": {**asdict(self.config), "strategies": list(self.config.strategies)},
                "objects": self.objects,
                "camera_fields": camera_vector_names(),
                "seconds": self.seconds,
                "rows": rows,
            }
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)


def camera_vector_names() -> list[str]:
    """The names of `CameraNoise.to_vector`'s values (a calibration triple as ``_x``, ``_y``, ``_z``)."""
    out: list[str] = []
    for name in CAMERA_NOISE_FIELDS:
        out += [f"{name}_{a}" for a in "xyz"] if name.startswith("calibration_") else [name]
    return out


def contact_counts(rows: Sequence[EpisodeRow]) -> dict[str, int]:
    """The executed approaches among ``rows`` that touched the target before closing, another
    object, the table, an obstacle."""
    ex = [r for r in rows if r.executed]
    return {
        "target_contacts": sum(r.target_contact for r in ex),
        "other_object_contacts": sum(r.other_objects_touched > 0 for r in ex),
        "table_contacts": sum(r.table_contact for r in ex),
        "obstacle_contacts": sum(r.obstacle_contact for r in ex),
    }


def mcnemar_exact(a_only: int, b_only: int) -> float:
    """Two-sided exact McNemar p-value: the binomial test of ``min(a_only, b_only)`` successes in
    ``a_only + b_only`` discordant pairs at p = 1/2 (1.0 without discordant pairs)."""
    if a_only < 0 or b_only < 0:
        raise ConfigError(f"discordant counts must be >= 0, got {a_only}, {b_only}")
    n, k = a_only + b_only, min(a_only, b_only)
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def resolve_objects(
    objects: str, rest_pose: str = "auto", progress: bool = False, density: float = DEFAULT_MESH_DENSITY
) -> tuple[list[str], Mapping[str, Any] | None]:
    """Object names for the scenes and, for a mesh directory, its `ObjectSpec`s by name (each
    mesh stood on the table by ``rest_pose``, its mass ``density`` (kg/m^3) times its volume,
    see `load_mesh_object`).

    Every mesh is loaded here once (the workers receive them loaded). A file that does not load
    keeps its name, with a warning: its scenes fail with its `MeshError`, for every strategy,
    and the others run. A directory in which no mesh loads raises that error."""
    p = Path(objects).expanduser()
    if p.is_dir():
        import warnings

        from fpte.scene.objects.mesh_import import open_mesh_directory

        specs = open_mesh_directory(p, rest_pose=rest_pose, density=density)
        # in worker processes, one progress bar (a first decomposition takes seconds, then cached)
        bad: dict[str, MeshError] = specs.preload(progress=progress)
        if len(bad) == len(specs):
            raise MeshError(f"no mesh in {str(p)!r} could be loaded; the first: {next(iter(bad.values()))}")
        for err in bad.values():
            warnings.warn(f"{err}; its scenes count as failed episodes", UserWarning, stacklevel=2)
        return sorted(specs), specs
    if os.sep in objects or objects.startswith("."):
        raise SceneError(
            f"--objects {objects!r} looks like a path but is not a directory; pass a directory of "
            "OBJ/STL/PLY meshes (metres), an object set (train, test, all) or object names"
        )
    return _object_names(objects), None


TARGET_ORDER = "seeded"  # how a mesh directory's files are ordered for the scenes (`target_order`)


def target_order(names: Sequence[str], seed: int) -> list[str]:
    """A mesh directory's files (sorted names) in the order scene i takes its target from,
    ``order[i % n]``: a permutation drawn from the eval ``seed``. Sorted names group a directory
    by kind (``ball_*``, ``blob_*``, ...), so with fewer scenes than meshes the sorted order
    would give every target to the first kinds."""
    rng = np.random.default_rng([int(seed), 0x0B1EC7])
    return [names[j] for j in rng.permutation(len(names))]


class SceneRunner:
    """What one worker builds once (robot, BPS, models, strategies) and reuses for every scene."""

    def __init__(self, cfg: EvalConfig, user_objects: Mapping[str, Any] | None, names: Sequence[str]) -> None:
        import torch

        from fpte.bps import BasisPointSet, BpsConfig
        from fpte.pipeline import StrategyConfig, make_strategy
        from fpte.pipeline.components import load_evaluator, make_proposer
        from fpte.robot import RobotModel
        from fpte.robot.numba_kinematics import set_kernel_threads

        torch.set_num_threads(1)
        set_kernel_threads(1)
        self.cfg, self.user_objects, self.names = cfg, user_objects, list(names)
        self.robot = RobotModel.lbr4_allegro()
        self.basis = BasisPointSet.from_config(BpsConfig())
        ev = load_evaluator(cfg.evaluator)
        proposer = make_proposer(cfg.generator, self.robot, ev, cfg.oversample, cfg.refine_steps)
        from fpte.pipeline.lift_room_choice import LiftRoomConfig
        from fpte.pipeline.reach_screen import ReachScreenConfig
        from fpte.planning.planner import ReachThreshold

        scfg = StrategyConfig(
            k=cfg.k, planner=cfg.planner, max_plans=cfg.max_plans, seed=cfg.seed,
            reach_screen=ReachScreenConfig(mode=cfg.reach_screen),
            lift_room=LiftRoomConfig(enabled=cfg.lift_room),
        )  # fmt: skip
        popts: dict[str, object] = {"threshold": ReachThreshold(position_m=cfg.reach_position_m)}
        if cfg.planner_options:
            from fpte.planning.planner import planner_config

            popts["config"] = planner_config(cfg.planner, cfg.planner_options)
        self.strategies = [
            make_strategy(s, proposer, ev, self.robot, config=scfg, planner_options=popts)
            for s in cfg.strategies
        ]

    def run(self, i: int) -> list[EpisodeRow]:
        from fpte.data.generate import scene_seed
        from fpte.pipeline.side_by_side import run_side_by_side
        from fpte.scene.scene import build_scene

        name = self.names[i % len(self.names)]
        rng = np.random.default_rng(scene_seed(self.cfg.seed, i))
        seed = int(rng.integers(2**31))
        try:  # one scene and one observation for every strategy
            for redraw in range(_START_REDRAWS + 1):
                # a placement whose observed object touches the robot's start state cannot be
                # planned from by any strategy: redrawn, as the data engine does
                scfg = self.cfg.environment.scene_config(self.names, name, seed)
                scene = build_scene(scfg, robot=self.robot, user_objects=self.user_objects)
                try:
                    camera = episode_camera(seed, self.cfg.camera)
                    sbs = run_side_by_side(
                        scene,
                        self.strategies,
                        self.basis,
                        self.cfg.n_cloud_points,
                        seed,
                        noise=camera,
                        camera_refine=self.cfg.camera_refine,
                        occluded_depth=self.cfg.occluded_depth,
                    )
                    break
                except StartStateError:
                    if redraw == _START_REDRAWS:
                        raise
                    seed = int(rng.integers(2**31))
        except FpteError as exc:
            why = f"{type(exc).__name__}: {exc}"
            return [EpisodeRow.failed(i, name, seed, st.name, why) for st in self.strategies]
        rows = []
        for st in self.strategies:
            if st.name in sbs.results:
                rows.append(book_row(sbs.results[st.name], i, name, seed))
            else:
                rows.append(EpisodeRow.failed(i, name, seed, st.name, sbs.errors[st.name]))
        if self.cfg.save_decisions and sbs.results:
            from pathlib import Path

            from fpte.pipeline.decision_file import save_decision_file, scene_description

            save_decision_file(
                Path(self.cfg.save_decisions) / f"scene_{i:05d}.npz",
                {n: r.decision for n, r in sbs.results.items()},
                sbs.observation,
                scene_description(scene),
                T_world_base=scene.T_world_base,
                q_start=scene.start,
                outcomes={n: (r.success if r.executed else None) for n, r in sbs.results.items()},
                meta={"command": "eval", "scene": i, "object": name, "seed": seed},
            )
        return rows


_START_REDRAWS = 4  # placements tried after the first when the start state touches the object
_RUNNER: SceneRunner | None = None


def _init_worker(cfg: EvalConfig, user_objects: Mapping[str, Any] | None, names: Sequence[str]) -> None:
    global _RUNNER
    _RUNNER = SceneRunner(cfg, user_objects, names)


def _run_in_worker(i: int) -> list[EpisodeRow]:
    assert _RUNNER is not None
    return _RUNNER.run(i)


def _ray_scene(cfg: EvalConfig, user_objects: Any, names: Sequence[str], i: int) -> list[EpisodeRow]:
    global _RUNNER
    if _RUNNER is None or _RUNNER.cfg != cfg or _RUNNER.names != list(names):
        _RUNNER = SceneRunner(cfg, user_objects, names)
    return _RUNNER.run(i)


def _scene_results(
    cfg: EvalConfig,
    user_objects: Mapping[str, Any] | None,
    names: Sequence[str],
    workers: int,
    ray_address: str | None,
    todo: Sequence[int],
) -> Iterator[list[EpisodeRow]]:
    if ray_address is not None:
        yield from _ray_results(cfg, user_objects, names, todo, workers, ray_address)
        return
    if workers == 1:
        runner = SceneRunner(cfg, user_objects, names)
        for i in todo:
            yield runner.run(i)
        return
    import multiprocessing as mp

    ctx = mp.get_context("forkserver")
    with ProcessPoolExecutor(
        workers, mp_context=ctx, initializer=_init_worker, initargs=(cfg, user_objects, names)
    ) as pool:
        pending: dict[Future[list[EpisodeRow]], int] = {}
        it = iter(todo)
        for i in it:  # at most 2 scenes per worker in flight
            pending[pool.submit(_run_in_worker, i)] = i
            if len(pending) >= 2 * workers:
                break
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in finished:
                pending.pop(f)
                yield f.result()
                nxt = next(it, None)
                if nxt is not None:
                    pending[pool.submit(_run_in_worker, nxt)] = nxt


def _ray_results(
    cfg: EvalConfig,
    user_objects: Mapping[str, Any] | None,
    names: Sequence[str],
    todo: Sequence[int],
    workers: int,
    address: str,
) -> Iterator[list[EpisodeRow]]:
    try:
        import ray
    except ImportError as exc:
        raise ConfigError("--ray needs the optional extra: pip install 'fpte[ray]'") from exc
    os.environ.setdefault("RAY_AUTH_MODE", "disabled")
    started_here = not ray.is_initialized()
    if started_here:
        if address == "local":
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1)(_ray_scene)
        objs = ray.put(user_objects)  # a mesh directory's loaded specs travel with it
        limit = 2 * max(1, int(ray.cluster_resources().get("CPU", workers)))
        it = iter(todo)
        pending = []
        for i in it:
            pending.append(remote.remote(cfg, objs, list(names), i))
            if len(pending) >= limit:
                break
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                yield ray.get(ref)
                nxt = next(it, None)
                if nxt is not None:
                    pending.append(remote.remote(cfg, objs, list(names), nxt))
    finally:
        if started_here:
            ray.shutdown()


def run_eval(
    cfg: EvalConfig,
    workers: int = 1,
    ray_address: str | None = None,
    progress: bool = False,
    on_scene: Callable[[list[EpisodeRow]], None] | None = None,
    scenes: Sequence[int] | None = None,
) -> EvalReport:
    """Every strategy of ``cfg`` on ``cfg.n_scenes`` scenes (or on the scene ids ``scenes``);
    rows sorted by scene, then strategy in ``cfg.strategies`` order. Names of models, planner
    and strategies are checked first."""
    from fpte.pipeline.components import check_planner, check_strategies, load_evaluator, make_proposer
    from fpte.robot import RobotModel

    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    check_strategies(cfg.strategies)
    check_planner(cfg.planner)
    make_proposer(cfg.generator, RobotModel.lbr4_allegro())  # fail here, not in every worker
    load_evaluator(cfg.evaluator)
    names, user_objects = resolve_objects(cfg.objects, cfg.mesh_rest_pose, progress, cfg.mesh_density)
    if user_objects is not None:
        names = target_order(names, cfg.seed)
        if cfg.n_scenes < len(names):
            import warnings

            warnings.warn(
                f"{cfg.n_scenes} scenes of {len(names)} meshes: {len(names) - cfg.n_scenes} meshes are no "
                "scene's target (drawn from the seed); --scenes >= the number of meshes covers them all",
                UserWarning,
                stacklevel=2,
            )
    report = EvalReport(config=cfg, objects=names)
    todo = list(range(cfg.n_scenes) if scenes is None else scenes)
    bar = _Progress(len(todo), cfg.strategies, progress)
    t0 = time.perf_counter()
    try:
        for rows in _scene_results(cfg, user_objects, names, workers, ray_address, todo):
            report.rows.extend(rows)
            bar.update(rows)
            if on_scene is not None:
                on_scene(rows)
    finally:
        bar.close()
    order = {s: j for j, s in enumerate(cfg.strategies)}
    report.rows.sort(key=lambda r: (r.scene, order[r.strategy]))
    report.seconds = time.perf_counter() - t0
    return report


class _Progress:
    """A tqdm bar over scenes, each strategy's successes so far in its postfix."""

    def __init__(self, n_scenes: int, strategies: Sequence[str], enabled: bool) -> None:
        self.enabled = enabled
        self.ok = dict.fromkeys(strategies, 0)
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=n_scenes, unit="scene", desc="eval", smoothing=0.1)

    def update(self, rows: Sequence[EpisodeRow]) -> None:
        for r in rows:
            self.ok[r.strategy] += int(r.success)
        if self.enabled:
            # the postfix first, so that the bar's redraw in update shows this scene's counts
            self.bar.set_postfix({s: f"{v}/{self.bar.n + 1}" for s, v in self.ok.items()}, refresh=False)
            self.bar.update(1)

    def close(self) -> None:
        if self.enabled:
            self.bar.close()


def format_eval(report: EvalReport) -> str:
    """A fixed-width table of the summary and the pair tests."""
    lines = [
        f"environment: {report.config.environment.name}; camera: "
        + ("drawn per episode" if report.config.camera == "drawn" else "nominal"),
        f"{'strategy':>18s} {'success':>9s} {'rate':>6s} {'95% CI':>11s} {'executed':>9s} {'score|exec':>10s}"
        "  approach contacts: target / other objects / table / obstacles",
    ]
    for s, v in report.summary().items():
        lines.append(
            f"{s:>18s} {v.successes:>4d}/{v.episodes:<4d} {v.success_rate:6.3f} "
            f"{v.ci95[0]:5.2f}-{v.ci95[1]:4.2f} {v.executed:>9d} {v.mean_score_executed:10.3f}"
            f"  {v.target_contacts} / {v.other_object_contacts} / {v.table_contacts} / {v.obstacle_contacts}"
        )
    for t in report.pair_tests():
        lines.append(f"McNemar {t.a} vs {t.b}: {t.a_only} vs {t.b_only} discordant, p = {t.p_value:.4f}")
    errors = [r for r in report.rows if r.error]
    if errors:
        lines.append(
            f"{len(errors)} episodes ended in an error (counted as failures), e.g. {errors[0].error}"
        )
    return "\n".join(lines)

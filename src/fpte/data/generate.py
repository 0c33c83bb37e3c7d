"""Grasp data generation: heuristic proposals -> planned full-robot trajectories -> physics ->
labelled records, on every local core or on a Ray cluster.

A job is a list of scene ids. Scene ``i`` is generated from ``scene_seed(job.seed, i)`` alone, so
the records do not depend on the number of workers or on where a scene ran: same seed, same
records. Workers compute scenes; the driver writes each finished scene to shard
``scene_id % workers`` and commits it atomically, so a job killed at any point (SIGKILL
included) and started again with the same command resumes: scenes already committed are
skipped, the rest are computed again, no attempt is lost and none is duplicated.

Size: over 500 lines because the job's config (and the meaning of the fields older job files
lack), the worker's scene (prepare, label) and the driver's scheduling (local pool or Ray) and
commits are one contract: a scene's records depend on all three, and they are read together.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from fpte._defaults import DEFAULT_GENERATOR, DEFAULT_K, DEFAULT_OVERSAMPLE
from fpte._version import VERSION_KEYS, check_version_compatible, version_stamp
from fpte.errors import ConfigError, DataError, FpteError, PerceptionError, PlanningError, SceneError
from fpte.scene.objects.library import LIBRARY_VERSION
from fpte.scene.randomization import RandomizationConfig

SceneResult = tuple[Any, list[Any], dict[str, float]]  # (SceneRecord, [AttemptRecord], timings)
LEARNED_FROM = ("proposals", "decision")  # GenerationConfig.learned_from
DECISION_SOURCE = 2  # `fpte.data.schema.PROPOSAL_SOURCES` index of a decision's candidate


@dataclass(frozen=True)
class GenerationConfig:
    """What to generate. Everything that changes a record is here (and nothing else)."""

    objects: str = "train"  # object set: train | val | test | all | mesh (the meshes of mesh_dir)
    n_scenes: int = 100
    grasps_per_scene: int = 32  # K
    planner: str = "fabrics"
    seed: int = 0
    n_cloud_points: int = 1024  # N
    # per-scene mass, friction, table friction, camera noise (fpte.scene.randomization)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    mesh_dir: str | None = None  # a directory of OBJ/STL/PLY meshes: objects="mesh" draws from it
    scale_range: tuple[float, float] = (1.0, 1.0)  # uniform object rescale per scene
    execution_overrides: tuple[tuple[str, float], ...] = ()  # ExecutionConfig field overrides
    # the leading part of an approach that stays this far (m) from the table, obstacles and the
    # true object is not simulated: physics starts at its last waypoint (0: simulate it all)
    free_space_clearance: float = 0.03
    library_version: int = LIBRARY_VERSION  # the built-in object library (fpte.scene.objects.library)
    part_grasps: bool = True  # the heuristic's part family (fpte.grasp.parts)
    hand_self_check: bool = True  # the heuristic rejects theta_p whose fingers touch
    fabrics_dt: float = 0.03  # planner "fabrics": its integration step (FabricsConfig.dt), s
    # how a mesh of mesh_dir stands on the table (load_mesh_object's rest_pose):
    # 'auto' turns a mesh that does not stand as given onto a stable face; 'as_given': as before
    mesh_rest_pose: str = "auto"
    # the heuristic's table pinch family for small objects (fpte.grasp.pinch; off
    # by default: through the planner its attempts are almost never positive, docs/datagen.md)
    pinch_grasps: bool = False
    # the believed camera pose refined against the table ("table") or the table and the robot
    # ("robot") before anything is proposed (`fpte.scene.camera.refinement`); "none": as drawn
    camera_refine: str = "none"
    # FPTE in the loop: this many of a scene's K proposals come from the learned generator, its
    # oversample x this many samples ranked by the evaluator (the proposals FPTE itself plans
    # to), the rest from the heuristic; 0: the heuristic's only. With an evaluator (learned
    # proposals, or score_attempts) every attempt stores its target's and its result's scores.
    learned_proposals: int = 0
    generator: str = DEFAULT_GENERATOR  # shipped model name or .safetensors file
    evaluator: str = "evaluator"  # shipped model name or .safetensors file
    oversample: int = DEFAULT_OVERSAMPLE
    score_attempts: bool = False  # score every attempt with the evaluator without learned proposals
    # how the learned proposals are chosen (`LEARNED_FROM`): "proposals" keeps the L of the
    # generator's oversample x L samples the evaluator ranks best as targets; "decision" makes
    # FPTE's own decision first (decision_k proposals, the best of oversample x as many, planned
    # from the scene's start, each trajectory's terminal grasp scored) and keeps the targets of
    # its L best-scored collision-free trajectories: the candidates FPTE would execute, whose
    # ranking is what its evaluator must get right
    learned_from: str = "proposals"
    decision_k: int = DEFAULT_K
    # where each scene stands: one of these `fpte.scene.environment.Environment` names drawn
    # per scene from its seed (tables of any height, shelves; the robot starts at the posture
    # chosen for it, the camera is the environment's); empty: the plain 0.60 m table
    environments: tuple[str, ...] = ()
    # sha256 of the generator's and the evaluator's files, fixed when the job is created, so a
    # resumed job cannot silently continue with other weights (empty: no models used)
    models_sha256: tuple[tuple[str, str], ...] = ()

    @property
    def uses_models(self) -> bool:
        return self.learned_proposals > 0 or self.score_attempts

    def validate(self) -> None:
        from fpte.scene.objects import SPLITS
        from fpte.scene.objects.library import LIBRARY_VERSIONS

        if self.library_version not in LIBRARY_VERSIONS:
            raise ConfigError(
                f"unknown object library version {self.library_version!r}; known: {LIBRARY_VERSIONS}"
            )
        from fpte.scene.camera import CAMERA_REFINES

        if self.camera_refine not in CAMERA_REFINES:
            raise ConfigError(
                f"GenerationConfig.camera_refine {self.camera_refine!r} is not one of {CAMERA_REFINES}"
            )

        if self.objects == "mesh":
            if not self.mesh_dir:
                raise ConfigError("objects='mesh' needs mesh_dir (fpte datagen --mesh-dir DIR)")
        elif self.objects not in SPLITS:
            raise ConfigError(
                f"unknown object set {self.objects!r}; choose one of {', '.join(SPLITS)} or 'mesh'"
            )
        from fpte.scene.objects.rest_pose import REST_POSES

        if self.mesh_rest_pose not in REST_POSES:
            raise ConfigError(f"mesh_rest_pose {self.mesh_rest_pose!r} is not one of {REST_POSES}")
        if self.n_scenes < 1 or self.grasps_per_scene < 1:
            raise ConfigError("n_scenes and grasps_per_scene must be >= 1")
        if not 0 <= self.learned_proposals < self.grasps_per_scene:
            raise ConfigError(
                f"learned_proposals must lie in [0, grasps_per_scene - 1 = {self.grasps_per_scene - 1}] "
                "(the heuristic proposes the rest), "
                f"got {self.learned_proposals}"
            )
        if self.oversample < 1:
            raise ConfigError(f"oversample must be >= 1, got {self.oversample}")
        if self.learned_from not in LEARNED_FROM:
            raise ConfigError(f"learned_from must be one of {LEARNED_FROM}, got {self.learned_from!r}")
        if self.learned_from == "decision" and self.learned_proposals == 0:
            raise ConfigError(
                "learned_from='decision' needs learned_proposals > 0 (the decision's candidates kept)"
            )
        if self.learned_from == "decision" and not self.learned_proposals <= self.decision_k:
            raise ConfigError(
                f"decision_k ({self.decision_k}) must be at least learned_proposals "
                f"({self.learned_proposals}): the learned ones are the decision's best"
            )
        if not (np.isfinite(self.free_space_clearance) and self.free_space_clearance >= 0):
            raise ConfigError(f"free_space_clearance must be >= 0 m, got {self.free_space_clearance}")
        if not (np.isfinite(self.fabrics_dt) and self.fabrics_dt > 0):
            raise ConfigError(f"fabrics_dt must be > 0 s, got {self.fabrics_dt}")
        from fpte.scene.environment import Environment

        for name in self.environments:
            if Environment.parse(name).clutter > 1:
                raise ConfigError(
                    f"environment {name!r}: data generation places one object per scene; use tables "
                    "and shelves (table:H, shelf:NAME)"
                )
        lo, hi = self.scale_range
        if not (0 < lo <= hi):
            raise ConfigError(f"scale_range must satisfy 0 < lo <= hi, got {self.scale_range}")


@dataclass(frozen=True)
class JobReport:
    out: str
    scenes_done: int
    scenes_skipped: int  # already in the dataset when the job started
    attempts: int
    positives: int
    wall_s: float
    timings: dict[str, float] = field(default_factory=dict)
    scenes_failed: tuple[int, ...] = ()  # no object draw could be planned (left out; retried on resume)

    @property
    def attempts_per_s(self) -> float:
        return self.attempts / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def positive_rate(self) -> float:
        return self.positives / self.attempts if self.attempts else 0.0


def config_from_json(d: dict[str, Any], n_scenes: int = 1) -> GenerationConfig:
    """The :class:`GenerationConfig` of a ``generation.json`` dict (lists back to tuples; a file
    that another version of fpte wrote is refused: replay it with that version). `ConfigError`,
    one line, for a document that is not such a job (``"randomization": null``, a missing
    field, a wrong type)."""
    if not isinstance(d, dict):
        raise ConfigError(f"a job file must hold a JSON object, not {type(d).__name__}")
    check_version_compatible(d.get("fpte_version"), "the job file")
    d = {k: v for k, v in d.items() if k not in VERSION_KEYS}
    for key, kind in (("randomization", dict), ("scale_range", list), ("execution_overrides", list)):
        if not isinstance(d.get(key), kind):
            raise ConfigError(
                f"job file: {key!r} must be a JSON {'object' if kind is dict else 'list'}, got "
                f"{json.dumps(d.get(key))[:60]}; rewrite the job file or start a new --out"
            )
    try:
        d["scale_range"] = tuple(d["scale_range"])
        d["execution_overrides"] = tuple(tuple(x) for x in d["execution_overrides"])
        d["models_sha256"] = tuple(tuple(x) for x in d.get("models_sha256", ()))
        d["environments"] = tuple(d.get("environments", ()))
        r: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in d["randomization"].items()}
        d["randomization"] = RandomizationConfig(**r)
        return GenerationConfig(n_scenes=n_scenes, **d)
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        text = " ".join(str(exc).split())[:200]
        raise ConfigError(f"job file: not a generation job ({type(exc).__name__}: {text})") from exc


_ENV_STREAM = 0x656E76  # the scene environment's generator: (this, scene seed), apart from the rest


def scene_environment(cfg: GenerationConfig, scene_id: int) -> Any:
    """The `Environment` scene ``scene_id`` of the job stands in (None: the plain table), drawn
    from its own generator so the rest of the scene's draws do not depend on it."""
    from fpte.scene.environment import Environment

    if not cfg.environments:
        return None
    rng = np.random.default_rng((_ENV_STREAM, scene_seed(cfg.seed, scene_id)))
    return Environment.parse(cfg.environments[int(rng.integers(len(cfg.environments)))])


def scene_seed(job_seed: int, scene_id: int) -> int:
    """A 63-bit seed from (job seed, scene id), stable across machines and Python versions."""
    h = hashlib.blake2b(f"fpte-scene:{job_seed}:{scene_id}".encode(), digest_size=8).digest()
    return int.from_bytes(h, "little") >> 1


# ------------------------------------------------------------------------------------ worker side
@dataclass(frozen=True, eq=False)
class PreparedScene:
    """A scene up to its plans (`SceneGenerator.prepare`): what `SceneGenerator.label` executes."""

    scene_id: int
    seed: int
    name: str
    scale: float
    rand: Any  # SceneRandomization
    spec: Any  # ObjectSpec, scaled and randomized
    scene_config: Any  # SceneConfig
    scene: Any  # Scene
    data: Any  # MjData at the settled state
    obs: Any  # Observation
    T_wo: np.ndarray
    T_ow: np.ndarray
    cloud_obj: np.ndarray
    proposals: Any  # HeuristicProposals (the heuristic's part of `grasps`)
    grasps: Any  # Grasps: the K attempted targets, object frame (heuristic first, then learned)
    source: np.ndarray  # [K] uint8: PROPOSAL_SOURCES index of each target
    bps: np.ndarray  # [P] the BPS of cloud_obj
    plan: Any  # PlanResult
    start: np.ndarray | None
    timings: dict[str, float]


class SceneGenerator:
    """Builds what a worker reuses across scenes (robot, planner, BPS) and runs scenes."""

    def __init__(self, cfg: GenerationConfig) -> None:
        import torch

        from fpte.bps import BasisPointSet, BpsConfig
        from fpte.planning import make_planner
        from fpte.robot import RobotModel
        from fpte.robot.numba_kinematics import set_kernel_threads
        from fpte.scene.objects import get_object, list_objects, open_mesh_directory

        torch.set_num_threads(1)
        set_kernel_threads(1)
        cfg.validate()
        self.cfg = cfg
        self.robot = RobotModel.lbr4_allegro()
        self.bps = BasisPointSet.from_config(BpsConfig())
        if cfg.objects == "mesh":
            assert cfg.mesh_dir is not None
            meshes = open_mesh_directory(
                cfg.mesh_dir, rest_pose=cfg.mesh_rest_pose
            )  # lazy: a mesh is loaded when drawn
            self.object_names = sorted(meshes)
            self._get_object: Callable[[str], Any] = meshes.__getitem__
        else:
            self.object_names = list_objects(cfg.objects, cfg.library_version)
            self._get_object = get_object
        self._planner_name = cfg.planner
        self._planners: dict[tuple[float, ...], object] = {}
        self._make_planner = make_planner
        self.generator, self.evaluator = load_job_models(cfg)
        lo, hi = self.robot.joint_limits
        self._hand_limits = (lo[self.robot.n_arm :], hi[self.robot.n_arm :])

    def _heuristic(self, propose: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        """The heuristic's proposals; None where it finds none and learned ones will fill the
        scene (without learned proposals its `PlanningError` redraws the object)."""
        try:
            return propose(*args, **kwargs)
        except PlanningError:
            if self.cfg.learned_proposals == 0:
                raise
            return None

    def _heuristic_grasps(self, proposals: Any) -> Any:
        from fpte.grasp import Grasps

        if proposals is not None:
            return proposals.grasps
        H = self.robot.n_hand
        return Grasps.create(np.zeros((0, 4, 4)), np.zeros((0, H)), np.zeros((0, H)))

    def _with_learned(
        self, heuristic: Any, bps: np.ndarray, rng: np.random.Generator
    ) -> tuple[Any, np.ndarray]:
        """(the K targets, [K] their `PROPOSAL_SOURCES` index): the heuristic's grasps, then
        ``learned_proposals`` of the generator's ``oversample`` x as many samples, the best
        the evaluator ranks them (as FPTE proposes). The rng is drawn only with learned ones."""
        from fpte.grasp import Grasps

        L = self.cfg.learned_proposals
        source = np.zeros(len(heuristic), dtype=np.uint8)
        if L == 0:
            return heuristic, source
        assert self.generator is not None and self.evaluator is not None
        seed = int(rng.integers(2**31))
        sampled = self.generator.propose(
            bps, L * self.cfg.oversample, seed=seed, hand_limits=self._hand_limits
        )
        order = np.argsort(-self.evaluator.score(bps, sampled), kind="stable")[:L]
        grasps = Grasps.concat([heuristic, sampled[order]]) if len(heuristic) else sampled[order]
        return grasps, np.concatenate([source, np.ones(len(order), dtype=np.uint8)])

    def _with_decision(
        self,
        heuristic: Any,
        bps: np.ndarray,
        rng: np.random.Generator,
        planner: Any,
        q_start: np.ndarray,
        world: Any,
        T_world_object: np.ndarray,
    ) -> tuple[Any, np.ndarray]:
        """(the K targets, [K] their `PROPOSAL_SOURCES` index): the heuristic's grasps, then the
        targets of the ``learned_proposals`` best-scored collision-free trajectories of FPTE's
        decision (``decision_k`` proposals, the evaluator's best of ``oversample`` x as many,
        planned at once; each trajectory scored at its terminal grasp, as `FpteStrategy`
        ranks them), best first. Fewer where fewer trajectories are free."""
        from fpte.grasp import Grasps
        from fpte.grasp.frames import compose, invert_transform
        from fpte.planning import PlanTargets

        L, Kd = self.cfg.learned_proposals, self.cfg.decision_k
        assert self.generator is not None and self.evaluator is not None
        seed = int(rng.integers(2**31))
        sampled = self.generator.propose(
            bps, Kd * self.cfg.oversample, seed=seed, hand_limits=self._hand_limits
        )
        proposals = sampled[np.argsort(-self.evaluator.score(bps, sampled), kind="stable")[:Kd]]
        targets = PlanTargets.create(
            proposals.to_world(T_world_object), proposals.thetas_pre, self.robot.n_hand
        )
        plan = planner.plan(q_start, targets, world)
        Ts_oh = compose(invert_transform(T_world_object), plan.Ts_world_palm_terminal)
        terminal = Grasps.create(Ts_oh, plan.q_terminal[:, self.robot.n_arm :], proposals.thetas_grasp)
        scores = np.where(plan.collision_free, self.evaluator.score(bps, terminal), -np.inf)
        order = np.argsort(-scores, kind="stable")[: min(L, int(np.count_nonzero(plan.collision_free)))]
        source = np.zeros(len(heuristic), dtype=np.uint8)
        if len(order) == 0:
            return heuristic, source
        kept = proposals[order]
        grasps = Grasps.concat([heuristic, kept]) if len(heuristic) else kept
        return grasps, np.concatenate([source, np.full(len(order), DECISION_SOURCE, dtype=np.uint8)])

    def _scores(
        self, bps: np.ndarray, targets: Any, Ts_object_hand_result: np.ndarray, thetas_hand_result: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """([K] evaluator's probability of each target, [K] of each result grasp); -1 without
        an evaluator."""
        from fpte.grasp import Grasps

        K = len(targets)
        if self.evaluator is None:
            return np.full(K, -1.0), np.full(K, -1.0)
        result = Grasps.create(Ts_object_hand_result, thetas_hand_result, targets.thetas_grasp)
        return self.evaluator.score(bps, targets), self.evaluator.score(bps, result)

    def execution_config(self) -> Any:
        from fpte.sim.execution import ExecutionConfig

        base = ExecutionConfig(nthread=1)
        return replace(base, **dict(self.cfg.execution_overrides))  # type: ignore[arg-type]

    def planner_for(self, T_world_base: np.ndarray) -> object:
        key = tuple(np.round(T_world_base[:3, 3], 6))
        if key not in self._planners:
            kwargs: dict[str, Any] = {}
            if self._planner_name == "fabrics":
                from fpte.planning import FabricsConfig

                kwargs["config"] = FabricsConfig(dt=self.cfg.fabrics_dt)
            planner = self._make_planner(self._planner_name, self.robot, T_world_base, **kwargs)
            self._planners[key] = planner
        return self._planners[key]

    def run(self, scene_id: int) -> SceneResult:
        """Scene ``scene_id``'s records: :meth:`prepare`, then :meth:`label`."""
        return self.label(self.prepare(scene_id))

    def prepare(self, scene_id: int) -> PreparedScene:
        """Scene, observation, distinct proposals and plans of scene ``scene_id``: everything
        before physics (also used to re-execute fixed attempts, `fpte.sim.sensitivity`)."""
        from fpte.grasp.frames import invert_transform
        from fpte.grasp.heuristic import HeuristicConfig, propose_grasps_detailed
        from fpte.planning import PlanTargets
        from fpte.planning.collision import CollisionChecker
        from fpte.planning.world_model import WorldModel
        from fpte.scene.camera import DepthCamera, refinement
        from fpte.scene.pointcloud import object_frame_from_cloud
        from fpte.scene.randomization import draw_randomization, randomize_object, randomize_table
        from fpte.scene.scene import build_scene
        from fpte.scene.scene_config import ObjectPlacement, SceneConfig, TableConfig

        cfg = self.cfg
        t = {"t0": time.perf_counter()}
        seed = scene_seed(cfg.seed, scene_id)
        rng = np.random.default_rng(seed)
        env = scene_environment(cfg, scene_id)
        # an object the heuristic finds no grasp on (rare since bowls have rim grasps), or one
        # not at rest where placed, is replaced by another draw from the same rng, so the choice
        # stays a function of the seed
        last_error: Exception | None = None
        for _ in range(8):
            name = self.object_names[int(rng.integers(len(self.object_names)))]
            scale = float(rng.uniform(*cfg.scale_range))
            rand = draw_randomization(cfg.randomization, rng)
            spec = self._get_object(name)
            spec = randomize_object(spec.scaled(scale) if scale != 1.0 else spec, rand)
            if env is None:
                scfg = SceneConfig(
                    table=randomize_table(TableConfig(), rand),
                    objects=(ObjectPlacement(name),),
                    seed=int(rng.integers(2**31)),
                )
            else:  # the environment's table height, shelf, placement area and camera
                scfg = env.scene_config([name], name, int(rng.integers(2**31)))
                scfg = replace(scfg, table=randomize_table(scfg.table, rand))
            K = cfg.grasps_per_scene
            try:
                scene = build_scene(scfg, robot=self.robot, user_objects={name: spec})
                d = scene.new_data()
                # a placement the camera sees too little of is redrawn as well
                obs = DepthCamera(scene).observe(
                    d,
                    n_points=cfg.n_cloud_points,
                    rng=rng,
                    noise=rand.camera,
                    **refinement(cfg.camera_refine),  # type: ignore[arg-type]
                )
                # the frame the pipeline puts the cloud in (view-canonical for the configured
                # camera: exactly the world-aligned frame for the plain table's)
                T_wo = object_frame_from_cloud(obs.points_world, scfg.camera.pos)
                T_ow = invert_transform(T_wo)
                cloud_obj = obs.points_world @ T_ow[:3, :3].T + T_ow[:3, 3]
                t["perceive"] = time.perf_counter()
                cam = [float(v) for v in obs.T_world_camera[:3, 3]]  # the rim family needs it
                proposals = self._heuristic(
                    propose_grasps_detailed,
                    obs.points_world,
                    T_wo,
                    self.robot,
                    HeuristicConfig(
                        n_grasps=K - cfg.learned_proposals,
                        seed=int(rng.integers(2**31)),
                        view_point=(cam[0], cam[1], cam[2]),
                        part_grasps=cfg.part_grasps,
                        pinch_grasps=cfg.pinch_grasps,
                        hand_self_check=cfg.hand_self_check,
                    ),
                    table_z=scene.table_top_z,
                )
                grasps = self._heuristic_grasps(proposals)  # distinct only: possibly fewer than K
                bps = self.bps.encode(cloud_obj)
                world = WorldModel.from_scene(scene, include_objects=False)
                world = world.with_object_cloud(obs.points_world)
                planner = self.planner_for(scene.T_world_base)
                if cfg.learned_from == "decision":
                    grasps, source = self._with_decision(grasps, bps, rng, planner, scene.start, world, T_wo)
                else:
                    grasps, source = self._with_learned(grasps, bps, rng)
                t["propose"] = time.perf_counter()
                # a placement that leaves the robot's start state touching the observed object
                # (within the planner's margin) cannot be planned from: redrawn like the above
                targets = PlanTargets.create(grasps.to_world(T_wo), grasps.thetas_pre, self.robot.n_hand)
                # from the posture chosen for the table and obstacles (q_home on the plain table)
                plan = planner.plan(scene.start, targets, world)  # type: ignore[attr-defined]
                break
            except (PlanningError, PerceptionError, SceneError) as exc:
                last_error = exc
                continue
        else:
            raise PlanningError(
                f"scene {scene_id}: no observable object with plannable grasp proposals on 8 object "
                f"draws ({last_error})"
            )
        t["plan"] = time.perf_counter()
        start = None
        if plan.teleported:  # the robot is placed at each goal: physics starts there
            start = plan.execution_start()
        elif cfg.free_space_clearance > 0:  # against the true scene, not the partial cloud
            truth = CollisionChecker(
                self.robot,
                WorldModel.from_scene(scene, include_objects=True),
                self_collision=False,
                T_world_base=scene.T_world_base,
            )
            # the compiled test certifies a segment in up to 16 pieces where the whole-segment
            # bound is too loose (a longer prefix, the same guarantee)
            start = truth.clear_prefix(
                plan.trajectories, cfg.free_space_clearance, compiled=True, max_split=16
            )
        return PreparedScene(
            scene_id,
            seed,
            name,
            scale,
            rand,
            spec,
            scfg,
            scene,
            d,
            obs,
            T_wo,
            T_ow,
            cloud_obj,
            proposals,
            grasps,
            source,
            bps,
            plan,
            start,
            t,
        )

    def label(self, p: PreparedScene, exe_cfg: Any = None) -> SceneResult:
        """Execute the prepared attempts in physics and build the records."""
        from fpte.data.schema import AttemptRecord, SceneRecord
        from fpte.grasp.frames import compose, matrix_to_quat_wxyz
        from fpte.sim.execution import GraspExecutor

        cfg = self.cfg
        scene_id, seed, name, scale, rand, spec, scfg = (
            p.scene_id,
            p.seed,
            p.name,
            p.scale,
            p.rand,
            p.spec,
            p.scene_config,
        )
        scene, d, obs, T_wo, T_ow, cloud_obj = p.scene, p.data, p.obs, p.T_wo, p.T_ow, p.cloud_obj
        plan, start, t = p.plan, p.start, p.timings
        grasps = p.grasps
        if exe_cfg is None:
            exe_cfg = self.execution_config()
        res = GraspExecutor(scene, exe_cfg).execute(
            plan.trajectories, plan.dt, grasps.thetas_grasp, start_index=start
        )
        t["execute"] = time.perf_counter()
        Ts_oh_result = compose(T_ow, plan.Ts_world_palm_terminal)
        A = self.robot.n_arm
        target_score, result_score = self._scores(p.bps, grasps, Ts_oh_result, plan.q_terminal[:, A:])
        body = scene.object_body_ids[0]
        pose = np.concatenate([d.xpos[body], matrix_to_quat_wxyz(d.xmat[body].reshape(3, 3))])
        scene_rec = SceneRecord(
            scene_id=scene_id,
            seed=seed,
            object_name=name,
            object_scale=scale,
            T_world_object=T_wo,
            object_pose_world=pose,
            T_world_camera=obs.T_world_camera,
            cloud=cloud_obj,
            bps=p.bps,
            object_mass=float(scene.model.body_mass[body]),
            object_friction=float(spec.friction[0]),
            table_friction=float(scfg.table.friction),
            depth_noise_std=float(rand.camera.depth_noise_std),
            point_dropout=float(rand.camera.dropout),
            camera_noise=rand.camera.to_vector(),
            placement_redraws=int(scene.placement_redraws),
            # the heuristic's distinct grasps and the learned ones: the scene's attempts
            n_distinct_proposals=len(grasps),
        )
        fingers = res.finger_contacts.astype(np.uint8) @ (1 << np.arange(4, dtype=np.uint8))
        attempts = [
            AttemptRecord(
                scene_id=scene_id,
                attempt_index=k,
                seed=seed,
                target_T_object_hand=grasps.Ts_object_hand[k],
                target_theta_pre=grasps.thetas_pre[k],
                target_theta_grasp=grasps.thetas_grasp[k],
                result_T_object_hand=Ts_oh_result[k],
                result_theta_pre=plan.q_terminal[k, A:],
                planner=cfg.planner,
                position_error=float(plan.position_error[k]),
                rotation_error_deg=plan.rotation_error_deg[k],
                reached=bool(plan.reached[k]),
                collision_free=bool(plan.collision_free[k]),
                unintended_contact=bool(res.unintended_contact[k]),
                hand_table_contact=bool(res.hand_table_contact[k]),
                robot_obstacle_contact=bool(res.robot_obstacle_contact[k]),
                max_penetration=float(res.max_penetration[k]),
                object_rise=float(np.nan_to_num(res.object_rise[k], nan=0.0)),
                diverged=bool(res.diverged[k]),
                finger_contacts=int(fingers[k]),
                palm_only_contact=bool(res.palm_only_contact[k]),
                object_table_contact_end=bool(res.object_table_contact_end[k]),
                end_penetration=float(res.end_penetration[k]),
                slip=float(res.slip[k]),
                held_before_disturbance=bool(res.held_before_disturbance[k]),
                label=bool(res.success[k]),
                proposal_source=int(p.source[k]),
                target_score=float(target_score[k]),
                result_score=float(result_score[k]),
            )
            for k in range(len(grasps))
        ]
        timings = {
            "perceive_s": t["perceive"] - t["t0"],
            "propose_s": t["propose"] - t["perceive"],
            "plan_s": t["plan"] - t["propose"],
            "execute_s": t["execute"] - t["plan"],
            "sim_steps": float(np.sum(res.sim_steps)),
            "physics_s": res.physics_s,  # inside execute_s
        }
        return scene_rec, attempts, timings


def _model_file(spec: str) -> Path:
    from fpte.models.pretrained import available_pretrained, pretrained_path

    p = Path(spec)
    if p.suffix == ".safetensors" or p.is_file():
        if not p.is_file():
            raise ConfigError(f"model file {spec!r} does not exist; check the path")
        return p
    if spec not in available_pretrained():
        raise ConfigError(
            f"unknown model {spec!r}: not a file and not a shipped model "
            f"({', '.join(available_pretrained())})"
        )
    return pretrained_path(spec)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def with_model_hashes(cfg: GenerationConfig) -> GenerationConfig:
    """``cfg`` with the sha256 of its generator's and evaluator's files recorded (a job that
    uses no models: unchanged). Called when a job is created; a resumed job keeps its own."""
    if not cfg.uses_models:
        return replace(cfg, models_sha256=())
    specs = (("evaluator", cfg.evaluator),) + (("generator", cfg.generator),) * (cfg.learned_proposals > 0)
    return replace(cfg, models_sha256=tuple((role, _sha256(_model_file(s))) for role, s in specs))


def _recorded_model_hashes(out: Path) -> tuple[tuple[str, str], ...]:
    try:
        d = json.loads((out / JOB_FILE).read_text())
        return tuple((str(r), str(h)) for r, h in d.get("models_sha256", ()))
    except (OSError, ValueError, TypeError, AttributeError):
        return ()  # no job yet, or a job file that _check_same_job reports


def load_job_models(cfg: GenerationConfig) -> tuple[Any, Any]:
    """(generator or None, evaluator or None) of a job, each checked against the job's recorded
    sha256 (`ConfigError` when a file changed since the job was created)."""
    if not cfg.uses_models:
        return None, None
    from fpte.models.weights import load_model

    recorded = dict(cfg.models_sha256)
    loaded: dict[str, Any] = {}
    roles = ("evaluator", "generator") if cfg.learned_proposals > 0 else ("evaluator",)
    for role in roles:
        spec = cfg.evaluator if role == "evaluator" else cfg.generator
        path = _model_file(spec)
        if role in recorded and _sha256(path) != recorded[role]:
            raise ConfigError(
                f"the job's {role} {spec!r} ({path}) is not the file the job was created with "
                f"(sha256 {recorded[role][:12]}...); restore that file or start a new --out"
            )
        model = load_model(path, kind=role)  # type: ignore[arg-type]
        loaded[role] = model
    return loaded.get("generator"), loaded["evaluator"]


_WORKER: SceneGenerator | None = None


def _init_worker(cfg: GenerationConfig) -> None:
    global _WORKER
    _WORKER = SceneGenerator(cfg)


def _run_in_worker(scene_id: int) -> SceneResult | str:
    assert _WORKER is not None
    return run_or_skip(_WORKER, scene_id)


def run_or_skip(gen: SceneGenerator, scene_id: int) -> SceneResult | str:
    """Scene ``scene_id``'s records, or the reason why none of its object draws could be
    planned (the job goes on; the scene is tried again when the job is resumed)."""
    try:
        return gen.run(scene_id)
    except PlanningError as exc:
        return f"scene {scene_id}: {exc}"


# ------------------------------------------------------------------------------------ driver side
def dataset_meta(cfg: GenerationConfig) -> object:
    from fpte.bps import BpsConfig
    from fpte.data.schema import DatasetMeta
    from fpte.robot import RobotModel

    robot = RobotModel.lbr4_allegro()
    return DatasetMeta(
        robot_name=robot.name,
        bps=BpsConfig(),
        n_cloud_points=cfg.n_cloud_points,
        n_hand_joints=robot.n_hand,
        n_joints=robot.n_joints,
    )


def completed_scene_ids(out: Path) -> set[int]:
    from fpte.data.shards import ShardReader, list_shards

    done: set[int] = set()
    for p in list_shards(out):
        done |= set(int(i) for i in ShardReader(p).scene_ids())
    return done


def _check_writable(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".fpte-write-probe"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise DataError(f"output directory {out} is not writable ({exc}); choose another --out") from exc


JOB_FILE = "generation.json"  # the job's config, kept beside the shards


def _job_identity(cfg: GenerationConfig) -> dict[str, Any]:
    """What must match for a resumed job to append the same records (n_scenes may grow)."""
    import dataclasses
    import json

    d = dataclasses.asdict(cfg)
    d.pop("n_scenes")
    return dict(json.loads(json.dumps(d)))  # tuples -> lists, as read back from the file


def _check_same_job(out: Path, cfg: GenerationConfig) -> None:
    """Record the job's config in ``out``; refuse to resume a job with a different one."""
    import json

    path = out / JOB_FILE
    ident = _job_identity(cfg)
    if path.exists():
        try:
            old = dict(json.loads(path.read_text()))
        except (OSError, ValueError) as exc:
            raise DataError(f"{path} is unreadable ({exc}); it records how {out} was generated") from exc
        check_version_compatible(old.pop("fpte_version", None), f"the job in {out}")
        old.pop("fpte_commit", None)  # informative only: any commit of the same version resumes
        defaults = _job_identity(GenerationConfig())
        old = {**{k: defaults[k] for k in ident if k not in old and k in defaults}, **old}
        if old != ident:
            diff = sorted(k for k in set(old) | set(ident) if old.get(k) != ident.get(k))
            raise ConfigError(
                f"{out} holds a job generated with other settings ({', '.join(diff)}: "
                f"{', '.join(f'{k}={old.get(k)!r}' for k in diff)}); resume it with the same "
                "settings or choose another --out"
            )
        return
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({**ident, **version_stamp()}, indent=1, sort_keys=True))
    tmp.replace(path)


def run_job(
    cfg: GenerationConfig,
    out: str | os.PathLike[str],
    workers: int = 1,
    ray_address: str | None = None,
    progress: bool = True,
    on_scene: Callable[[int, int, int], None] | None = None,
) -> JobReport:
    """Generate ``cfg.n_scenes`` scenes into ``out`` (resuming what is already there)."""
    from fpte.data.shards import ShardWriter, list_shards, verify_before_resume

    cfg.validate()
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    out_p = Path(out)
    if cfg.uses_models and not cfg.models_sha256:  # a resumed job keeps the hashes it was made with
        recorded = _recorded_model_hashes(out_p)
        cfg = replace(cfg, models_sha256=recorded) if recorded else with_model_hashes(cfg)
    verify_before_resume(out_p)  # a damaged shard is refused before anything is written
    _check_writable(out_p)
    _check_same_job(out_p, cfg)
    meta = dataset_meta(cfg)
    n_shards = max(workers, len(list_shards(out_p)))
    done = completed_scene_ids(out_p) if out_p.exists() else set()
    todo = [i for i in range(cfg.n_scenes) if i not in done]
    writers: dict[int, ShardWriter] = {}
    t0 = time.perf_counter()
    attempts = positives = 0
    failed: list[int] = []
    timings: dict[str, float] = {}
    bar = _progress(len(todo), cfg.grasps_per_scene, enabled=progress)
    try:
        for scene_id, result in _results(cfg, todo, workers, ray_address):
            if isinstance(result, str):  # no object draw of this scene could be planned
                failed.append(scene_id)
                warnings.warn(f"datagen: {result[:300]}; the scene is left out", stacklevel=2)
                continue
            scene_rec, att, tm = result
            shard = scene_id % n_shards
            if shard not in writers:
                writers[shard] = ShardWriter(out_p, shard, meta)  # type: ignore[arg-type]
            writers[shard].append_scene(scene_rec, att)  # type: ignore[arg-type]
            pos = sum(bool(a.label) for a in att)  # type: ignore[attr-defined]
            attempts += len(att)
            positives += pos
            for k, v in tm.items():
                timings[k] = timings.get(k, 0.0) + v
            bar.update(len(att), pos)
            if on_scene is not None:
                on_scene(scene_id, len(att), pos)
    finally:
        for w in writers.values():
            w.close()
        bar.close()
    return JobReport(
        out=str(out_p),
        scenes_done=len(todo) - len(failed),
        scenes_skipped=len(done),
        scenes_failed=tuple(failed),
        attempts=attempts,
        positives=positives,
        wall_s=time.perf_counter() - t0,
        timings=timings,
    )


def _results(
    cfg: GenerationConfig, todo: Sequence[int], workers: int, ray_address: str | None
) -> Iterator[tuple[int, SceneResult | str]]:
    if ray_address is not None:
        from fpte.data.ray_backend import ray_results

        yield from ray_results(cfg, todo, workers, ray_address)
        return
    if workers == 1:
        gen = SceneGenerator(cfg)
        for i in todo:
            yield i, _safe_run(gen, i)
        return
    import multiprocessing as mp

    ctx = mp.get_context("forkserver")
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker, initargs=(cfg,)) as pool:
        pending: dict[Future[SceneResult | str], int] = {}
        it = iter(todo)
        for i in it:  # keep at most 2 scenes per worker in flight
            pending[pool.submit(_run_in_worker, i)] = i
            if len(pending) >= 2 * workers:
                break
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in finished:
                i = pending.pop(f)
                yield i, f.result()
                nxt = next(it, None)
                if nxt is not None:
                    pending[pool.submit(_run_in_worker, nxt)] = nxt


def _safe_run(gen: SceneGenerator, i: int) -> SceneResult | str:
    try:
        return run_or_skip(gen, i)
    except PerceptionError as exc:
        raise FpteError(f"scene {i}: {exc}") from exc


class _progress:
    """A tqdm bar over attempts with the positives and the rate in its postfix."""

    def __init__(self, n_scenes: int, k: int, enabled: bool) -> None:
        self.enabled = enabled
        self.pos = 0
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=n_scenes * k, unit="att", desc="datagen", smoothing=0.05)

    def update(self, n: int, pos: int) -> None:
        self.pos += pos
        if self.enabled:
            done = max(self.bar.n + n, 1)  # the postfix first: update's redraw shows it
            self.bar.set_postfix(positives=self.pos, rate=f"{100 * self.pos / done:.1f}%", refresh=False)
            self.bar.update(n)

    def close(self) -> None:
        if self.enabled:
            self.bar.close()

"""Saved decisions: one NPZ file with what a grasp decision saw, proposed, planned and chose.

The format (``fpte-decision``, version 2; version 1 is read too) is described in
``docs/viewer.md``. Write it with
:func:`save_decision_file` from `Decision` objects, the `Observation` they were made on and a
scene-description dict (:func:`scene_description` builds one from a `Scene`); read it with
:func:`load_decision_file`. Everything is in the world frame; quaternions are never stored
(poses are 4x4 matrices).
"""

from __future__ import annotations

import json
import re
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fpte.errors import DecisionFileError, FpteError
from fpte.grasp.frames import compose
from fpte.pipeline.decision import Decision
from fpte.pipeline.observation import Observation

FORMAT = "fpte-decision"
VERSION = 2
READS = (1, 2)  # version 1 has no ``checked``: every planned trajectory was checked
_NAME = re.compile(r"^[A-Za-z0-9_.+-]{1,64}$")
_PER_CANDIDATE = (
    "target_T_world_palm",  # [K, 4, 4]
    "target_theta_pre",  # [K, H]
    "target_theta_grasp",  # [K, H]
    "terminal_T_world_palm",  # [K, 4, 4], NaN where unknown
    "terminal_theta_hand",  # [K, H], NaN where unknown
    "scores",  # [K], NaN where not evaluated
    "planned",  # [K] bool
    "reached",  # [K] bool
    "collision_free",  # [K] bool, where checked
    "checked",  # [K] bool: the final collision check ran (version 2)
)


@dataclass(frozen=True)
class BoxDescription:
    """A box in the world: centre, half extents, yaw about z."""

    name: str
    center: tuple[float, float, float]
    half_size: tuple[float, float, float]
    yaw: float = 0.0


@dataclass(frozen=True)
class SceneDescription:
    """What the viewer needs to draw a scene (world frame)."""

    table: BoxDescription  # the table top
    obstacles: tuple[BoxDescription, ...]
    object_name: str | None
    object_vertices: np.ndarray | None  # [V, 3] world frame, None: unknown object
    object_faces: np.ndarray | None  # [F, 3]


@dataclass(frozen=True)
class StrategyRecord:
    """One strategy's decision, as saved. Per-candidate arrays have K rows."""

    name: str
    index: int | None
    trajectory: np.ndarray | None  # [T, J]
    dt: float
    score: float
    reason: str
    abstained: bool
    success: bool | None  # the executed outcome; None: not executed (or not known)
    scored_on: str  # "terminal" (the evaluator saw the terminal grasps) or "target"
    plan_calls: int
    timings: dict[str, float]
    target_T_world_palm: np.ndarray
    target_theta_pre: np.ndarray
    target_theta_grasp: np.ndarray
    terminal_T_world_palm: np.ndarray
    terminal_theta_hand: np.ndarray
    scores: np.ndarray
    planned: np.ndarray
    reached: np.ndarray
    collision_free: np.ndarray
    checked: np.ndarray  # [K] bool: planned, and its collision-free flag known

    @property
    def k(self) -> int:
        return len(self.scores)

    @property
    def has_terminal(self) -> np.ndarray:
        """[K] bool: the terminal palm pose of candidate k is known."""
        return np.isfinite(self.terminal_T_world_palm).all(axis=(1, 2))


@dataclass(frozen=True)
class DecisionFile:
    version: int
    fpte_version: str
    robot_name: str
    scene: SceneDescription
    cloud_world: np.ndarray  # [N, 3]
    T_world_object: np.ndarray  # [4, 4]
    T_world_base: np.ndarray  # [4, 4]
    q_start: np.ndarray  # [J]
    strategies: dict[str, StrategyRecord]
    meta: dict[str, Any] = field(default_factory=dict)


# ---------------------------------------------------------------------------------- scenes


def scene_description(scene: Any, data: Any = None, object_index: int = 0) -> dict[str, Any]:
    """The scene-description dict of a built `fpte.scene.Scene` (object mesh from its compiled
    geoms at the state in ``data``; the settled initial state when None)."""
    from fpte.scene.geom_mesh import geoms_world_mesh

    d = data if data is not None else scene.new_data()
    t = scene.config.table
    desc: dict[str, Any] = {
        "table": {
            "center": [t.center_xy[0], t.center_xy[1], t.height - t.thickness / 2],
            "half_size": [t.size_xy[0] / 2, t.size_xy[1] / 2, t.thickness / 2],
        },
        "obstacles": [
            {"name": o.name, "center": list(o.center), "half_size": list(o.half_size), "yaw": o.yaw}
            for o in scene.config.obstacles
        ],
        "object_name": None,
        "object_mesh": None,
    }
    if scene.n_objects > object_index:
        mesh = geoms_world_mesh(scene.model, d, scene.object_geoms[object_index])
        desc["object_name"] = scene.config.objects[object_index].name
        desc["object_mesh"] = {"vertices": mesh.vertices, "faces": mesh.faces}
    return desc


def _box(d: Mapping[str, Any], name: str, where: str) -> BoxDescription:
    try:
        c = tuple(float(x) for x in d["center"])
        h = tuple(float(x) for x in d["half_size"])
        yaw = float(d.get("yaw", 0.0))
    except (KeyError, TypeError, ValueError) as exc:
        raise DecisionFileError(f"{where}: needs 'center' [3] and 'half_size' [3] ({exc})") from exc
    if len(c) != 3 or len(h) != 3 or not np.all(np.isfinite(c + h + (yaw,))) or min(h) < 0:
        raise DecisionFileError(f"{where}: center and half_size must be 3 finite numbers, half_size >= 0")
    return BoxDescription(str(d.get("name", name)), c, h, yaw)  # type: ignore[arg-type]


def _scene_from_dict(d: Mapping[str, Any]) -> SceneDescription:
    if not isinstance(d, Mapping) or "table" not in d:
        raise DecisionFileError(
            "scene: expected a dict with 'table', 'obstacles', 'object_name', 'object_mesh' "
            "(see fpte.pipeline.decision_file.scene_description)"
        )
    obstacles = tuple(
        _box(o, f"obstacle{i}", f"scene.obstacles[{i}]") for i, o in enumerate(d.get("obstacles", ()))
    )
    mesh = d.get("object_mesh")
    v = f = None
    if mesh is not None:
        v = np.asarray(mesh["vertices"], dtype=np.float64)
        f = np.asarray(mesh["faces"], dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or not np.isfinite(v).all():
            raise DecisionFileError(
                f"scene.object_mesh: vertices [V, 3] and faces [F, 3], got {v.shape}, {f.shape}"
            )
        if len(f) and (f.min() < 0 or f.max() >= len(v)):
            raise DecisionFileError("scene.object_mesh: a face indexes a vertex that does not exist")
    name = d.get("object_name")
    return SceneDescription(
        _box(d["table"], "table", "scene.table"), obstacles, None if name is None else str(name), v, f
    )


# ---------------------------------------------------------------------------------- writing


def _scored_on(dec: Decision) -> str:
    p, e = dec.proposals, dec.evaluated
    same = (
        np.array_equal(p.Ts_object_hand, e.Ts_object_hand)
        and np.array_equal(p.thetas_pre, e.thetas_pre)
        and np.array_equal(p.thetas_grasp, e.thetas_grasp)
    )
    return "target" if same else "terminal"


def _strategy_arrays(dec: Decision, T_wo: np.ndarray, n_joints: int) -> tuple[dict[str, np.ndarray], str]:
    k = len(dec.proposals)
    scored_on = _scored_on(dec)
    arrays = {
        "target_T_world_palm": compose(T_wo, dec.proposals.Ts_object_hand),
        "target_theta_pre": dec.proposals.thetas_pre,
        "target_theta_grasp": dec.proposals.thetas_grasp,
        "terminal_T_world_palm": np.full((k, 4, 4), np.nan),
        "terminal_theta_hand": np.full((k, dec.proposals.n_hand_joints), np.nan),
        "scores": np.asarray(dec.scores, dtype=np.float64),
        "planned": np.asarray(dec.planned, dtype=bool),
        "reached": np.asarray(dec.reached, dtype=bool),
        "collision_free": np.asarray(dec.collision_free, dtype=bool),
        "checked": dec.path_checked,
    }
    if scored_on == "terminal":
        arrays["terminal_T_world_palm"] = compose(T_wo, dec.evaluated.Ts_object_hand)
        arrays["terminal_theta_hand"] = dec.evaluated.thetas_pre
    for key in ("scores", "planned", "reached", "collision_free", "checked"):
        if arrays[key].shape != (k,):
            raise DecisionFileError(
                f"decision {dec.strategy!r}: {key} has shape {arrays[key].shape}, expected ({k},)"
            )
    if dec.trajectory is not None:
        traj = np.asarray(dec.trajectory, dtype=np.float64)
        if traj.ndim != 2 or traj.shape[1] != n_joints or not np.isfinite(traj).all():
            raise DecisionFileError(
                f"decision {dec.strategy!r}: trajectory must be finite [T, {n_joints}], got {traj.shape}"
            )
        arrays["trajectory"] = traj
    return arrays, scored_on


def save_decision_file(
    path: str | Path,
    decisions: Sequence[Decision] | Mapping[str, Decision],
    observation: Observation,
    scene: Mapping[str, Any],
    *,
    T_world_base: np.ndarray,
    q_start: np.ndarray,
    outcomes: Mapping[str, bool | None] | None = None,
    robot_name: str = "lbr4_allegro",
    meta: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``decisions`` (one per strategy; a mapping names them, a sequence uses each
    ``Decision.strategy``) made on ``observation`` to ``path`` (``.npz``; written atomically).

    ``scene``: a scene-description dict (`scene_description`, or by hand: ``table`` and each of
    ``obstacles`` as ``{"center": [3], "half_size": [3], "yaw": rad}``, ``object_name``,
    ``object_mesh`` ``{"vertices": [V, 3], "faces": [F, 3]}`` in the world frame or None).
    ``outcomes``: strategy name -> the executed grasp's success (None: not executed).
    ``meta``: any JSON-serialisable extras (seed, object, planner, ...).
    """
    from fpte import __version__

    named = dict(decisions) if isinstance(decisions, Mapping) else {}
    if not isinstance(decisions, Mapping):
        for dec in decisions:
            if dec.strategy in named:
                raise DecisionFileError(
                    f"two decisions of strategy {dec.strategy!r}; pass a dict to name them"
                )
            named[dec.strategy] = dec
    if not named:
        raise DecisionFileError("save_decision_file: no decisions to save")
    q0 = np.asarray(q_start, dtype=np.float64)
    T_wb = np.asarray(T_world_base, dtype=np.float64)
    if q0.ndim != 1 or T_wb.shape != (4, 4):
        raise DecisionFileError(f"q_start must be [J] and T_world_base [4, 4], got {q0.shape}, {T_wb.shape}")
    sc = _scene_from_dict(scene)
    outcomes = dict(outcomes or {})
    unknown = set(outcomes) - set(named)
    if unknown:
        raise DecisionFileError(f"outcomes name strategies that have no decision: {sorted(unknown)}")
    arrays: dict[str, np.ndarray] = {
        "cloud_world": np.asarray(observation.points_world, dtype=np.float64),
        "T_world_object": np.asarray(observation.T_world_object, dtype=np.float64),
        "T_world_base": T_wb,
        "q_start": q0,
    }
    if sc.object_vertices is not None and sc.object_faces is not None:
        arrays["object_vertices"] = sc.object_vertices
        arrays["object_faces"] = sc.object_faces
    records = []
    for name, dec in named.items():
        if not _NAME.match(name):
            raise DecisionFileError(f"strategy name {name!r}: use letters, digits and _ . + - only")
        per, scored_on = _strategy_arrays(dec, arrays["T_world_object"], len(q0))
        for key, a in per.items():
            arrays[f"strategy/{name}/{key}"] = a
        success = outcomes.get(name)
        records.append(
            {
                "name": name,
                "index": dec.index,
                "dt": float(dec.dt),
                "score": None if not np.isfinite(dec.score) else float(dec.score),
                "reason": dec.reason,
                "abstained": bool(dec.abstained),
                "success": None if success is None else bool(success),
                "scored_on": scored_on,
                "plan_calls": int(dec.plan_calls),
                "timings": {str(k): float(v) for k, v in dec.timings.items()},
            }
        )
    header = {
        "format": FORMAT,
        "version": VERSION,
        "fpte_version": __version__,
        "robot_name": robot_name,
        "scene": {
            "table": _box_json(sc.table),
            "obstacles": [_box_json(o) for o in sc.obstacles],
            "object_name": sc.object_name,
        },
        "strategies": records,
        "meta": dict(meta or {}),
    }
    try:
        arrays["header"] = np.array(json.dumps(header))
    except TypeError as exc:
        raise DecisionFileError(f"meta must be JSON-serialisable: {exc}") from exc
    out = Path(path)
    if out.suffix != ".npz":
        out = out.with_name(out.name + ".npz")
    tmp = out.with_name(out.name + ".tmp.npz")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(tmp, **arrays)  # type: ignore[arg-type]
        tmp.replace(out)
    except OSError as exc:
        raise DecisionFileError(f"cannot write {out}: {exc}") from exc
    return out


def _box_json(b: BoxDescription) -> dict[str, Any]:
    return {"name": b.name, "center": list(b.center), "half_size": list(b.half_size), "yaw": b.yaw}


# ---------------------------------------------------------------------------------- reading


def load_decision_file(path: str | Path) -> DecisionFile:
    """Read a file written by `save_decision_file`. Raises DecisionFileError for a missing file,
    another format, another version or inconsistent contents, and for any damage (a truncated
    or corrupt member, a bad header): no other exception leaves this reader."""
    p = Path(path)
    if not p.is_file():
        raise DecisionFileError(f"{p}: no such file")
    try:
        return _load(p)
    except FpteError:
        raise
    except Exception as exc:  # zlib.error, EOFError, MemoryError, ... from a damaged file
        text = " ".join(str(exc).split())[:200]
        raise DecisionFileError(f"{p}: a damaged decision file ({type(exc).__name__}: {text})") from exc


def _load(p: Path) -> DecisionFile:
    try:
        z = np.load(p, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise DecisionFileError(f"{p}: not an fpte decision file (not a readable NPZ: {exc})") from exc
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise DecisionFileError(f"{p}: not an fpte decision file (a single array, not an NPZ archive)")
    with z:
        if "header" not in z.files:
            raise DecisionFileError(
                f"{p}: not an fpte decision file (no header); write one with save_decision_file"
            )
        try:
            header = json.loads(str(z["header"]))
        except (ValueError, TypeError, RecursionError) as exc:
            raise DecisionFileError(f"{p}: unreadable header ({exc})") from exc
        if not isinstance(header, dict) or header.get("format") != FORMAT:
            fmt = header.get("format") if isinstance(header, dict) else None
            raise DecisionFileError(f"{p}: format {fmt!r} is not {FORMAT!r}")
        if header.get("version") not in READS:
            raise DecisionFileError(
                f"{p}: {FORMAT} version {header.get('version')!r}; this fpte reads versions "
                f"{', '.join(map(str, READS))} (rewrite the file with this fpte)"
            )
        arrays = {k: z[k] for k in z.files if k != "header"}
    try:
        return _build(header, arrays)
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        raise DecisionFileError(f"{p}: inconsistent contents ({type(exc).__name__}: {exc})") from exc


def _build(header: dict[str, Any], a: dict[str, np.ndarray]) -> DecisionFile:
    sd = dict(header["scene"])
    sd["object_mesh"] = (
        {"vertices": a["object_vertices"], "faces": a["object_faces"]} if "object_vertices" in a else None
    )
    scene = _scene_from_dict(sd)
    q0 = a["q_start"]
    strategies: dict[str, StrategyRecord] = {}
    for rec in header["strategies"]:
        name = rec["name"]
        per = {key: a[f"strategy/{name}/{key}"] for key in _PER_CANDIDATE if key != "checked"}
        # version 1: every planned trajectory was checked
        per["checked"] = a.get(f"strategy/{name}/checked", per["planned"])
        if per["checked"].dtype != bool or (per["checked"] & ~per["planned"].astype(bool)).any():
            raise ValueError(f"strategy {name}: checked must be bool and only where planned")
        k = len(per["scores"])
        for key, arr in per.items():
            if len(arr) != k:
                raise ValueError(f"strategy {name}: {key} has {len(arr)} rows, scores has {k}")
        index = rec["index"]
        if index is not None and not 0 <= int(index) < k:
            raise ValueError(f"strategy {name}: chosen index {index} outside 0..{k - 1}")
        traj = a.get(f"strategy/{name}/trajectory")
        if traj is not None and (traj.ndim != 2 or traj.shape[1] != len(q0)):
            raise ValueError(f"strategy {name}: trajectory shape {traj.shape}, expected [T, {len(q0)}]")
        strategies[name] = StrategyRecord(
            name=name,
            index=None if index is None else int(index),
            trajectory=traj,
            dt=float(rec["dt"]),
            score=float("nan") if rec["score"] is None else float(rec["score"]),
            reason=str(rec["reason"]),
            abstained=bool(rec["abstained"]),
            success=None if rec["success"] is None else bool(rec["success"]),
            scored_on=str(rec["scored_on"]),
            plan_calls=int(rec["plan_calls"]),
            timings={str(k2): float(v) for k2, v in rec["timings"].items()},
            **per,
        )
    if not strategies:
        raise ValueError("the file holds no strategy's decision")
    return DecisionFile(
        version=int(header["version"]),
        fpte_version=str(header["fpte_version"]),
        robot_name=str(header["robot_name"]),
        scene=scene,
        cloud_world=a["cloud_world"],
        T_world_object=a["T_world_object"],
        T_world_base=a["T_world_base"],
        q_start=q0,
        strategies=strategies,
        meta=dict(header.get("meta", {})),
    )

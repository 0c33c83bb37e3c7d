"""The grasp-dataset schema: what a shard stores, in which dtype, shape and frame.

This module is the one place the on-disk layout is stated (``docs/data-schema.md`` describes
it for people). A shard holds two append-only tables, ``scenes`` (one row per scene) and
``attempts`` (one row per grasp attempt), each a set of zarr arrays of equal length whose first
dimension is the row. Per-row shapes are written with the dimension names of the project:
``N`` cloud points, ``P`` basis points, ``H`` hand joints, ``J`` robot joints.

Quaternions are ``wxyz`` (see :mod:`fpte.grasp.frames`); transforms ``T_a_b`` map points in
frame ``b`` to frame ``a``. The grasp frames are the object frame built from the observed cloud
(``T_world_object``), not the true body frame (``object_pose_world``).

Records (:class:`SceneRecord`, :class:`AttemptRecord`) are what a generator hands to
:class:`fpte.data.ShardWriter`; :func:`scene_columns` / :func:`attempt_columns` validate them
against a :class:`DatasetMeta` and turn them into rows, :func:`scene_from_row` /
:func:`attempt_from_row` turn rows back into records.

Size: over 500 lines because the one statement of the on-disk layout (every field, v1 and v2,
and the row converters) is kept in one file so that a reader sees the whole record.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fpte.bps import BpsConfig
from fpte.errors import ConfigError, DataError
from fpte.grasp.frames import as_transform
from fpte.scene.randomization import CAMERA_NOISE_SIZE

__all__ = [
    "ATTEMPT_FIELDS",
    "SCENE_FIELDS",
    "SCHEMA_VERSION",
    "AttemptRecord",
    "DatasetMeta",
    "Field",
    "SceneRecord",
    "attempt_columns",
    "attempt_from_row",
    "scene_columns",
    "scene_from_row",
]

SCHEMA_VERSION = 3
"""Version of the on-disk layout (3: each scene's whole camera draw, and per attempt where its
proposal came from and the evaluator's scores of its target and of its result; 2: per-scene
randomization, distinct-proposal count, disturbance outcome and finger contacts per attempt).
Bumped on any change to fields, dtypes, shapes or meaning; a reader opens only shards of exactly this version
(:class:`fpte.errors.SchemaVersionError`)."""

_TRANSFORM_ATOL = 1e-4  # rotations are stored as float32; allow its rounding and a little more
_QUAT_ATOL = 1e-4


@dataclass(frozen=True)
class Field:
    """One column of a table.

    Attributes:
        name: zarr array name inside the table group.
        dtype: numpy dtype name (``"int64"``, ``"float32"``, ``"bool"``, ...).
        shape: per-row shape; a ``str`` entry is a :class:`DatasetMeta` dimension
            (``"N"``, ``"P"``, ``"H"``, ``"J"``).
        doc: meaning, units and frame.
        allow_inf: ``+inf`` is a legal value (never NaN).
    """

    name: str
    dtype: str
    shape: tuple[int | str, ...]
    doc: str
    allow_inf: bool = False

    def row_shape(self, dims: Mapping[str, int]) -> tuple[int, ...]:
        """The per-row shape with dimension names replaced by their sizes."""
        return tuple(dims[s] if isinstance(s, str) else s for s in self.shape)


SCENE_FIELDS: tuple[Field, ...] = (
    Field("scene_id", "int64", (), "global scene id, unique across the dataset, deterministic"),
    Field("seed", "int64", (), "seed the scene was generated from"),
    Field("object_id", "int32", (), "index into the shard's `object_names` attribute"),
    Field("object_scale", "float32", (), "uniform scale applied to the object mesh"),
    Field(
        "T_world_object",
        "float32",
        (4, 4),
        "object frame used for grasps (from the observed cloud) in the world frame",
    ),
    Field(
        "object_pose_world",
        "float32",
        (7,),
        "true object body pose in the world: position xyz [m] + quaternion wxyz",
    ),
    Field("T_world_camera", "float32", (4, 4), "camera frame (MuJoCo: looks along -z, +y up)"),
    Field("cloud", "float32", ("N", 3), "observed object point cloud in the object frame [m]"),
    Field("bps", "float32", ("P",), "BPS encoding of `cloud` (distances [m])"),
    Field("n_attempts", "int32", (), "number of attempt rows of this scene (written by fpte)"),
    Field("object_mass", "float32", (), "object mass [kg] (randomized per scene)"),
    Field("object_friction", "float32", (), "hand-object sliding friction coefficient"),
    Field("table_friction", "float32", (), "object-table sliding friction coefficient"),
    Field("depth_noise_std", "float32", (), "camera range noise std [m] of the observed cloud"),
    Field("point_dropout", "float32", (), "fraction of object points the camera dropped"),
    Field(
        "camera_noise",
        "float32",
        (CAMERA_NOISE_SIZE,),
        "the scene's camera draw: `fpte.scene.randomization.CameraNoise.to_vector` "
        "(order `CAMERA_NOISE_FIELDS`; all zero: a perfect camera)",
    ),
    Field("placement_redraws", "int32", (), "placements redrawn because the object was not at rest"),
    Field(
        "n_distinct_proposals",
        "int32",
        (),
        "distinct grasps the proposer found (= the scene's attempts; < K when it found fewer)",
    ),
)

ATTEMPT_FIELDS: tuple[Field, ...] = (
    Field("scene_id", "int64", (), "scene this attempt belongs to"),
    Field("attempt_index", "int32", (), "index of the attempt within its scene"),
    Field("seed", "int64", (), "the scene's seed (shared by its attempts)"),
    Field("target_T_object_hand", "float32", (4, 4), "target palm-site pose in the object frame"),
    Field("target_theta_pre", "float32", ("H",), "target pre-grasp hand joints theta_p [rad]"),
    Field("target_theta_grasp", "float32", ("H",), "target grasp hand joints theta_g [rad]"),
    Field(
        "result_T_object_hand",
        "float32",
        (4, 4),
        "palm-site pose at the planned trajectory's final state, in the object frame",
    ),
    Field("result_theta_pre", "float32", ("H",), "hand joints at the planned trajectory's final state"),
    Field("planner_id", "int16", (), "index into the shard's `planner_names` attribute"),
    Field(
        "position_error",
        "float32",
        (),
        "|result - target| palm position [m]; +inf if the planner returned nothing",
        allow_inf=True,
    ),
    Field(
        "rotation_error_deg",
        "float32",
        (3,),
        "per-axis palm rotation error [deg]; +inf if the planner returned nothing",
        allow_inf=True,
    ),
    Field("reached", "bool", (), "planner reached the target within its tolerances"),
    Field("collision_free", "bool", (), "planned path is free of collisions in the planner's world"),
    Field("unintended_contact", "bool", (), "robot touched the object before closing"),
    Field("hand_table_contact", "bool", (), "hand touched the table while simulated"),
    Field("robot_obstacle_contact", "bool", (), "robot touched an obstacle while simulated"),
    Field(
        "max_penetration",
        "float32",
        (),
        "deepest robot penetration [m], >= 0: object before closing, table/obstacles throughout",
    ),
    Field("object_rise", "float32", (), "object height gain where the copy's simulation ended [m]"),
    Field("diverged", "bool", (), "the simulation diverged (the label is then False)"),
    Field(
        "finger_contacts",
        "uint8",
        (),
        "fingers touching the object at the end, bit i = index, middle, ring, thumb (1, 2, 4, 8)",
    ),
    Field("palm_only_contact", "bool", (), "at the end only the palm touched the object"),
    Field("object_table_contact_end", "bool", (), "the object touched the table at the end"),
    Field("end_penetration", "float32", (), "deepest hand-object overlap at the end [m], >= 0"),
    Field(
        "slip",
        "float32",
        (),
        "object motion relative to the palm during the disturbance [m]; +inf if not reached",
        allow_inf=True,
    ),
    Field(
        "held_before_disturbance",
        "bool",
        (),
        "the success criteria held at the end of the hold, before the disturbance",
    ),
    Field(
        "proposal_source",
        "uint8",
        (),
        "where the target came from: 0 the data engine's heuristic, 1 the learned generator "
        "ranked by the evaluator (FPTE's own proposals, `GenerationConfig.learned_proposals`), "
        "2 one of the best-scored collision-free candidates of FPTE's decision "
        "(`GenerationConfig.learned_from = 'decision'`)",
    ),
    Field(
        "target_score",
        "float32",
        (),
        "the job's evaluator's success probability of the target as proposed; -1 without one",
    ),
    Field(
        "result_score",
        "float32",
        (),
        "the job's evaluator's success probability of the result grasp (what FPTE ranks "
        "trajectories by); -1 without one",
    ),
    Field("label", "bool", (), "the grasp succeeded"),
)

PROPOSAL_SOURCES: tuple[str, ...] = ("heuristic", "learned", "decision")  # proposal_source values


@dataclass(frozen=True)
class DatasetMeta:
    """What every shard of a dataset shares; stored in each shard's group attributes.

    Attributes:
        robot_name: name of the robot model the data was generated with.
        bps: the basis point set config; ``P = bps.n_points``.
        n_cloud_points: ``N``, points per observed cloud.
        n_hand_joints: ``H``.
        n_joints: ``J``, all robot joints (arm + hand).
    """

    robot_name: str
    bps: BpsConfig
    n_cloud_points: int
    n_hand_joints: int
    n_joints: int

    def __post_init__(self) -> None:
        if not isinstance(self.robot_name, str) or not self.robot_name:
            raise ConfigError(f"DatasetMeta.robot_name must be a non-empty str, got {self.robot_name!r}")
        if not isinstance(self.bps, BpsConfig):
            raise ConfigError(f"DatasetMeta.bps must be a BpsConfig, got {type(self.bps).__name__}")
        for name in ("n_cloud_points", "n_hand_joints", "n_joints"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise ConfigError(f"DatasetMeta.{name} must be an int >= 1, got {v!r}")
        if self.n_hand_joints > self.n_joints:
            raise ConfigError(
                f"DatasetMeta: n_hand_joints ({self.n_hand_joints}) > n_joints ({self.n_joints})"
            )

    @property
    def dims(self) -> dict[str, int]:
        """``{"N", "P", "H", "J"}`` -> sizes."""
        return {
            "N": int(self.n_cloud_points),
            "P": int(self.bps.n_points),
            "H": int(self.n_hand_joints),
            "J": int(self.n_joints),
        }

    @property
    def grasp_dim(self) -> int:
        """Length of a grasp vector, ``3 + 6 + 2H`` (layout of ``Grasps.to_vector``)."""
        return 9 + 2 * int(self.n_hand_joints)

    def to_attrs(self) -> dict[str, Any]:
        """JSON-ready attributes (the keys are part of the schema)."""
        return {
            "robot_name": self.robot_name,
            "bps": {
                "n_points": int(self.bps.n_points),
                "radius": float(self.bps.radius),
                "seed": int(self.bps.seed),
            },
            "n_cloud_points": int(self.n_cloud_points),
            "n_hand_joints": int(self.n_hand_joints),
            "n_joints": int(self.n_joints),
        }

    @classmethod
    def from_attrs(cls, attrs: Mapping[str, Any], where: str = "shard") -> DatasetMeta:
        """Inverse of :meth:`to_attrs`; :class:`DataError` naming ``where`` if malformed."""
        try:
            b = attrs["bps"]
            return cls(
                robot_name=attrs["robot_name"],
                bps=BpsConfig(n_points=b["n_points"], radius=b["radius"], seed=b["seed"]),
                n_cloud_points=attrs["n_cloud_points"],
                n_hand_joints=attrs["n_hand_joints"],
                n_joints=attrs["n_joints"],
            )
        except (KeyError, TypeError, ConfigError) as exc:
            raise DataError(f"{where}: malformed dataset metadata in attributes ({exc!r})") from exc

    def differences(self, other: DatasetMeta) -> list[str]:
        """Human-readable ``field: a != b`` list; empty when equal."""
        a, b = self.to_attrs(), other.to_attrs()
        return [f"{k}: {a[k]!r} != {b[k]!r}" for k in a if a[k] != b[k]]


@dataclass(frozen=True, eq=False)
class SceneRecord:
    """One scene, as a generator hands it to the writer (validated there, against the meta).

    Attributes:
        scene_id: global scene id (unique in the dataset, deterministic from the job).
        seed: seed the scene was generated from.
        object_name: name of the object in the object library.
        object_scale: uniform mesh scale.
        T_world_object: ``[4, 4]`` grasp object frame (from the observed cloud) in the world.
        object_pose_world: ``[7]`` true body pose, position + quaternion ``wxyz``.
        T_world_camera: ``[4, 4]`` camera pose in the world.
        cloud: ``[N, 3]`` observed cloud in the object frame.
        bps: ``[P]`` BPS encoding of ``cloud``.
    """

    scene_id: int
    seed: int
    object_name: str
    object_scale: float
    T_world_object: np.ndarray
    object_pose_world: np.ndarray
    T_world_camera: np.ndarray
    cloud: np.ndarray
    bps: np.ndarray
    object_mass: float
    object_friction: float
    table_friction: float
    depth_noise_std: float
    point_dropout: float
    camera_noise: np.ndarray
    placement_redraws: int
    n_distinct_proposals: int


@dataclass(frozen=True, eq=False)
class AttemptRecord:
    """One grasp attempt of a scene; see :data:`ATTEMPT_FIELDS` for units and frames.

    ``planner`` is the planner's registry name (stored as an index into ``planner_names``).
    The *result* grasp is ``(result_T_object_hand, result_theta_pre, target_theta_grasp)``.
    """

    scene_id: int
    attempt_index: int
    seed: int
    target_T_object_hand: np.ndarray
    target_theta_pre: np.ndarray
    target_theta_grasp: np.ndarray
    result_T_object_hand: np.ndarray
    result_theta_pre: np.ndarray
    planner: str
    position_error: float
    rotation_error_deg: np.ndarray
    reached: bool
    collision_free: bool
    unintended_contact: bool
    hand_table_contact: bool
    robot_obstacle_contact: bool
    max_penetration: float
    object_rise: float
    diverged: bool
    finger_contacts: int
    palm_only_contact: bool
    object_table_contact_end: bool
    end_penetration: float
    slip: float
    held_before_disturbance: bool
    label: bool
    proposal_source: int = 0
    target_score: float = -1.0
    result_score: float = -1.0


# ---------------------------------------------------------------------------------------------
# record <-> row conversion


def _name(v: object, name: str) -> str:
    if not isinstance(v, str) or not v:
        raise DataError(f"{name} must be a non-empty str, got {v!r}")
    return v


def _fields(table: Sequence[Field]) -> dict[str, Field]:
    return {f.name: f for f in table}


_SCENE = _fields(SCENE_FIELDS)
_ATTEMPT = _fields(ATTEMPT_FIELDS)


def scene_columns(
    scene: SceneRecord, meta: DatasetMeta, object_id: int, n_attempts: int
) -> dict[str, np.ndarray]:
    """Validate ``scene`` against ``meta``; its row as columns of length 1 (``[1, ...]``)."""
    if not isinstance(scene, SceneRecord):
        raise DataError(f"expected a SceneRecord, got {type(scene).__name__}")
    where = f"scene {scene.scene_id!r}"
    _name(scene.object_name, f"{where}.object_name")
    src = {
        "object_id": object_id,
        "n_attempts": n_attempts,
        **{f.name: getattr(scene, f.name) for f in SCENE_FIELDS if hasattr(scene, f.name)},
    }
    dims = meta.dims
    cols = {f.name: _column([src[f.name]], f, dims, lambda i: where) for f in SCENE_FIELDS}
    if not cols["object_scale"][0] > 0:
        raise DataError(f"{where}.object_scale must be > 0, got {scene.object_scale!r}")
    qn = float(np.linalg.norm(np.asarray(scene.object_pose_world, dtype=np.float64)[3:]))
    if abs(qn - 1.0) > _QUAT_ATOL:
        raise DataError(f"{where}.object_pose_world: quaternion wxyz has norm {qn:.6g}, not 1")
    if np.any(cols["bps"] < 0):
        raise DataError(f"{where}.bps: BPS distances must be >= 0")
    for name in ("object_mass", "object_friction"):
        if not cols[name][0] > 0:
            raise DataError(f"{where}.{name} must be > 0, got {getattr(scene, name)!r}")
    if not 0 <= cols["point_dropout"][0] < 1 or cols["depth_noise_std"][0] < 0:
        raise DataError(f"{where}: point_dropout must lie in [0, 1) and depth_noise_std be >= 0")
    if cols["n_distinct_proposals"][0] < 0 or cols["placement_redraws"][0] < 0:
        raise DataError(f"{where}: n_distinct_proposals and placement_redraws must be >= 0")
    return cols


def attempt_columns(
    attempts: Sequence[AttemptRecord], meta: DatasetMeta, planner_ids: Sequence[int]
) -> dict[str, np.ndarray]:
    """Validate the attempts of one scene against ``meta``; stacked columns ``[n, ...]``.

    The checks are vectorized over the attempts; an error names the first bad attempt.
    """
    n = len(attempts)
    if len(planner_ids) != n:
        raise DataError(f"attempt_columns: {n} attempts but {len(planner_ids)} planner ids")
    for a in attempts:
        if not isinstance(a, AttemptRecord):
            raise DataError(f"expected an AttemptRecord, got {type(a).__name__}")
        _name(a.planner, f"attempt {a.scene_id!r}/{a.attempt_index!r}.planner")
    dims = meta.dims

    def where(i: int) -> str:
        a = attempts[i]
        return f"attempt {a.scene_id!r}/{a.attempt_index!r}"

    cols: dict[str, np.ndarray] = {}
    for f in ATTEMPT_FIELDS:
        vals = list(planner_ids) if f.name == "planner_id" else [getattr(a, f.name) for a in attempts]
        cols[f.name] = _column(vals, f, dims, where)
    if n == 0:
        return cols
    checks = (
        (cols["attempt_index"] < 0, "attempt_index must be >= 0"),
        (cols["max_penetration"] < 0, "max_penetration must be >= 0"),
        (cols["end_penetration"] < 0, "end_penetration must be >= 0"),
        (cols["slip"] < 0, "slip must be >= 0"),
        (cols["finger_contacts"] > 15, "finger_contacts is a 4-bit mask (0..15)"),
        (cols["position_error"] < 0, "position_error must be >= 0"),
        (np.any(cols["rotation_error_deg"] < 0, axis=1), "rotation_error_deg must be >= 0"),
        (cols["proposal_source"] >= len(PROPOSAL_SOURCES), f"proposal_source is one of {PROPOSAL_SOURCES}"),
        (_not_a_score(cols["target_score"]), "target_score must lie in [0, 1] or be -1 (no evaluator)"),
        (_not_a_score(cols["result_score"]), "result_score must lie in [0, 1] or be -1 (no evaluator)"),
    )
    for bad, msg in checks:
        if np.any(bad):
            raise DataError(f"{where(int(np.argmax(bad)))}: {msg}")
    return cols


def _not_a_score(v: np.ndarray) -> np.ndarray:
    return ~(((v >= 0) & (v <= 1)) | (v == -1))


def _column(vals: Sequence[object], f: Field, dims: Mapping[str, int], where: Any) -> np.ndarray:
    """Validate one field over many records; ``where(i)`` names record ``i``."""
    n = len(vals)
    if f.dtype == "bool":
        for i, v in enumerate(vals):
            if not isinstance(v, bool | np.bool_):
                raise DataError(f"{where(i)}.{f.name} must be a bool, got {v!r}")
        return np.array(vals, dtype=bool).reshape(n)
    if f.dtype.startswith(("int", "uint")):
        for i, v in enumerate(vals):
            if isinstance(v, bool) or not isinstance(v, int | np.integer):
                raise DataError(f"{where(i)}.{f.name} must be an int, got {v!r}")
        info = np.iinfo(f.dtype)
        ints = [int(v) for v in vals]  # type: ignore[call-overload]
        for i, v in enumerate(ints):
            if not info.min <= v <= info.max:
                raise DataError(f"{where(i)}.{f.name}={v} does not fit {f.dtype}")
        return np.array(ints, dtype=f.dtype).reshape(n)
    want = f.row_shape(dims)
    if f.shape == ():
        for i, v in enumerate(vals):
            if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
                raise DataError(f"{where(i)}.{f.name} must be a float, got {v!r}")
    arrs = []
    for i, v in enumerate(vals):
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise DataError(f"{where(i)}.{f.name}: cannot convert to a float array ({exc})") from exc
        if a.shape != want:
            raise DataError(f"{where(i)}.{f.name}: expected shape {want}, got {a.shape}")
        arrs.append(a)
    stacked = np.stack(arrs) if arrs else np.zeros((0, *want))
    flat = stacked.reshape(n, int(np.prod(want, dtype=np.int64)))
    bad = np.isnan(flat) | (np.isneginf(flat) if f.allow_inf else ~np.isfinite(flat))
    if np.any(bad):
        i = int(np.argmax(bad.any(axis=1)))
        allowed = "NaN is never stored, only +inf" if f.allow_inf else "values must be finite"
        raise DataError(f"{where(i)}.{f.name}: non-finite values; {allowed}")
    if want == (4, 4) and n:
        try:
            as_transform(stacked, f.name, atol=_TRANSFORM_ATOL)
        except Exception:
            for i in range(n):  # name the offending record
                try:
                    as_transform(stacked[i], f.name, atol=_TRANSFORM_ATOL)
                except Exception as exc:
                    raise DataError(f"{where(i)}.{f.name} is not a rigid transform: {exc}") from exc
            raise
    return stacked.astype(f.dtype)


def scene_from_row(row: Mapping[str, np.ndarray], object_names: Sequence[str]) -> SceneRecord:
    """Rebuild a :class:`SceneRecord` from a stored row (arrays are the stored float32)."""
    return SceneRecord(
        scene_id=int(row["scene_id"]),
        seed=int(row["seed"]),
        object_name=object_names[int(row["object_id"])],
        object_scale=float(row["object_scale"]),
        T_world_object=np.array(row["T_world_object"]),
        object_pose_world=np.array(row["object_pose_world"]),
        T_world_camera=np.array(row["T_world_camera"]),
        cloud=np.array(row["cloud"]),
        bps=np.array(row["bps"]),
        object_mass=float(row["object_mass"]),
        object_friction=float(row["object_friction"]),
        table_friction=float(row["table_friction"]),
        depth_noise_std=float(row["depth_noise_std"]),
        point_dropout=float(row["point_dropout"]),
        camera_noise=np.array(row["camera_noise"]),
        placement_redraws=int(row["placement_redraws"]),
        n_distinct_proposals=int(row["n_distinct_proposals"]),
    )


def attempt_from_row(row: Mapping[str, np.ndarray], planner_names: Sequence[str]) -> AttemptRecord:
    """Rebuild an :class:`AttemptRecord` from a stored row."""
    kw: dict[str, Any] = {}
    for f in ATTEMPT_FIELDS:
        if f.name == "planner_id":
            kw["planner"] = planner_names[int(row["planner_id"])]
        elif f.dtype == "bool":
            kw[f.name] = bool(row[f.name])
        elif f.dtype.startswith(("int", "uint")):
            kw[f.name] = int(row[f.name])
        elif f.shape == ():
            kw[f.name] = float(row[f.name])
        else:
            kw[f.name] = np.array(row[f.name])
    return AttemptRecord(**kw)

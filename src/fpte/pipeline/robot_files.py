"""Files for the real-robot entry point (`fpte grasp`): what a robot's perception and state
hand over, and the command that comes back. Formats in docs/pipeline.md.

- cloud: the segmented object's points, world frame, metres: ``.npy`` ([N, 3] array), ``.ply``
  (its vertices), ``.xyz`` (whitespace-separated, x y z first on each line) or ``.csv``
  (comma-separated, x,y,z first, an optional header line). NaN rows are dropped (by the gate,
  `fpte.pipeline.sanity`, which also refuses what no real cloud is).
- obstacles: JSON ``{"boxes": [{"center": [x, y, z], "size": [sx, sy, sz], "quat_wxyz":
  [w, x, y, z]}, ...], "table": {"height": z, "center_xy": [x, y], "size_xy": [sx, sy],
  "thickness": t}, "T_world_base": 4x4}``; ``size`` is full extents (m), ``quat_wxyz`` is
  R_world_box (identity when left out), ``table`` and ``T_world_base`` (identity) are optional.
  A bare JSON list is the boxes alone.
- joints: the robot's J = 23 joint values now (7 arm, then 16 hand, `RobotModel.joint_names`
  order, radians): a ``.npy`` array, a JSON list, or a JSON object ``{"q": [...]}`` or
  ``{"joints": {name: value}}`` naming every joint.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fpte._validate import as_array
from fpte.errors import ConfigError, DataError, FpteError, NonFiniteError, PerceptionError, ShapeError
from fpte.robot import RobotModel

CLOUD_EXTENSIONS = (".npy", ".ply", ".xyz", ".csv")


@dataclass(frozen=True)
class Obstacles:
    box_centers: np.ndarray  # [Nb, 3] world frame (the table's box included)
    box_half_sizes: np.ndarray  # [Nb, 3]
    box_rotations: np.ndarray  # [Nb, 3, 3] R_world_box
    table_z: float | None  # the table top's height when a table was given
    T_world_base: np.ndarray  # [4, 4]


def _existing(path: str | Path, what: str) -> Path:
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{what} file {str(p)!r} does not exist or is not a file")
    return p


def _why(exc: BaseException) -> str:
    """An exception as a short single line for a message."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text[:200]}"


def _numbers(x: Any, shape: tuple[int | None, ...], name: str, finite: bool = True) -> np.ndarray:
    """`as_array` that also turns overflowing JSON integers (1e400 written out) into a `ShapeError`."""
    try:
        return as_array(x, shape, name, finite=finite)
    except (OverflowError, RecursionError) as exc:
        raise ShapeError(f"{name}: not numbers of a float's range ({_why(exc)})") from exc


_NPY_MAGIC = b"\x93NUMPY"


def _load_npy(p: Path, what: str, error: type[FpteError]) -> np.ndarray:
    """A plain .npy array of numbers (no pickles, no .npz), or ``error`` with one line."""
    try:
        with p.open("rb") as f:
            if f.read(len(_NPY_MAGIC)) != _NPY_MAGIC:
                raise error(
                    f"{what} file {str(p)!r} is not a .npy array (no NumPy header); save it with numpy.save"
                )
            f.seek(0)
            version = np.lib.format.read_magic(f)
            read = (
                np.lib.format.read_array_header_1_0
                if version == (1, 0)
                else np.lib.format.read_array_header_2_0
            )
            _, _, dtype = read(f)
        if dtype.hasobject:
            raise error(f"{what} file {str(p)!r} holds object values, not numbers (fpte loads no pickles)")
        arr = np.load(p, allow_pickle=False)
    except FpteError:
        raise
    except Exception as exc:  # a damaged header raises anything from tokenize to MemoryError
        raise error(f"{what} file {str(p)!r} is a damaged .npy file ({_why(exc)})") from exc
    if not isinstance(arr, np.ndarray):
        raise error(f"{what} file {str(p)!r} does not hold one array")
    if arr.dtype.kind not in "biuf":
        raise error(f"{what} file {str(p)!r} holds {arr.dtype} values, not numbers")
    return arr


def _read_text_cloud(p: Path, delim: str | None) -> np.ndarray:
    lines = [ln for ln in p.read_text().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    try:
        float((lines[0].split(delim) if lines else ["0"])[0])
    except ValueError:
        lines = lines[1:]  # a header line
    rows = []
    for i, ln in enumerate(lines):
        vals = ln.split(delim)[:3]
        if len(vals) < 3:
            raise ValueError(f"line {i + 1} holds {len(vals)} values, x y z need 3")
        rows.append([float(v) for v in vals])
    return np.asarray(rows, dtype=float).reshape(-1, 3)


def read_cloud(path: str | Path) -> np.ndarray:
    """The finite points [N, 3] of a cloud file (see the module doc for the formats), in the
    file's dtype (the gate refuses integers and bools, and clouds of too few points)."""
    p = _existing(path, "cloud")
    ext = p.suffix.lower()
    if ext not in CLOUD_EXTENSIONS:
        raise PerceptionError(
            f"cloud file {str(p)!r}: unsupported extension {p.suffix!r}; "
            f"use one of {', '.join(CLOUD_EXTENSIONS)}"
        )
    if ext == ".npy":
        raw = _load_npy(p, "cloud", PerceptionError)
    else:
        try:
            if ext == ".ply":
                import trimesh

                loaded = trimesh.load(str(p), file_type="ply", process=False)
                raw = np.asarray(loaded.vertices)  # type: ignore[union-attr,attr-defined]
            else:
                raw = _read_text_cloud(p, "," if ext == ".csv" else None)
        except Exception as exc:  # trimesh and text parsing raise many kinds; all mean "unreadable"
            raise PerceptionError(f"cannot read cloud file {str(p)!r} ({_why(exc)})") from exc
    if raw.ndim != 2 or raw.shape[1] != 3:
        raise PerceptionError(f"cloud file {str(p)!r} holds an array of shape {raw.shape}; expected N x 3")
    if raw.dtype.kind == "f":
        raw = raw[np.isfinite(raw).all(axis=1)]
    return raw


def _read_json(p: Path, what: str) -> Any:
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (ValueError, RecursionError, OSError) as exc:  # JSONDecodeError and UnicodeDecodeError
        raise DataError(f"{what} file {str(p)!r} is not valid JSON text ({_why(exc)})") from exc


def _box(b: Any, j: int, where: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from fpte.grasp.frames import quat_wxyz_to_matrix

    if not isinstance(b, dict) or not {"center", "size"} <= set(b):
        raise ConfigError(f"{where}: box {j} needs 'center' and 'size' (and 'quat_wxyz')")
    unknown = set(b) - {"center", "size", "quat_wxyz"}
    if unknown:
        raise ConfigError(f"{where}: box {j} has unknown keys {sorted(unknown)}")
    c = _numbers(b["center"], (3,), f"box {j} center")
    s = _numbers(b["size"], (3,), f"box {j} size")
    if np.any(s <= 0):
        raise ConfigError(f"{where}: box {j} size must be > 0 m, got {s.tolist()}")
    q = _numbers(b.get("quat_wxyz", [1.0, 0.0, 0.0, 0.0]), (4,), f"box {j} quat_wxyz")
    if not 1e-6 < float(np.linalg.norm(q)) < 1e6:
        raise ConfigError(f"{where}: box {j} quat_wxyz {q.tolist()} is not a rotation (norm ~0)")
    return c, s / 2, quat_wxyz_to_matrix(q / np.linalg.norm(q))


def _table(t: Any, where: str) -> tuple[np.ndarray, np.ndarray, float]:
    if not isinstance(t, dict) or "height" not in t:
        raise ConfigError(f"{where}: 'table' needs at least 'height' (m)")
    unknown = set(t) - {"height", "center_xy", "size_xy", "thickness"}
    if unknown:
        raise ConfigError(f"{where}: 'table' has unknown keys {sorted(unknown)}")
    h = float(_numbers(t["height"], (), "table height"))
    cxy = _numbers(t.get("center_xy", [0.65, 0.0]), (2,), "table center_xy")
    sxy = _numbers(t.get("size_xy", [0.8, 1.0]), (2,), "table size_xy")
    th = float(_numbers(t.get("thickness", 0.04), (), "table thickness"))
    if th <= 0 or np.any(sxy <= 0):
        raise ConfigError(f"{where}: the table's size_xy and thickness must be > 0 m")
    return np.array([cxy[0], cxy[1], h - th / 2]), np.array([sxy[0] / 2, sxy[1] / 2, th / 2]), h


def read_obstacles(path: str | Path) -> Obstacles:
    """The obstacle boxes (and table) of a JSON file (see the module doc); what the numbers
    mean (finite, in the workspace, a rigid `T_world_base`) is the gate's to check."""
    p = _existing(path, "obstacles")
    where = f"obstacles file {str(p)!r}"
    doc = _read_json(p, "obstacles")
    if isinstance(doc, list):
        doc = {"boxes": doc}
    if not isinstance(doc, dict):
        raise ConfigError(f"{where}: expected a JSON object or a list of boxes")
    unknown = set(doc) - {"boxes", "table", "T_world_base"}
    if unknown:
        raise ConfigError(f"{where}: unknown keys {sorted(unknown)}; see docs/pipeline.md")
    boxes = doc.get("boxes", [])
    if not isinstance(boxes, list):
        raise ConfigError(f"{where}: 'boxes' must be a list of boxes, got {type(boxes).__name__}")
    centers, halves, rots = [], [], []
    for j, b in enumerate(boxes):
        c, h, R = _box(b, j, where)
        centers.append(c)
        halves.append(h)
        rots.append(R)
    table_z = None
    if "table" in doc:
        c, h, table_z = _table(doc["table"], where)
        centers.append(c)
        halves.append(h)
        rots.append(np.eye(3))
    if not centers:
        raise ConfigError(f"{where} names no boxes and no table; give at least the table")
    T_wb = _numbers(doc.get("T_world_base", np.eye(4).tolist()), (4, 4), "T_world_base", finite=False)
    return Obstacles(np.array(centers), np.array(halves), np.array(rots), table_z, T_wb)


def read_joints(path: str | Path, robot: RobotModel) -> np.ndarray:
    """The robot's joints now, [J] finite values (the gate checks them against the limits)."""
    p = _existing(path, "joints")
    where = f"joints file {str(p)!r}"
    if p.suffix.lower() == ".npy":
        raw: Any = _load_npy(p, "joints", DataError)
    else:
        doc = _read_json(p, "joints")
        if isinstance(doc, dict) and "q" in doc:
            raw = doc["q"]
        elif isinstance(doc, dict) and isinstance(doc.get("joints"), dict):
            named = doc["joints"]
            missing = [n for n in robot.joint_names if n not in named]
            if missing or len(named) != robot.n_joints:
                raise ConfigError(
                    f"{where}: name all {robot.n_joints} joints (missing {missing[:4]}, "
                    f"unknown {sorted(set(named) - set(robot.joint_names))[:4]})"
                )
            raw = [named[n] for n in robot.joint_names]
        elif isinstance(doc, list):
            raw = doc
        else:
            raise ConfigError(
                f"{where}: expected a list of {robot.n_joints} values, "
                "{'q': [...]} or {'joints': {name: value}}"
            )
    if isinstance(raw, np.ndarray) and raw.dtype.kind == "b":
        raise DataError(f"{where} holds bool values, not joint angles")
    return _numbers(raw, (robot.n_joints,), f"joints in {p.name}")


def command_payload(cmd: Any, robot: RobotModel) -> dict[str, Any]:
    """What `fpte grasp --out` writes: the command and the decision behind it."""
    from fpte._jsonsafe import finite_json

    d = cmd.decision
    i = d.index
    payload = json.loads(cmd.to_json())
    payload.update(
        joint_names=list(robot.joint_names),
        hand_joint_names=list(robot.hand_joints),
        index=i,
        reached=bool(d.reached[i]),
        theta_grasp=np.asarray(d.theta_grasp).tolist(),
        candidates=len(d.proposals),
        collision_free=int(d.collision_free.sum()),
        paths_checked=int(d.path_checked.sum()),
        reached_candidates=int(d.reached.sum()),
        plan_calls=d.plan_calls,
        timings=dict(d.timings),
    )
    if not np.all(np.isfinite(np.asarray(payload["approach"], dtype=float))):
        raise NonFiniteError("the approach trajectory holds NaN; this is a bug, please report it")
    return finite_json(payload)

"""Files for the real-robot entry point (`fpte grasp`): what a robot's perception and state
hand over, and the command that comes back. Formats in docs/pipeline.md.

- cloud: the segmented object's points, world frame, metres: ``.npy`` ([N, 3] array), ``.ply``
  (its vertices), ``.xyz`` (whitespace-separated, x y z first on each line) or ``.csv``
  (comma-separated, x,y,z first, an optional header line). NaN rows are dropped.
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
from fpte.errors import ConfigError, DataError, NonFiniteError, PerceptionError
from fpte.robot import RobotModel

CLOUD_EXTENSIONS = (".npy", ".ply", ".xyz", ".csv")
MIN_CLOUD_POINTS = 10  # as `observation_from_cloud` needs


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


def read_cloud(path: str | Path) -> np.ndarray:
    """The finite points [N, 3] of a cloud file (see the module doc for the formats)."""
    p = _existing(path, "cloud")
    ext = p.suffix.lower()
    try:
        if ext == ".npy":
            raw: Any = np.load(p, allow_pickle=False)
        elif ext == ".ply":
            import trimesh

            raw = np.asarray(trimesh.load(str(p), file_type="ply", process=False).vertices)  # type: ignore[attr-defined]
        elif ext in (".xyz", ".csv"):
            delim = "," if ext == ".csv" else None
            lines = [ln for ln in p.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
            try:
                float((lines[0].split(delim) if lines else ["0"])[0])
            except ValueError:
                lines = lines[1:]  # a header line
            raw = [[float(v) for v in ln.split(delim)[:3]] for ln in lines]
            raw = np.asarray(raw, dtype=float).reshape(-1, 3) if raw else np.zeros((0, 3))
        else:
            raise PerceptionError(
                f"cloud file {str(p)!r}: unsupported extension {p.suffix!r}; use one of "
                f"{', '.join(CLOUD_EXTENSIONS)}"
            )
    except (ValueError, OSError, IndexError, AttributeError) as exc:
        raise PerceptionError(f"cannot read cloud file {str(p)!r} ({type(exc).__name__}: {exc})") from exc
    pts = as_array(raw, (None, 3), f"cloud {p.name}", finite=False)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < MIN_CLOUD_POINTS:
        raise PerceptionError(
            f"cloud file {str(p)!r} holds {len(pts)} finite points; at least {MIN_CLOUD_POINTS} are "
            "needed (check the segmentation and that the file is N x 3, metres)"
        )
    return pts


def _read_json(p: Path, what: str) -> Any:
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise DataError(f"{what} file {str(p)!r} is not valid JSON ({exc})") from exc


def read_obstacles(path: str | Path) -> Obstacles:
    """The obstacle boxes (and table) of a JSON file (see the module doc)."""
    from fpte.grasp.frames import quat_wxyz_to_matrix

    p = _existing(path, "obstacles")
    doc = _read_json(p, "obstacles")
    if isinstance(doc, list):
        doc = {"boxes": doc}
    if not isinstance(doc, dict):
        raise ConfigError(f"obstacles file {str(p)!r}: expected a JSON object or a list of boxes")
    unknown = set(doc) - {"boxes", "table", "T_world_base"}
    if unknown:
        raise ConfigError(f"obstacles file {str(p)!r}: unknown keys {sorted(unknown)}; see docs/pipeline.md")
    centers, halves, rots = [], [], []
    for j, b in enumerate(doc.get("boxes", [])):
        if not isinstance(b, dict) or not {"center", "size"} <= set(b):
            raise ConfigError(
                f"obstacles file {str(p)!r}: box {j} needs 'center' and 'size' (and 'quat_wxyz')"
            )
        c = as_array(b["center"], (3,), f"box {j} center")
        s = as_array(b["size"], (3,), f"box {j} size")
        if np.any(s <= 0):
            raise ConfigError(f"obstacles file {str(p)!r}: box {j} size must be > 0 m, got {s.tolist()}")
        q = as_array(b.get("quat_wxyz", [1.0, 0.0, 0.0, 0.0]), (4,), f"box {j} quat_wxyz")
        centers.append(c)
        halves.append(s / 2)
        rots.append(quat_wxyz_to_matrix(q))
    table_z = None
    if "table" in doc:
        t = doc["table"]
        if not isinstance(t, dict) or "height" not in t:
            raise ConfigError(f"obstacles file {str(p)!r}: 'table' needs at least 'height' (m)")
        h = float(as_array(t["height"], (), "table height"))
        cxy = as_array(t.get("center_xy", [0.65, 0.0]), (2,), "table center_xy")
        sxy = as_array(t.get("size_xy", [0.8, 1.0]), (2,), "table size_xy")
        th = float(as_array(t.get("thickness", 0.04), (), "table thickness"))
        centers.append(np.array([cxy[0], cxy[1], h - th / 2]))
        halves.append(np.array([sxy[0] / 2, sxy[1] / 2, th / 2]))
        rots.append(np.eye(3))
        table_z = h
    if not centers:
        raise ConfigError(f"obstacles file {str(p)!r} names no boxes and no table; give at least the table")
    T_wb = as_array(doc.get("T_world_base", np.eye(4).tolist()), (4, 4), "T_world_base")
    if not np.allclose(T_wb[3], [0, 0, 0, 1]):
        raise ConfigError(f"obstacles file {str(p)!r}: T_world_base's last row must be 0 0 0 1")
    return Obstacles(np.array(centers), np.array(halves), np.array(rots), table_z, T_wb)


def read_joints(path: str | Path, robot: RobotModel) -> np.ndarray:
    """The robot's joints now, [J], checked against its limits."""
    p = _existing(path, "joints")
    if p.suffix.lower() == ".npy":
        raw: Any = np.load(p, allow_pickle=False)
    else:
        doc = _read_json(p, "joints")
        if isinstance(doc, dict) and "q" in doc:
            raw = doc["q"]
        elif isinstance(doc, dict) and isinstance(doc.get("joints"), dict):
            named = doc["joints"]
            missing = [n for n in robot.joint_names if n not in named]
            if missing or len(named) != robot.n_joints:
                raise ConfigError(
                    f"joints file {str(p)!r}: name all {robot.n_joints} joints (missing {missing[:4]}, "
                    f"unknown {sorted(set(named) - set(robot.joint_names))[:4]})"
                )
            raw = [named[n] for n in robot.joint_names]
        else:
            raw = doc
    q = as_array(raw, (robot.n_joints,), f"joints in {p.name}")
    robot.check_configuration(q, "joints")
    return q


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
        reached_candidates=int(d.reached.sum()),
        plan_calls=d.plan_calls,
        timings=dict(d.timings),
    )
    if not np.all(np.isfinite(np.asarray(payload["approach"], dtype=float))):
        raise NonFiniteError("the approach trajectory holds NaN; this is a bug, please report it")
    return finite_json(payload)

"""The scene cloud of a real robot: what its camera sees besides the target, so that the planner
avoids every object, not only the one it grasps (`fpte grasp --scene-cloud`, docs/pipeline.md).

A scene cloud is world-frame points in metres, optionally labelled per point: label 0 is the
target, 1, 2, ... the other objects (one label each), -1 the environment (table, walls, floor).

- ``.npz``: ``points`` [M, 3] float, and optionally ``labels`` [M] integers; no other arrays.
- ``.npy``: [M, 3] (unlabelled) or [M, 4] (x, y, z, label; the label an integer value).
- ``.ply``, ``.xyz``, ``.csv``: unlabelled, read as `fpte.pipeline.robot_files.read_cloud` reads
  a target cloud.

Rows with a NaN or infinite coordinate are dropped with their labels. An unlabelled cloud is
the rest of the scene (pass the target's cloud separately); a labelled one holds both.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from fpte.errors import DataError, PerceptionError, ShapeError

SCENE_CLOUD_EXTENSIONS = (".npz", ".npy", ".ply", ".xyz", ".csv")
TARGET_LABEL = 0
ENVIRONMENT_LABEL = -1


@dataclass(frozen=True)
class SceneCloud:
    points_world: np.ndarray  # [M, 3] finite, world frame, m
    labels: np.ndarray | None  # [M] int64 (>= -1), None for an unlabelled cloud

    @classmethod
    def create(cls, points_world: npt.ArrayLike, labels: npt.ArrayLike | None = None) -> SceneCloud:
        """Checked: points [M, 3] (non-finite rows dropped, with their labels), labels [M]
        integer values >= -1 or None."""
        pts = np.asarray(points_world, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ShapeError(f"scene cloud points: expected [M, 3], got {list(pts.shape)}")
        lab = None
        if labels is not None:
            raw = np.asarray(labels)
            if raw.shape != (len(pts),):
                raise ShapeError(
                    f"scene cloud labels: expected [{len(pts)}] (one per point), got {list(raw.shape)}"
                )
            if raw.dtype.kind not in "iuf" or (raw.dtype.kind == "f" and not np.all(np.isfinite(raw))):
                raise DataError(f"scene cloud labels must be integers, got dtype {raw.dtype}")
            if raw.dtype.kind == "f" and not np.all(raw == np.round(raw)):
                raise DataError("scene cloud labels must be integers; some are fractional")
            lab = raw.astype(np.int64)
            if len(lab) and lab.min() < ENVIRONMENT_LABEL:
                raise DataError(
                    f"scene cloud labels must be >= {ENVIRONMENT_LABEL} (-1 environment, 0 target, "
                    f"1.. other objects), got {int(lab.min())}"
                )
        keep = np.isfinite(pts).all(axis=1)
        pts = pts[keep]
        lab = None if lab is None else lab[keep]
        return cls(pts, lab)

    def target(self, label: int = TARGET_LABEL) -> np.ndarray:
        """[N, 3] the points labelled ``label``; `PerceptionError` for an unlabelled cloud or
        when there are none."""
        if self.labels is None:
            raise PerceptionError("the scene cloud has no labels; pass the target's cloud separately")
        pts = self.points_world[self.labels == label]
        if not len(pts):
            raise PerceptionError(f"the scene cloud has no point labelled {label} (the target)")
        return pts

    def rest(self, label: int = TARGET_LABEL) -> np.ndarray:
        """[M', 3] every point not labelled ``label``: the whole cloud when unlabelled."""
        if self.labels is None:
            return self.points_world
        return self.points_world[self.labels != label]


def _load_npz(p: Path) -> tuple[Any, Any]:
    with np.load(p, allow_pickle=False) as z:
        names = set(z.files)
        if "points" not in names or names - {"points", "labels"}:
            raise DataError(
                f"scene cloud {str(p)!r}: an .npz needs 'points' (and optionally 'labels'), "
                f"holds {sorted(names)}"
            )
        return z["points"], (z["labels"] if "labels" in names else None)


def read_scene_cloud(path: str | Path) -> SceneCloud:
    """The scene cloud of a file (see the module doc for the formats)."""
    p = Path(path)
    if not p.is_file():
        raise DataError(f"scene cloud file {str(p)!r} does not exist or is not a file")
    ext = p.suffix.lower()
    if ext not in SCENE_CLOUD_EXTENSIONS:
        raise DataError(
            f"scene cloud file {str(p)!r}: unsupported extension {p.suffix!r}; use one of "
            f"{', '.join(SCENE_CLOUD_EXTENSIONS)}"
        )
    if ext in (".ply", ".xyz", ".csv"):
        from fpte.pipeline.robot_files import read_cloud

        return SceneCloud.create(read_cloud(p))
    try:
        if ext == ".npz":
            pts, lab = _load_npz(p)
        else:
            arr = np.load(p, allow_pickle=False)
            if arr.ndim != 2 or arr.shape[1] not in (3, 4):
                raise ShapeError(f"scene cloud {str(p)!r}: expected [M, 3] or [M, 4], got {list(arr.shape)}")
            pts, lab = arr[:, :3], (arr[:, 3] if arr.shape[1] == 4 else None)
    except (ValueError, OSError) as exc:
        if isinstance(exc, ShapeError):
            raise
        raise DataError(f"cannot read scene cloud {str(p)!r} ({type(exc).__name__}: {exc})") from exc
    return SceneCloud.create(pts, lab)


def write_scene_cloud(
    path: str | Path, points_world: npt.ArrayLike, labels: npt.ArrayLike | None = None
) -> Path:
    """Write a scene cloud as ``.npz`` (``points`` float64, ``labels`` int64 when given) or
    ``.npy`` ([M, 3], or [M, 4] with the labels); returns the file."""
    p = Path(path)
    sc = SceneCloud.create(points_world, labels)
    if p.suffix.lower() == ".npz":
        arrays: dict[str, np.ndarray] = {"points": sc.points_world}
        if sc.labels is not None:
            arrays["labels"] = sc.labels
        np.savez(p, **arrays)  # type: ignore[arg-type]
    elif p.suffix.lower() == ".npy":
        out = sc.points_world if sc.labels is None else np.column_stack([sc.points_world, sc.labels])
        np.save(p, out)
    else:
        raise DataError(f"scene cloud file {str(p)!r}: write .npz or .npy, not {p.suffix!r}")
    return p

"""Replay a generated dataset: recompute stored scenes from their seeds, compare every field.

A job records its settings beside its shards (``generation.json``), and scene ``i`` is a
function of (job seed, i) alone, so an install that reproduces a dataset recomputes each of
its scenes exactly, down to the stored float32 bits. ``replay_dataset`` does that for a sample
of committed scenes and reports every field that differs. Use it after upgrading fpte, MuJoCo
or PyTorch, or after changing code that should only be faster, before appending to a job.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fpte.errors import DataError


@dataclass(frozen=True)
class FieldMismatch:
    """A stored field that the replay computed differently."""

    scene_id: int
    table: str  # "scenes" | "attempts"
    field: str
    n_rows: int  # rows (attempts) of the scene where it differs
    max_abs_diff: float  # over those rows (NaN for non-numeric fields)


@dataclass(frozen=True)
class ReplayReport:
    path: str
    scene_ids: tuple[int, ...]  # the scenes replayed
    n_attempts: int
    label_flips: int  # attempts whose label differs
    mismatches: tuple[FieldMismatch, ...]

    @property
    def exact(self) -> bool:
        """Every field of every replayed scene is bit-identical to the stored one."""
        return not self.mismatches

    def to_json(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "scene_ids": list(self.scene_ids),
            "n_attempts": self.n_attempts,
            "label_flips": self.label_flips,
            "exact": self.exact,
            "mismatches": [m.__dict__ for m in self.mismatches],
        }


def job_config(path: str | os.PathLike[str]) -> Any:
    """The :class:`GenerationConfig` a dataset directory was generated with (its
    ``generation.json``); ``n_scenes`` is not recorded and is set to 1."""
    from fpte.data.generate import JOB_FILE, config_from_json

    p = Path(path) / JOB_FILE
    try:
        d = json.loads(p.read_text())
    except FileNotFoundError as exc:
        raise DataError(f"{p} is missing: {path} was not written by `fpte datagen`") from exc
    except (OSError, ValueError) as exc:
        raise DataError(f"{p} is unreadable ({exc})") from exc
    try:
        return config_from_json(d)
    except (KeyError, TypeError) as exc:
        raise DataError(f"{p} does not describe a generation job ({exc})") from exc


def _stored_rows(path: Path, scene_ids: set[int]) -> dict[int, tuple[Any, dict[str, Any], dict[str, Any]]]:
    """scene id -> (shard reader, scene row, attempt rows) for the requested committed scenes."""
    from fpte.data.shards import ShardReader, list_shards

    out: dict[int, tuple[Any, dict[str, Any], dict[str, Any]]] = {}
    for sp in list_shards(path):
        r = ShardReader(sp)
        ids = r.scene_ids()
        for row in np.flatnonzero(np.isin(ids, list(scene_ids))).tolist():
            lo, hi = int(r.attempt_offsets[row]), int(r.attempt_offsets[row + 1])
            scene_row = r.read("scenes", start=row, stop=row + 1)
            out[int(ids[row])] = (r, scene_row, r.read("attempts", start=lo, stop=hi))
    return out


def _compare(sid: int, table: str, stored: dict[str, Any], fresh: dict[str, Any]) -> list[FieldMismatch]:
    bad = []
    for name, a in stored.items():
        b = fresh[name]
        a, b = np.asarray(a), np.asarray(b).astype(np.asarray(a).dtype)
        if a.shape != b.shape:
            bad.append(FieldMismatch(sid, table, name, len(a), float("nan")))
            continue
        diff = ~((a == b) | (np.isnan(a) & np.isnan(b)) if a.dtype.kind == "f" else (a == b))
        rows = diff.reshape(len(a), int(np.prod(a.shape[1:]))).any(axis=1)
        if rows.any():
            num = a.dtype.kind in "fiub"
            with np.errstate(invalid="ignore"):  # inf - inf where one side is not finite: NaN
                d = np.abs(a.astype(float) - b.astype(float))[rows].max() if num else float("nan")
            bad.append(FieldMismatch(sid, table, name, int(rows.sum()), float(d)))
    return bad


def replay_dataset(
    path: str | os.PathLike[str],
    scene_ids: list[int] | None = None,
    n_scenes: int = 4,
    seed: int = 0,
) -> ReplayReport:
    """Recompute ``scene_ids`` (default: ``n_scenes`` committed scenes drawn with ``seed``) of the
    dataset at ``path`` with this install and compare them field by field with the stored rows."""
    from fpte.data.generate import SceneGenerator, completed_scene_ids
    from fpte.data.schema import attempt_columns, scene_columns

    p = Path(path)
    cfg = job_config(p)
    done = completed_scene_ids(p)
    if scene_ids is None:
        if n_scenes < 1:
            raise DataError(f"n_scenes must be >= 1, got {n_scenes}")
        pool = np.array(sorted(done), dtype=np.int64)
        if not len(pool):
            raise DataError(f"{p} holds no committed scene to replay")
        pick = np.random.default_rng(seed).choice(len(pool), min(n_scenes, len(pool)), replace=False)
        ids = sorted(int(i) for i in pool[pick])
    else:
        ids = sorted(set(int(i) for i in scene_ids))
        missing = [i for i in ids if i not in done]
        if missing:
            raise DataError(f"{p}: scenes {missing[:10]} are not committed; nothing to replay them against")
    stored = _stored_rows(p, set(ids))
    gen = SceneGenerator(cfg)
    mismatches: list[FieldMismatch] = []
    flips = n_att = 0
    for sid in ids:
        reader, s_row, a_rows = stored[sid]
        scene, attempts, _ = gen.run(sid)
        meta = reader.meta
        names = reader.object_names
        obj = names.index(scene.object_name) if scene.object_name in names else -1
        s_new = scene_columns(scene, meta, obj, len(attempts))
        planners = reader.planner_names
        pl = [planners.index(a.planner) if a.planner in planners else -1 for a in attempts]
        a_new = attempt_columns(attempts, meta, pl)
        mismatches += _compare(sid, "scenes", s_row, s_new)
        mismatches += _compare(sid, "attempts", a_rows, a_new)
        if len(a_rows["label"]) == len(a_new["label"]):
            flips += int(np.sum(np.asarray(a_rows["label"]) != np.asarray(a_new["label"])))
        n_att += len(attempts)
    return ReplayReport(str(p), tuple(ids), n_att, flips, tuple(mismatches))

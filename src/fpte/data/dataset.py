"""Reading a dataset of shards: integrity, statistics, and torch datasets for training.

:func:`open_dataset` opens every shard of a directory, checks it (cheaply) and checks that the
shards belong together. :class:`GraspDataset` (map-style, in memory) and
:class:`GraspIterableDataset` (streams shard by shard in blocks, split across DataLoader
workers) return per attempt ``(bps [P], grasp [9 + 2H], label)``, all float32.

The grasp vector follows :meth:`fpte.grasp.Grasps.to_vector`: palm position (3), 6D rotation
(first two columns of ``R``, column after column), ``theta_p`` (H), ``theta_g`` (H). With
``grasp="result"`` (default; FPTE evaluates the grasp at the terminal configuration) it is built
from ``result_T_object_hand``, ``result_theta_pre`` and ``target_theta_grasp``; with
``grasp="target"`` from the three target fields.

Size: over 500 lines because reading, integrity checks, statistics and the torch views of one
dataset share the reader's index arrays.
"""

from __future__ import annotations

import json
import os
import re
import warnings
from collections.abc import Collection, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
import torch
from torch.utils.data import Dataset, IterableDataset, get_worker_info

from fpte.data.schema import SCHEMA_VERSION, AttemptRecord, DatasetMeta, SceneRecord
from fpte.data.shards import ShardReader, list_shards
from fpte.errors import ConfigError, DataError

__all__ = [
    "DatasetInfo",
    "DatasetReader",
    "GraspDataset",
    "GraspIterableDataset",
    "GraspSample",
    "ObjectStats",
    "grasp_vectors",
    "open_dataset",
]

GraspChoice = Literal["result", "target"]
_GRASP_FIELDS: dict[str, tuple[str, str, str]] = {
    "result": ("result_T_object_hand", "result_theta_pre", "target_theta_grasp"),
    "target": ("target_T_object_hand", "target_theta_pre", "target_theta_grasp"),
}


def grasp_vectors(Ts_object_hand: np.ndarray, thetas_pre: np.ndarray, thetas_grasp: np.ndarray) -> np.ndarray:
    """``[A, 9 + 2H]`` float32 in the layout of ``Grasps.to_vector`` (no rigidity check)."""
    T = np.asarray(Ts_object_hand)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise DataError(f"Ts_object_hand: expected shape (A, 4, 4), got {T.shape}")
    parts = [T[:, :3, 3], T[:, :3, 0], T[:, :3, 1], thetas_pre, thetas_grasp]
    return np.concatenate(parts, axis=1).astype(np.float32)


@dataclass(frozen=True)
class ObjectStats:
    """Counts for one object."""

    scenes: int
    attempts: int
    positives: int
    positive_rate: float  # positives / attempts; 0.0 where there are no attempts


@dataclass(frozen=True)
class DatasetInfo:
    """Summary of a dataset (``to_json`` for reports)."""

    path: str
    schema_version: int
    fpte_versions: list[str]
    meta: dict[str, Any]
    shards: int
    scenes: int
    attempts: int
    positives: int
    positive_rate: float
    per_object: dict[str, ObjectStats] = field(default_factory=dict)
    per_planner: dict[str, ObjectStats] = field(default_factory=dict)
    # object split (train / val / test, 'mesh' for objects outside the library) and family
    per_split: dict[str, ObjectStats] = field(default_factory=dict)
    per_family: dict[str, ObjectStats] = field(default_factory=dict)
    # where the targets came from (`fpte.data.schema.PROPOSAL_SOURCES`): heuristic, learned,
    # decision; scenes counts those with at least one attempt of the source
    per_source: dict[str, ObjectStats] = field(default_factory=dict)
    # scene field -> [min, max] over the stored scenes (randomization parameters, schema v2)
    randomization_observed: dict[str, list[float]] = field(default_factory=dict)
    # the job's randomization ranges from generation.json (empty if the directory has none)
    randomization_config: dict[str, Any] = field(default_factory=dict)

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(asdict(self), indent=indent, sort_keys=False)


def object_family(name: str) -> str:
    """The family of a library object name: ``mug_03`` -> ``mug``, ``box_v02`` -> ``box``."""
    return re.sub(r"_v?\d+$", "", name)


def _split_of(name: str) -> str:
    from fpte.errors import SceneError
    from fpte.scene.objects import object_split

    try:
        return str(object_split(name))
    except SceneError:
        return "mesh"


def _rate(pos: int, n: int) -> float:
    return float(pos) / n if n else 0.0


class DatasetReader:
    """All committed data of a dataset directory. Build with :func:`open_dataset`.

    ``object_names`` / ``planner_names`` are the sorted union of the shards' name lists;
    :meth:`scenes` and :meth:`attempts` return ``object_id`` / ``planner_id`` as indices into
    these global lists.
    """

    def __init__(self, path: Path, shards: Sequence[ShardReader], bad_shards: Sequence[str]):
        self.path = path
        self.shards: tuple[ShardReader, ...] = tuple(shards)
        self.bad_shards: tuple[str, ...] = tuple(bad_shards)
        """Messages for shards skipped by ``open_dataset(..., skip_corrupt=True)``."""
        if not self.shards:
            raise DataError(f"{path}: no readable shards (shard-XXXX.zarr)")
        self.meta: DatasetMeta = self.shards[0].meta
        for s in self.shards[1:]:
            diff = self.meta.differences(s.meta)
            if diff:
                raise DataError(
                    f"{s.path}: metadata differs from {self.shards[0].path} ({'; '.join(diff)}); "
                    "shards of one dataset must share it"
                )
        self.object_names: tuple[str, ...] = tuple(sorted({n for s in self.shards for n in s.object_names}))
        self.planner_names: tuple[str, ...] = tuple(sorted({n for s in self.shards for n in s.planner_names}))
        ids = [s.scene_ids() for s in self.shards]
        all_ids = np.concatenate(ids) if ids else np.zeros(0, np.int64)
        uniq, counts = np.unique(all_ids, return_counts=True)
        if np.any(counts > 1):
            dup = uniq[counts > 1][:5].tolist()
            where = [str(s.path.name) for s, i in zip(self.shards, ids, strict=True) if np.isin(dup, i).any()]
            raise DataError(f"{path}: scene ids {dup} appear more than once (shards {where})")

    @property
    def n_scenes(self) -> int:
        return sum(s.n_scenes for s in self.shards)

    @property
    def n_attempts(self) -> int:
        return sum(s.n_attempts for s in self.shards)

    def _remap(self, shard: ShardReader, table: str) -> np.ndarray:
        local, glob = (
            (shard.object_names, self.object_names)
            if table == "scenes"
            else (shard.planner_names, self.planner_names)
        )
        return np.array([glob.index(n) for n in local], dtype=np.int32)

    def scenes(self, fields: Collection[str] | None = None) -> dict[str, np.ndarray]:
        """Committed scene rows of all shards, concatenated in shard order."""
        return self._table("scenes", fields)

    def attempts(self, fields: Collection[str] | None = None) -> dict[str, np.ndarray]:
        """Committed attempt rows of all shards, concatenated in shard order.

        The extra field ``"scene_row"`` (if asked for, or by default) is the row of the attempt's
        scene in :meth:`scenes`.
        """
        out = self._table("attempts", None if fields is None else [f for f in fields if f != "scene_row"])
        if fields is None or "scene_row" in fields:
            rows, base = [], 0
            for s in self.shards:
                rows.append(np.repeat(np.arange(s.n_scenes) + base, np.diff(s.attempt_offsets)))
                base += s.n_scenes
            out["scene_row"] = np.concatenate(rows).astype(np.int64)
        return out

    def _table(self, table: str, fields: Collection[str] | None) -> dict[str, np.ndarray]:
        parts = [s.read(table, fields) for s in self.shards]
        id_field = "object_id" if table == "scenes" else "planner_id"
        for s, part in zip(self.shards, parts, strict=True):
            if id_field in part and len(part[id_field]):
                part[id_field] = self._remap(s, table)[part[id_field]]
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}

    def records(self) -> Iterator[tuple[SceneRecord, list[AttemptRecord]]]:
        """Every committed scene with its attempts, shard by shard."""
        for s in self.shards:
            yield from s.records()

    def verify(self) -> None:
        """Decode every committed chunk of every shard and check consistency (:class:`DataError`)."""
        for s in self.shards:
            s.verify()

    def info(self) -> DatasetInfo:
        """Counts of scenes, attempts, positives, overall and per object and planner."""
        sc = self.scenes(["object_id"])
        at = self.attempts(["label", "planner_id", "scene_row"])
        obj_of_attempt = sc["object_id"][at["scene_row"]]
        label = at["label"].astype(bool)
        n_obj = len(self.object_names)
        n_sc = np.bincount(sc["object_id"], minlength=n_obj)
        n_at = np.bincount(obj_of_attempt, minlength=n_obj)
        n_pos = np.bincount(obj_of_attempt[label], minlength=n_obj)
        per_object = {
            name: ObjectStats(int(n_sc[i]), int(n_at[i]), int(n_pos[i]), _rate(n_pos[i], n_at[i]))
            for i, name in enumerate(self.object_names)
        }
        n_pl = len(self.planner_names)
        pa = np.bincount(at["planner_id"], minlength=n_pl)
        pp = np.bincount(at["planner_id"][label], minlength=n_pl)
        scenes_pl = [len(np.unique(at["scene_row"][at["planner_id"] == i])) for i in range(n_pl)]
        per_planner = {
            name: ObjectStats(scenes_pl[i], int(pa[i]), int(pp[i]), _rate(pp[i], pa[i]))
            for i, name in enumerate(self.planner_names)
        }
        per_source = self._per_source(at["scene_row"], label)
        pos = int(label.sum())
        groups: dict[str, dict[str, ObjectStats]] = {"split": {}, "family": {}}
        for kind, key_of in (("split", _split_of), ("family", object_family)):
            acc: dict[str, list[int]] = {}
            for name, st in per_object.items():
                a = acc.setdefault(key_of(name), [0, 0, 0])
                a[0] += st.scenes
                a[1] += st.attempts
                a[2] += st.positives
            groups[kind] = {
                k: ObjectStats(v[0], v[1], v[2], _rate(v[2], v[1])) for k, v in sorted(acc.items())
            }
        rand_fields = ("object_mass", "object_friction", "table_friction", "depth_noise_std", "point_dropout")
        rs = self.scenes(list(rand_fields))
        observed = {k: [float(np.min(rs[k])), float(np.max(rs[k]))] for k in rand_fields if len(rs[k])}
        job: dict[str, Any] = {}
        try:
            job = dict(json.loads((self.path / "generation.json").read_text()).get("randomization", {}))
        except (OSError, ValueError):
            pass
        return DatasetInfo(
            path=str(self.path),
            schema_version=SCHEMA_VERSION,
            fpte_versions=sorted({s.fpte_version for s in self.shards}),
            meta=self.meta.to_attrs(),
            shards=len(self.shards),
            per_split=groups["split"],
            per_family=groups["family"],
            per_source=per_source,
            randomization_observed=observed,
            randomization_config=job,
            scenes=self.n_scenes,
            attempts=self.n_attempts,
            positives=pos,
            positive_rate=_rate(pos, self.n_attempts),
            per_object=per_object,
            per_planner=per_planner,
        )

    def _per_source(self, scene_row: np.ndarray, label: np.ndarray) -> dict[str, ObjectStats]:
        from fpte.data.schema import PROPOSAL_SOURCES

        src = self.attempts(["proposal_source"])["proposal_source"].astype(np.int64)
        out = {}
        for i, name in enumerate(PROPOSAL_SOURCES):
            m = src == i
            if m.any():
                n, p = int(m.sum()), int(label[m].sum())
                out[name] = ObjectStats(len(np.unique(scene_row[m])), n, p, _rate(p, n))
        return out

    def split_scene_ids(
        self, val_fraction: float, seed: int = 0, by: Literal["scene", "object"] = "scene"
    ) -> tuple[set[int], set[int]]:
        """Deterministic ``(train, val)`` scene-id sets; ``by="object"`` keeps objects apart."""
        if not 0.0 <= val_fraction <= 1.0:
            raise ConfigError(f"val_fraction must be in [0, 1], got {val_fraction}")
        sc = self.scenes(["scene_id", "object_id"])
        rng = np.random.default_rng(seed)
        if by == "scene":
            ids = np.sort(sc["scene_id"])
            n_val = int(round(val_fraction * len(ids)))
            val = set(rng.permutation(ids)[:n_val].tolist())
        elif by == "object":
            objs = rng.permutation(len(self.object_names))
            val_objs = objs[: int(round(val_fraction * len(objs)))]
            val = set(sc["scene_id"][np.isin(sc["object_id"], val_objs)].tolist())
        else:
            raise ConfigError(f"by must be 'scene' or 'object', got {by!r}")
        return set(sc["scene_id"].tolist()) - val, val


def open_dataset(path: str | os.PathLike[str], *, skip_corrupt: bool = False) -> DatasetReader:
    """Open and check every shard of ``path`` (cheap checks; :meth:`DatasetReader.verify` decodes).

    Raises :class:`DataError` naming the shard if one is corrupt (or, with ``skip_corrupt``,
    warns and leaves it out; the messages are in ``reader.bad_shards``), if the shards' metadata
    differ, or if a scene id appears twice; :class:`SchemaVersionError` for another schema
    version (never skipped).
    """
    p = Path(path)
    paths = list_shards(p)
    if not paths:
        raise DataError(f"{p}: no shards (shard-XXXX.zarr); is this a dataset directory?")
    shards, bad = [], []
    for sp in paths:
        try:
            shards.append(ShardReader(sp))
        except DataError as exc:
            if not skip_corrupt or type(exc).__name__ == "SchemaVersionError":
                raise
            warnings.warn(f"skipping corrupt shard: {exc}", stacklevel=2)
            bad.append(str(exc))
    return DatasetReader(p, shards, bad)


class GraspSample(NamedTuple):
    """One attempt for training: ``bps [P]``, ``grasp [9 + 2H]``, ``label []``, all float32."""

    bps: torch.Tensor
    grasp: torch.Tensor
    label: torch.Tensor


def _check_choice(grasp: str) -> tuple[str, str, str]:
    if grasp not in _GRASP_FIELDS:
        raise ConfigError(f"grasp must be 'result' or 'target', got {grasp!r}")
    return _GRASP_FIELDS[grasp]


def _check_objects(reader: DatasetReader, objects: Collection[str] | None) -> None:
    if objects is None:
        return
    if isinstance(objects, str):
        raise ConfigError(f"objects must be a collection of names, got the str {objects!r}")
    unknown = sorted(set(objects) - set(reader.object_names))
    if unknown:
        raise ConfigError(f"objects {unknown} are not in the dataset {reader.path}")


def _scene_mask(
    scene_ids: np.ndarray,
    object_names_of_scene: Sequence[str],
    objects: Collection[str] | None,
    ids: Collection[int] | None,
) -> np.ndarray:
    keep = np.ones(len(scene_ids), dtype=bool)
    if objects is not None:
        keep &= np.isin(np.asarray(object_names_of_scene, dtype=object), list(objects))
    if ids is not None:
        keep &= np.isin(scene_ids, np.fromiter(ids, dtype=np.int64, count=len(ids)))
    return keep


class GraspDataset(Dataset[GraspSample]):
    """Map-style dataset of attempts, held in memory (float32 grasps, labels, used scenes' BPS).

    Args:
        path: the dataset directory.
        grasp: ``"result"`` (default) or ``"target"``: which grasp the vector describes.
        objects: keep only scenes of these objects (by name); ``None`` keeps all.
        scene_ids: keep only these scenes (e.g. one side of ``split_scene_ids``).
        skip_corrupt: passed to :func:`open_dataset`.
        drop_unintended_contact: the paper's filter: leave out attempts whose robot touched the
            object on the way to the pre-grasp (``unintended_contact``); their label says more
            about the approach than about the grasp.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        grasp: GraspChoice = "result",
        objects: Collection[str] | None = None,
        scene_ids: Collection[int] | None = None,
        skip_corrupt: bool = False,
        drop_unintended_contact: bool = False,
    ) -> None:
        names = _check_choice(grasp)
        self.reader = open_dataset(path, skip_corrupt=skip_corrupt)
        _check_objects(self.reader, objects)
        sc = self.reader.scenes(["scene_id", "object_id"])
        obj_names = [self.reader.object_names[i] for i in sc["object_id"]]
        keep_scene = _scene_mask(sc["scene_id"], obj_names, objects, scene_ids)
        at = self.reader.attempts([*names, "label", "scene_row", "unintended_contact"])
        keep = keep_scene[at["scene_row"]]
        if drop_unintended_contact:
            keep = keep & ~at["unintended_contact"]
            keep_scene = keep_scene & np.isin(np.arange(len(keep_scene)), at["scene_row"][keep])
        used = np.flatnonzero(keep_scene)
        new_row = np.full(len(keep_scene), -1, dtype=np.int64)
        new_row[used] = np.arange(len(used))
        bps_parts, base = [], 0
        for s in self.reader.shards:
            local = used[(used >= base) & (used < base + s.n_scenes)] - base
            if len(local):
                bps = s.read("scenes", ["bps"])["bps"]
                bps_parts.append(bps[local])
            base += s.n_scenes
        P = self.reader.meta.bps.n_points
        self.bps = torch.from_numpy(np.concatenate(bps_parts) if bps_parts else np.zeros((0, P), np.float32))
        """``[S_used, P]`` BPS of the kept scenes."""
        self.kept_scene_rows = torch.from_numpy(used.astype(np.int64))
        """``[S_used]`` each kept scene's row among all the dataset's scenes (shard order), the
        row of :meth:`DatasetReader.scenes`."""
        self.scene_row = torch.from_numpy(new_row[at["scene_row"][keep]])
        """``[A]`` row of each attempt's scene in :attr:`bps`."""
        self.grasps = torch.from_numpy(
            grasp_vectors(at[names[0]][keep], at[names[1]][keep], at[names[2]][keep])
        )
        """``[A, 9 + 2H]`` grasp vectors."""
        self.labels = torch.from_numpy(at["label"][keep].astype(np.float32))
        """``[A]`` labels, 1.0 = success."""

    def __len__(self) -> int:
        return int(self.labels.shape[0])

    def __getitem__(self, index: int) -> GraspSample:
        i = int(index)
        if not -len(self) <= i < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} attempts")
        return GraspSample(self.bps[self.scene_row[i]], self.grasps[i], self.labels[i])


class GraspIterableDataset(IterableDataset[GraspSample]):
    """Streams attempts shard by shard in blocks of ``block_size`` rows.

    Blocks are dealt round-robin to DataLoader workers (each attempt is yielded by exactly one
    worker per epoch); a worker reads a block's attempt rows and the BPS rows of the scenes it
    touches, so memory stays at one block. With ``shuffle``, the block order and the order
    inside each block are permuted from ``(seed, epoch)``; call :meth:`set_epoch` each epoch
    (with ``persistent_workers=True`` the workers keep the epoch they were started with).

    Args:
        path, grasp, objects, scene_ids, skip_corrupt: as :class:`GraspDataset`.
        block_size: attempt rows per block (default: the shards' attempt chunk length).
        shuffle: permute blocks and rows within blocks.
        seed: base seed for the shuffle.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        grasp: GraspChoice = "result",
        objects: Collection[str] | None = None,
        scene_ids: Collection[int] | None = None,
        block_size: int | None = None,
        shuffle: bool = False,
        seed: int = 0,
        skip_corrupt: bool = False,
    ) -> None:
        self._names = _check_choice(grasp)
        self.path = Path(path)
        reader = open_dataset(path, skip_corrupt=skip_corrupt)
        _check_objects(reader, objects)
        if block_size is not None and (
            isinstance(block_size, bool) or not isinstance(block_size, int) or block_size < 1
        ):
            raise ConfigError(f"block_size must be an int >= 1, got {block_size!r}")
        self._shard_paths = [s.path for s in reader.shards]
        self._objects = None if objects is None else frozenset(objects)
        self._scene_ids = None if scene_ids is None else frozenset(int(i) for i in scene_ids)
        self.shuffle = bool(shuffle)
        self.seed = int(seed)
        self.epoch = 0
        self._blocks: list[tuple[int, int, int]] = []
        n = 0
        for k, s in enumerate(reader.shards):
            bs = block_size or s.chunk_rows("attempts")
            self._blocks += [(k, a, min(a + bs, s.n_attempts)) for a in range(0, s.n_attempts, bs)]
            sc = s.read("scenes", ["scene_id", "object_id"])
            keep = _scene_mask(
                sc["scene_id"],
                [s.object_names[i] for i in sc["object_id"]],
                self._objects,
                self._scene_ids,
            )
            n += int(np.diff(s.attempt_offsets)[keep].sum())
        self._len = n
        self._readers: dict[int, ShardReader] = {}

    def __len__(self) -> int:
        """Attempts per epoch (all workers together)."""
        return self._len

    def set_epoch(self, epoch: int) -> None:
        """Choose the shuffle of the next iteration."""
        self.epoch = int(epoch)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_readers"] = {}  # zarr handles are reopened in each worker
        return state

    def _reader(self, k: int) -> ShardReader:
        if k not in self._readers:
            self._readers = {k: ShardReader(self._shard_paths[k])}  # one open shard at a time
        return self._readers[k]

    def __iter__(self) -> Iterator[GraspSample]:
        info = get_worker_info()
        wid, nw = (0, 1) if info is None else (info.id, info.num_workers)
        rng = np.random.default_rng([self.seed, self.epoch])
        order = rng.permutation(len(self._blocks)) if self.shuffle else np.arange(len(self._blocks))
        mine = [self._blocks[i] for i in order[wid::nw]]
        for j, (k, a0, a1) in enumerate(mine):
            yield from self._block(k, a0, a1, np.random.default_rng([self.seed, self.epoch, j, wid]))

    def _block(self, k: int, a0: int, a1: int, rng: np.random.Generator) -> Iterator[GraspSample]:
        s = self._reader(k)
        off = s.attempt_offsets
        # scene rows whose attempts intersect [a0, a1)
        r0 = int(np.searchsorted(off, a0, side="right")) - 1
        r1 = int(np.searchsorted(off, a1, side="left"))
        sc = s.read("scenes", ["scene_id", "object_id", "bps"], r0, r1)
        at = s.read("attempts", [*self._names, "label"], a0, a1)
        scene_row = np.repeat(np.arange(r1 - r0), np.diff(np.clip(off[r0 : r1 + 1], a0, a1)))
        keep_scene = _scene_mask(
            sc["scene_id"],
            [s.object_names[i] for i in sc["object_id"]],
            self._objects,
            self._scene_ids,
        )
        rows = np.flatnonzero(keep_scene[scene_row])
        if self.shuffle:
            rows = rng.permutation(rows)
        g = torch.from_numpy(grasp_vectors(*(at[n] for n in self._names)))
        bps = torch.from_numpy(sc["bps"])
        lab = torch.from_numpy(at["label"].astype(np.float32))
        sr = torch.from_numpy(scene_row)
        for i in rows.tolist():
            yield GraspSample(bps[sr[i]], g[i], lab[i])

"""Shards: one zarr v3 group per generation worker, appended to scene by scene, resumable.

A dataset is a directory of shards ``shard-0000.zarr``, ``shard-0001.zarr``, ... Each shard is
written by exactly one :class:`ShardWriter` at a time (an ``fcntl`` lock on
``.shard-XXXX.lock`` beside it enforces this; the lock dies with its process).

Commit protocol (why a SIGKILL loses nothing committed and duplicates nothing):

1. rows of a scene's attempts and of the scene itself are written at the positions just past the
   committed counts (arrays are grown in large steps, so their length is a *capacity*);
2. then the group attributes ``committed_scenes`` / ``committed_attempts`` (and the name lists
   that the new rows index) are updated in one write of the group's ``zarr.json``, which zarr's
   local store does atomically (write to a temporary file, then rename).

Readers and a resuming writer use only rows below the committed counts; rows beyond them are
leftovers of an interrupted write and are overwritten by the next append. :meth:`ShardWriter.close`
trims the arrays to the committed length.

Size: over 500 lines because the shard writer and reader must agree on the commit protocol
(resume, SIGKILL safety), so they live together.
"""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import math
import os
import re
import shutil
import uuid
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import zarr
import zarr.codecs
import zarr.storage
from zarr.core.array_spec import ArrayConfigParams
from zarr.core.sync import sync as _zarr_sync

from fpte.data.schema import (
    ATTEMPT_FIELDS,
    SCENE_FIELDS,
    SCHEMA_VERSION,
    AttemptRecord,
    DatasetMeta,
    Field,
    SceneRecord,
    attempt_columns,
    attempt_from_row,
    scene_columns,
    scene_from_row,
)
from fpte.errors import DataError, FpteError, SchemaVersionError

__all__ = [
    "ShardReader",
    "ShardWriter",
    "list_shards",
    "shard_path",
]

_SHARD_RE = re.compile(r"^shard-(\d{4,})\.zarr$")
_TABLES: dict[str, tuple[Field, ...]] = {"scenes": SCENE_FIELDS, "attempts": ATTEMPT_FIELDS}
_COMMITTED = {"scenes": "committed_scenes", "attempts": "committed_attempts"}
_CHUNK_BYTES = 1 << 18  # ~256 KiB uncompressed per chunk
_MAX_CHUNK_ROWS = 4096
_GROW_ROWS = {"scenes": 1024, "attempts": 16384}  # capacity steps (metadata writes are rare)
_ZSTD_LEVEL = 3
_ARRAY_CONFIG: ArrayConfigParams = {"write_empty_chunks": True, "order": "C"}  # every committed chunk exists


def shard_path(dataset_dir: str | os.PathLike[str], shard_index: int) -> Path:
    """``dataset_dir / f"shard-{shard_index:04d}.zarr"``."""
    return Path(dataset_dir) / f"shard-{shard_index:04d}.zarr"


def list_shards(dataset_dir: str | os.PathLike[str]) -> list[Path]:
    """Shard directories of a dataset, sorted by index (temporary and other entries ignored)."""
    d = Path(dataset_dir)
    if not d.is_dir():
        raise DataError(f"dataset directory {d} does not exist or is not a directory")
    found = []
    for p in d.iterdir():
        m = _SHARD_RE.match(p.name)
        if m and p.is_dir():
            found.append((int(m.group(1)), p))
    return [p for _, p in sorted(found)]


def verify_before_resume(dataset_dir: str | os.PathLike[str]) -> None:
    """Every shard of a dataset about to be resumed decodes (every chunk of its committed rows)
    and is consistent; else `DataError` naming the shard with a repair hint, nothing written."""
    d = Path(dataset_dir)
    if not d.is_dir():
        return
    for p in list_shards(d):
        _verify_for_resume(p)


def _verify_for_resume(p: Path) -> None:
    try:
        ShardReader(p).verify()
    except SchemaVersionError:
        raise
    except DataError as exc:
        raise DataError(
            f"cannot resume: shard {p.name} is damaged ({' '.join(str(exc).split())[:300]}); nothing "
            f"was written. Repair: move {p} out of {p.parent} (its scenes are generated again on "
            "resume), or read the dataset as it is with open_dataset(..., skip_corrupt=True)"
        ) from exc


def _gather(coros: Sequence[Any]) -> list[Any]:
    """Run zarr coroutines concurrently on zarr's IO loop (one sync call for many arrays)."""

    async def _all() -> list[Any]:
        return list(await asyncio.gather(*coros))

    return list(_zarr_sync(_all()))


def _chunk_rows(row_shape: tuple[int, ...], itemsize: int) -> int:
    row_bytes = max(1, int(np.prod(row_shape, dtype=np.int64)) * itemsize)
    rows = max(1, _CHUNK_BYTES // row_bytes)
    return int(min(_MAX_CHUNK_ROWS, 1 << (rows.bit_length() - 1)))


def _meta_attrs(meta: DatasetMeta, shard_index: int) -> dict[str, Any]:
    from fpte import __version__

    return {
        "schema_version": SCHEMA_VERSION,
        "fpte_version": __version__,
        "shard_index": int(shard_index),
        **meta.to_attrs(),
        "committed_scenes": 0,
        "committed_attempts": 0,
        "object_names": [],
        "planner_names": [],
    }


@dataclass(frozen=True)
class _State:
    """What a shard's attributes say, after checking."""

    meta: DatasetMeta
    fpte_version: str
    shard_index: int
    n_scenes: int
    n_attempts: int
    object_names: tuple[str, ...]
    planner_names: tuple[str, ...]


def _read_state(path: Path, attrs: Mapping[str, Any]) -> _State:
    if "schema_version" not in attrs:
        raise DataError(f"{path}: no 'schema_version' attribute; not an fpte shard")
    version = attrs["schema_version"]
    if version != SCHEMA_VERSION:
        if version == 1:
            raise SchemaVersionError(
                f"{path}: schema version 1 (labels from the physics before issue 12: 1.5 N m "
                "fingers, no disturbance, palm-only holds counted), but this fpte reads version "
                f"{SCHEMA_VERSION}; regenerate the data with `fpte datagen` (docs/datagen.md) "
                "or read it with the fpte version that wrote it"
            )
        if version == 2:
            raise SchemaVersionError(
                f"{path}: schema version 2 (labels v2, only two camera parameters per scene, no "
                f"proposal sources or scores), but this fpte reads version {SCHEMA_VERSION}; read "
                "it with fpte 0.20 (`git checkout v0.20.0`) or regenerate the data with `fpte datagen`"
            )
        raise SchemaVersionError(
            f"{path}: schema version {version!r}, but this fpte reads version {SCHEMA_VERSION}; "
            "use the fpte version that wrote it (attribute 'fpte_version': "
            f"{attrs.get('fpte_version')!r}) or regenerate the data"
        )
    meta = DatasetMeta.from_attrs(attrs, where=str(path))
    counts = []
    for key in ("committed_scenes", "committed_attempts", "shard_index"):
        v = attrs.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise DataError(f"{path}: attribute {key!r} must be an int >= 0, got {v!r}")
        counts.append(v)
    names = []
    for key in ("object_names", "planner_names"):
        v = attrs.get(key)
        if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
            raise DataError(f"{path}: attribute {key!r} must be a list of str, got {v!r}")
        if len(set(v)) != len(v):
            raise DataError(f"{path}: attribute {key!r} has duplicate names")
        names.append(tuple(v))
    return _State(
        meta=meta,
        fpte_version=str(attrs.get("fpte_version", "?")),
        shard_index=counts[2],
        n_scenes=counts[0],
        n_attempts=counts[1],
        object_names=names[0],
        planner_names=names[1],
    )


def _open_group(path: Path, read_only: bool) -> zarr.Group:
    try:
        store = zarr.storage.LocalStore(path, read_only=read_only)
        return zarr.open_group(store=store, mode="r" if read_only else "r+", zarr_format=3)
    except FpteError:
        raise
    except Exception as exc:
        raise DataError(f"{path}: cannot open the shard's zarr group ({exc!r})") from exc


def _open_arrays(
    path: Path, group: zarr.Group, state: _State, writable: bool
) -> dict[str, dict[str, zarr.Array]]:
    """Open and check every array of both tables (dtype, row shape, length, committed chunks)."""
    dims = state.meta.dims
    out: dict[str, dict[str, zarr.Array]] = {}
    for table, fields in _TABLES.items():
        n = state.n_scenes if table == "scenes" else state.n_attempts
        arrays: dict[str, zarr.Array] = {}
        for f in fields:
            where = f"{path}: array {table}/{f.name}"
            try:
                arr = group[f"{table}/{f.name}"]
            except Exception as exc:
                raise DataError(f"{where} is missing or unreadable ({exc!r})") from exc
            if not isinstance(arr, zarr.Array):
                raise DataError(f"{where} is not an array")
            if writable:
                arr = arr.with_config(_ARRAY_CONFIG)
            want = f.row_shape(dims)
            if arr.dtype != np.dtype(f.dtype) or tuple(arr.shape[1:]) != want:
                raise DataError(
                    f"{where} has dtype {arr.dtype} rows {tuple(arr.shape[1:])}, "
                    f"expected {f.dtype} rows {want}"
                )
            if arr.shape[0] < n:
                raise DataError(
                    f"{where} has {arr.shape[0]} rows but {n} are committed; the shard is corrupt"
                )
            _check_chunks(path / table / f.name, arr, n, where)
            arrays[f.name] = arr
        out[table] = arrays
    return out


def _check_chunks(array_dir: Path, arr: zarr.Array, n_rows: int, where: str) -> None:
    """Every chunk that holds a committed row must exist (zarr reads a missing one as zeros)."""
    rows = int(arr.chunks[0])
    tail = (0,) * (arr.ndim - 1)
    metadata = arr.metadata
    for i in range(math.ceil(n_rows / rows)):
        key = metadata.encode_chunk_key((i, *tail))  # type: ignore[union-attr]
        if not (array_dir / key).is_file():
            raise DataError(
                f"{where}: chunk {key!r} (rows {i * rows}..{min(n_rows, (i + 1) * rows) - 1}) "
                "is missing; the shard is corrupt"
            )


class ShardReader:
    """Read-only view of one shard's committed rows; checks the shard when opened.

    Raises :class:`DataError` (naming the shard) if it is missing or corrupt and
    :class:`SchemaVersionError` if it was written with another schema version.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        if not (self.path / "zarr.json").is_file():
            raise DataError(f"{self.path}: not a shard (no zarr.json)")
        group = _open_group(self.path, read_only=True)
        try:
            attrs = dict(group.attrs)
        except Exception as exc:
            raise DataError(f"{self.path}: unreadable attributes ({exc!r})") from exc
        self._state = _read_state(self.path, attrs)
        self._arrays = _open_arrays(self.path, group, self._state, writable=False)
        counts = self._read("scenes", "n_attempts", 0, self.n_scenes).astype(np.int64)
        if int(counts.sum()) != self.n_attempts or np.any(counts < 0):
            raise DataError(
                f"{self.path}: scenes' n_attempts sum to {int(counts.sum())} but "
                f"{self.n_attempts} attempts are committed; the shard is corrupt"
            )
        self.attempt_offsets: np.ndarray = np.concatenate([[0], np.cumsum(counts)])
        """``[S + 1]``: attempts of scene row ``i`` are rows ``offsets[i]:offsets[i+1]``."""

    @property
    def meta(self) -> DatasetMeta:
        return self._state.meta

    @property
    def fpte_version(self) -> str:
        """The fpte version that created the shard."""
        return self._state.fpte_version

    @property
    def shard_index(self) -> int:
        return self._state.shard_index

    @property
    def n_scenes(self) -> int:
        """Committed scene rows."""
        return self._state.n_scenes

    @property
    def n_attempts(self) -> int:
        """Committed attempt rows."""
        return self._state.n_attempts

    @property
    def object_names(self) -> tuple[str, ...]:
        """Names that ``scenes/object_id`` indexes."""
        return self._state.object_names

    @property
    def planner_names(self) -> tuple[str, ...]:
        """Names that ``attempts/planner_id`` indexes."""
        return self._state.planner_names

    def chunk_rows(self, table: str) -> int:
        """Row-chunk length of the table's widest array (a good block size for streaming)."""
        return min(int(a.chunks[0]) for a in self._arrays[table].values())

    def _read(self, table: str, name: str, start: int, stop: int) -> np.ndarray:
        arr = self._arrays[table][name]
        try:
            return np.asarray(arr[start:stop])
        except Exception as exc:
            raise DataError(
                f"{self.path}: cannot read {table}/{name} rows {start}..{stop} ({exc!r}); "
                "the shard is corrupt"
            ) from exc

    def read(
        self,
        table: str,
        fields: Iterable[str] | None = None,
        start: int = 0,
        stop: int | None = None,
    ) -> dict[str, np.ndarray]:
        """Committed rows ``start:stop`` of ``fields`` (default all) of ``"scenes"``/``"attempts"``."""
        if table not in _TABLES:
            raise DataError(f"unknown table {table!r}; expected one of {sorted(_TABLES)}")
        n = self.n_scenes if table == "scenes" else self.n_attempts
        stop = n if stop is None else stop
        if not 0 <= start <= stop <= n:
            raise DataError(f"{self.path}: rows {start}..{stop} outside the {n} committed {table}")
        names = [f.name for f in _TABLES[table]] if fields is None else list(fields)
        unknown = [f for f in names if f not in self._arrays[table]]
        if unknown:
            raise DataError(f"unknown {table} fields {unknown}")
        arrays = [self._arrays[table][f] for f in names]
        try:
            values = _gather([a.async_array.getitem(slice(start, stop)) for a in arrays])
        except Exception as exc:
            raise DataError(
                f"{self.path}: cannot read {table} rows {start}..{stop} ({exc!r}); the shard is corrupt"
            ) from exc
        return {f: np.asarray(v) for f, v in zip(names, values, strict=True)}

    def scene_ids(self) -> np.ndarray:
        """``[S]`` committed scene ids, in row order."""
        return self._read("scenes", "scene_id", 0, self.n_scenes)

    def records(self) -> Iterator[tuple[SceneRecord, list[AttemptRecord]]]:
        """Every committed scene with its attempts, as records (values are the stored float32)."""
        scenes = self.read("scenes")
        attempts = self.read("attempts")
        off = self.attempt_offsets
        for i in range(self.n_scenes):
            scene = scene_from_row({k: v[i] for k, v in scenes.items()}, self.object_names)
            atts = [
                attempt_from_row({k: v[j] for k, v in attempts.items()}, self.planner_names)
                for j in range(int(off[i]), int(off[i + 1]))
            ]
            yield scene, atts

    def verify(self) -> None:
        """Decode every committed chunk and check the rows' consistency; :class:`DataError`."""
        scenes = self.read("scenes")
        attempts = self.read("attempts")
        p = self.path
        for table, cols in (("scenes", scenes), ("attempts", attempts)):
            for f in _TABLES[table]:
                a = cols[f.name]
                if a.dtype.kind == "f":
                    bad = np.isnan(a) | (np.isneginf(a) if f.allow_inf else ~np.isfinite(a))
                    if np.any(bad):
                        raise DataError(f"{p}: {table}/{f.name} holds {int(bad.sum())} bad values")
        if len(np.unique(scenes["scene_id"])) != self.n_scenes:
            raise DataError(f"{p}: duplicate scene ids")
        if np.any(scenes["object_id"] < 0) or np.any(scenes["object_id"] >= len(self.object_names)):
            raise DataError(f"{p}: scenes/object_id outside object_names")
        pid = attempts["planner_id"]
        if np.any(pid < 0) or np.any(pid >= len(self.planner_names)):
            raise DataError(f"{p}: attempts/planner_id outside planner_names")
        counts = np.diff(self.attempt_offsets)
        expect = np.repeat(scenes["scene_id"], counts)
        if not np.array_equal(expect, attempts["scene_id"]):
            raise DataError(f"{p}: attempts/scene_id does not match the scenes' n_attempts")
        for i in range(self.n_scenes):
            idx = attempts["attempt_index"][self.attempt_offsets[i] : self.attempt_offsets[i + 1]]
            if len(np.unique(idx)) != len(idx):
                raise DataError(f"{p}: scene {int(scenes['scene_id'][i])} repeats attempt indices")


class ShardWriter:
    """Create or resume one shard and append scenes to it.

    Args:
        dataset_dir: the dataset directory (created if missing).
        shard_index: the worker's shard number (``shard-XXXX.zarr``).
        meta: what the data is; must equal the stored meta when resuming.
        commit_every: scenes buffered in memory before they are written and committed together.
            ``1`` (default) commits every scene; larger values write faster but a crash loses
            (for regeneration, never as corrupt data) up to ``commit_every - 1`` scenes.

    Raises :class:`DataError` if the directory cannot be written, the shard is corrupt or holds
    other meta, or another process is writing it; :class:`SchemaVersionError` if the shard has
    another schema version. Use as a context manager, or call :meth:`close`.
    """

    def __init__(
        self,
        dataset_dir: str | os.PathLike[str],
        shard_index: int,
        meta: DatasetMeta,
        *,
        commit_every: int = 1,
    ) -> None:
        if isinstance(shard_index, bool) or not isinstance(shard_index, int) or shard_index < 0:
            raise DataError(f"shard_index must be an int >= 0, got {shard_index!r}")
        if not isinstance(meta, DatasetMeta):
            raise DataError(f"meta must be a DatasetMeta, got {type(meta).__name__}")
        if isinstance(commit_every, bool) or not isinstance(commit_every, int) or commit_every < 1:
            raise DataError(f"commit_every must be an int >= 1, got {commit_every!r}")
        self.dataset_dir = Path(dataset_dir)
        self.path = shard_path(self.dataset_dir, shard_index)
        self.meta = meta
        self.shard_index = shard_index
        self.commit_every = commit_every
        self._closed = False
        try:
            self.dataset_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise DataError(
                f"cannot create dataset directory {self.dataset_dir} ({exc}); "
                "choose a writable output directory"
            ) from exc
        self._lock_fd = self._lock()
        try:
            if not self.path.exists():
                self._create()
            self._open()
        except BaseException:
            self._unlock()
            raise
        self._pending: list[tuple[dict[str, np.ndarray], dict[str, np.ndarray]]] = []
        self._pending_ids: set[int] = set()

    # -- setup ---------------------------------------------------------------------------------

    def _lock(self) -> int:
        lock = self.dataset_dir / f".shard-{self.shard_index:04d}.lock"
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise DataError(
                f"cannot write in dataset directory {self.dataset_dir} ({exc}); "
                "choose a writable output directory"
            ) from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            raise DataError(
                f"{self.path} is being written by another process (lock {lock}); "
                "give each worker its own shard_index"
            ) from exc
        return fd

    def _unlock(self) -> None:
        if self._lock_fd >= 0:
            with contextlib.suppress(OSError):
                fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
            os.close(self._lock_fd)
            self._lock_fd = -1

    def _create(self) -> None:
        """Build the empty shard in a temporary directory, then rename it into place."""
        tmp = self.dataset_dir / f".{self.path.name}.tmp-{uuid.uuid4().hex[:8]}"
        dims = self.meta.dims
        try:
            store = zarr.storage.LocalStore(tmp)
            group = zarr.open_group(store=store, mode="w-", zarr_format=3)
            group.attrs.update(_meta_attrs(self.meta, self.shard_index))
            for table, fields in _TABLES.items():
                sub = group.create_group(table)
                for f in fields:
                    row = f.row_shape(dims)
                    dtype = np.dtype(f.dtype)
                    sub.create_array(
                        f.name,
                        shape=(0, *row),
                        chunks=(_chunk_rows(row, dtype.itemsize), *row),
                        dtype=dtype,
                        fill_value=False if dtype.kind == "b" else 0,
                        compressors=zarr.codecs.ZstdCodec(level=_ZSTD_LEVEL, checksum=True),
                        config=_ARRAY_CONFIG,
                    )
            os.rename(tmp, self.path)
        except OSError as exc:
            shutil.rmtree(tmp, ignore_errors=True)
            raise DataError(f"cannot create shard {self.path} ({exc})") from exc
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def _open(self) -> None:
        if not (self.path / "zarr.json").is_file():
            raise DataError(f"{self.path} exists but is not a shard (no zarr.json)")
        _verify_for_resume(self.path)  # every committed chunk decodes before anything is written
        self._group = _open_group(self.path, read_only=False)
        try:
            attrs = dict(self._group.attrs)
        except Exception as exc:
            raise DataError(f"{self.path}: unreadable attributes ({exc!r})") from exc
        state = _read_state(self.path, attrs)
        diff = self.meta.differences(state.meta)
        if diff:
            raise DataError(
                f"{self.path} was written with other dataset metadata ({'; '.join(diff)}); "
                "write to a new dataset directory"
            )
        if state.shard_index != self.shard_index:
            raise DataError(
                f"{self.path}: attribute shard_index is {state.shard_index}, expected {self.shard_index}"
            )
        self._arrays = _open_arrays(self.path, self._group, state, writable=True)
        self._n = {"scenes": state.n_scenes, "attempts": state.n_attempts}
        self._object_names = list(state.object_names)
        self._planner_names = list(state.planner_names)
        try:
            ids = np.asarray(self._arrays["scenes"]["scene_id"][: state.n_scenes])
        except Exception as exc:
            raise DataError(f"{self.path}: cannot read scenes/scene_id ({exc!r})") from exc
        self._done: set[int] = {int(i) for i in ids}
        if len(self._done) != state.n_scenes:
            raise DataError(f"{self.path}: duplicate committed scene ids; the shard is corrupt")

    # -- public --------------------------------------------------------------------------------

    @property
    def n_scenes(self) -> int:
        """Committed scenes."""
        return self._n["scenes"]

    @property
    def n_attempts(self) -> int:
        """Committed attempts."""
        return self._n["attempts"]

    def completed_scene_ids(self) -> set[int]:
        """Scene ids that are committed or buffered in this writer; skip these on restart."""
        return set(self._done) | set(self._pending_ids)

    def append_scene(self, scene: SceneRecord, attempts: Sequence[AttemptRecord]) -> None:
        """Validate and append one scene with all its attempts (committed per ``commit_every``).

        Raises :class:`DataError` if a record is malformed, an attempt names another scene,
        attempt indices repeat, or the scene id is already in the shard.
        """
        self._check_open()
        if not isinstance(scene, SceneRecord):
            raise DataError(f"append_scene: expected a SceneRecord, got {type(scene).__name__}")
        sid = scene.scene_id
        if isinstance(sid, bool) or not isinstance(sid, int | np.integer):
            raise DataError(f"scene_id must be an int, got {sid!r}")
        if int(sid) in self._done or int(sid) in self._pending_ids:
            raise DataError(f"{self.path}: scene {int(sid)} is already written; skip it")
        object_names, planner_names = list(self._object_names), list(self._planner_names)
        object_id = _index(object_names, scene.object_name, f"scene {sid}.object_name")
        for a in attempts:
            if not isinstance(a, AttemptRecord):
                raise DataError(f"append_scene: expected AttemptRecords, got {type(a).__name__}")
            if a.scene_id != sid:
                raise DataError(
                    f"attempt {a.attempt_index!r} has scene_id {a.scene_id!r}, appended with scene {sid}"
                )
        planner_ids = [
            _index(planner_names, a.planner, f"attempt {sid}/{a.attempt_index}.planner") for a in attempts
        ]
        acols = attempt_columns(list(attempts), self.meta, planner_ids)
        idx = acols["attempt_index"]
        if len(np.unique(idx)) != len(idx):
            raise DataError(f"scene {sid}: attempt indices repeat ({sorted(idx.tolist())})")
        scols = scene_columns(scene, self.meta, object_id, len(idx))
        # Valid: only now may new names join the lists the rows index.
        self._object_names, self._planner_names = object_names, planner_names
        self._pending.append((scols, acols))
        self._pending_ids.add(int(sid))
        if len(self._pending) >= self.commit_every:
            self.flush()

    def flush(self) -> None:
        """Write and commit the buffered scenes."""
        self._check_open()
        if not self._pending:
            return
        cols = {
            "scenes": _concat([s for s, _ in self._pending], SCENE_FIELDS),
            "attempts": _concat([a for _, a in self._pending], ATTEMPT_FIELDS),
        }
        new_n = {t: self._n[t] + len(next(iter(c.values()))) for t, c in cols.items()}
        try:
            writes = []
            for table, c in cols.items():
                start, stop = self._n[table], new_n[table]
                if stop == start:
                    continue
                for name, values in c.items():
                    arr = self._arrays[table][name]
                    if arr.shape[0] < stop:
                        step = _GROW_ROWS[table]
                        arr.resize((math.ceil(stop / step) * step, *arr.shape[1:]))
                    writes.append(arr.async_array.setitem(slice(start, stop), values))
            _gather(writes)
            # The commit: one atomic write of the group's zarr.json.
            self._group.attrs.update(
                {
                    "committed_scenes": new_n["scenes"],
                    "committed_attempts": new_n["attempts"],
                    "object_names": list(self._object_names),
                    "planner_names": list(self._planner_names),
                }
            )
        except OSError as exc:
            raise DataError(f"{self.path}: writing failed ({exc}); nothing was committed") from exc
        self._n = new_n
        self._done |= self._pending_ids
        self._pending.clear()
        self._pending_ids = set()

    def close(self) -> None:
        """Flush, trim the arrays to the committed rows and release the shard lock."""
        if self._closed:
            return
        try:
            self.flush()
            for table, arrays in self._arrays.items():
                for arr in arrays.values():
                    if arr.shape[0] != self._n[table]:
                        arr.resize((self._n[table], *arr.shape[1:]))
        except OSError as exc:
            raise DataError(f"{self.path}: closing failed ({exc})") from exc
        finally:
            self._closed = True
            self._unlock()

    def __enter__(self) -> ShardWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        # Buffered scenes are complete and valid even if the generator failed: commit them.
        if exc_type is None:
            self.close()
        else:
            with contextlib.suppress(Exception):
                self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self._unlock()

    def _check_open(self) -> None:
        if self._closed:
            raise DataError(f"{self.path}: the writer is closed")


def _index(names: list[str], name: object, what: str) -> int:
    """Index of ``name`` in ``names``, appending it if new."""
    if not isinstance(name, str) or not name:
        raise DataError(f"{what} must be a non-empty str, got {name!r}")
    try:
        return names.index(name)
    except ValueError:
        names.append(name)
        return len(names) - 1


def _concat(parts: Sequence[Mapping[str, np.ndarray]], fields: Sequence[Field]) -> dict[str, Any]:
    return {f.name: np.concatenate([p[f.name] for p in parts]) for f in fields}

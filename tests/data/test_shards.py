"""Shard writing, reading, resuming after a crash, and corruption handling."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import zarr
import zarr.core.attributes
from data_records import META, make_scene

from fpte.bps import BpsConfig
from fpte.data import (
    ATTEMPT_FIELDS,
    SCENE_FIELDS,
    SCHEMA_VERSION,
    AttemptRecord,
    SceneRecord,
    ShardReader,
    ShardWriter,
    list_shards,
    open_dataset,
    shard_path,
)
from fpte.errors import DataError, SchemaVersionError

DOCS = Path(__file__).resolve().parents[2] / "docs" / "data-schema.md"


def assert_same_record(got: object, want: object) -> None:
    """Equal field by field, floats compared after the float32 round trip of storage."""
    assert type(got) is type(want)
    for f in dataclasses.fields(want):  # type: ignore[arg-type]
        g, w = getattr(got, f.name), getattr(want, f.name)
        if isinstance(w, str | bool | int) and not isinstance(w, float):
            assert g == w and type(g) is type(w), f.name
        else:
            np.testing.assert_array_equal(np.asarray(g), np.asarray(w, dtype=np.float32), err_msg=f.name)


def write(path: Path, index: int, scene_ids: list[int], n_attempts: int = 4) -> list:
    recs = [make_scene(s, n_attempts) for s in scene_ids]
    with ShardWriter(path, index, META) as w:
        for sc, at in recs:
            w.append_scene(sc, at)
    return recs


def array(group: zarr.Group, key: str) -> zarr.Array:
    a = group[key]
    assert isinstance(a, zarr.Array)
    return a


def tree_digest(path: Path) -> dict[str, str]:
    return {
        str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(path.rglob("*"))
        if p.is_file()
    }


def test_round_trip_identical(tmp_path: Path) -> None:
    recs = [make_scene(s, n) for s, n in ((10, 3), (11, 0), (12, 5), (13, 1))]
    with ShardWriter(tmp_path, 0, META) as w:
        for sc, at in recs:
            w.append_scene(sc, at)
        assert w.n_scenes == 4 and w.n_attempts == 9
    r = ShardReader(shard_path(tmp_path, 0))
    assert r.meta == META and r.n_scenes == 4 and r.n_attempts == 9
    back = list(r.records())
    assert len(back) == len(recs)
    for (sc, at), (sc2, at2) in zip(recs, back, strict=True):
        assert_same_record(sc2, sc)
        assert len(at2) == len(at)
        for a, a2 in zip(at, at2, strict=True):
            assert_same_record(a2, a)
    assert np.isinf(back[0][1][1].position_error)  # +inf survives
    r.verify()


def test_closed_shard_is_plain_zarr_of_committed_length(tmp_path: Path) -> None:
    write(tmp_path, 3, [0, 1, 2], n_attempts=5)
    g = zarr.open_group(shard_path(tmp_path, 3), mode="r")
    assert g.attrs["schema_version"] == SCHEMA_VERSION
    assert g.attrs["committed_scenes"] == 3 and g.attrs["committed_attempts"] == 15
    assert g.attrs["shard_index"] == 3 and g.attrs["robot_name"] == META.robot_name
    for f in SCENE_FIELDS:
        assert array(g, f"scenes/{f.name}").shape == (3, *f.row_shape(META.dims))
        assert array(g, f"scenes/{f.name}").dtype == np.dtype(f.dtype)
    for f in ATTEMPT_FIELDS:
        assert array(g, f"attempts/{f.name}").shape == (15, *f.row_shape(META.dims))
    assert list_shards(tmp_path) == [shard_path(tmp_path, 3)]


def test_reopen_appends_and_reports_completed(tmp_path: Path) -> None:
    write(tmp_path, 0, [0, 1])
    with ShardWriter(tmp_path, 0, META) as w:
        assert w.completed_scene_ids() == {0, 1}
        w.append_scene(*make_scene(2, 4))
        with pytest.raises(DataError, match="already written"):
            w.append_scene(*make_scene(1, 4))
    assert ShardReader(shard_path(tmp_path, 0)).scene_ids().tolist() == [0, 1, 2]


class Crash(Exception):
    pass


def test_crash_before_commit_rows_ignored_then_overwritten(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    write(tmp_path, 0, [0, 1], n_attempts=3)
    w = ShardWriter(tmp_path, 0, META)

    def crash(self: object, *a: object, **k: object) -> None:
        raise Crash

    stale_scene, stale_attempts = make_scene(99, 6)
    with monkeypatch.context() as m:
        m.setattr(zarr.core.attributes.Attributes, "update", crash)
        with pytest.raises(Crash):
            w.append_scene(stale_scene, stale_attempts)
    w._unlock()  # the "dead" process releases its lock
    # The rows were written past the committed counts, but are not data.
    g = zarr.open_group(shard_path(tmp_path, 0), mode="r")
    assert array(g, "scenes/scene_id")[2] == 99 and g.attrs["committed_scenes"] == 2
    r = ShardReader(shard_path(tmp_path, 0))
    assert r.n_scenes == 2 and r.n_attempts == 6 and r.scene_ids().tolist() == [0, 1]
    with ShardWriter(tmp_path, 0, META) as w2:
        assert w2.completed_scene_ids() == {0, 1}
        w2.append_scene(*make_scene(2, 2))  # overwrites the stale rows
    back = list(ShardReader(shard_path(tmp_path, 0)).records())
    assert [s.scene_id for s, _ in back] == [0, 1, 2]
    assert [len(a) for _, a in back] == [3, 3, 2]
    want = make_scene(2, 2)
    assert_same_record(back[2][0], want[0])
    for a, a2 in zip(back[2][1], want[1], strict=True):
        assert_same_record(a, a2)


_CHILD = r"""
import os, signal, sys
sys.path.insert(0, sys.argv[2])
from data_records import META, make_scene
import fpte.data.shards as shards
from fpte.data import ShardWriter
w = ShardWriter(sys.argv[1], 0, META)
for s in range(3):
    w.append_scene(*make_scene(s, 4))
orig = shards._gather
def gather_then_die(coros):
    orig(coros)  # rows of scene 3 hit the disk ...
    os.kill(os.getpid(), signal.SIGKILL)  # ... and the process dies before the commit
shards._gather = gather_then_die
w.append_scene(*make_scene(3, 4))
"""


def test_sigkill_resume_loses_and_duplicates_nothing(tmp_path: Path) -> None:
    here = str(Path(__file__).parent)
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(tmp_path), here], capture_output=True, timeout=60
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()
    with ShardWriter(tmp_path, 0, META) as w:  # lock released by the kernel
        done = w.completed_scene_ids()
        assert done == {0, 1, 2}
        for s in range(6):
            if s not in done:
                w.append_scene(*make_scene(s, 4))
    r = open_dataset(tmp_path)
    r.verify()
    got = [(s.scene_id, a.attempt_index) for s, atts in r.records() for a in atts]
    assert got == [(s, i) for s in range(6) for i in range(4)]


def test_commit_every_buffers_until_flush(tmp_path: Path) -> None:
    w = ShardWriter(tmp_path, 0, META, commit_every=3)
    for s in range(4):
        w.append_scene(*make_scene(s, 2))
    assert w.completed_scene_ids() == {0, 1, 2, 3}  # committed {0,1,2} + buffered {3}
    assert w.n_scenes == 3
    w._unlock()  # killed: the buffered scene is lost (to be regenerated), nothing else
    del w
    with ShardWriter(tmp_path, 0, META) as w2:
        assert w2.completed_scene_ids() == {0, 1, 2}


def test_second_writer_on_same_shard_refused(tmp_path: Path) -> None:
    with ShardWriter(tmp_path, 0, META):
        with pytest.raises(DataError, match="another process"):
            ShardWriter(tmp_path, 0, META)
        ShardWriter(tmp_path, 1, META).close()  # other shards are fine


def test_unwritable_output_dir(tmp_path: Path) -> None:
    f = tmp_path / "a_file"
    f.write_text("not a directory")
    with pytest.raises(DataError, match="writable") as e:
        ShardWriter(f / "dataset", 0, META)
    assert str(f) in str(e.value)


def test_other_meta_on_resume_refused(tmp_path: Path) -> None:
    write(tmp_path, 0, [0])
    other = dataclasses.replace(META, bps=BpsConfig(n_points=64, radius=0.2, seed=0))
    with pytest.raises(DataError, match="radius"):
        ShardWriter(tmp_path, 0, other)


def _set_attr(path: Path, key: str, value: object) -> None:
    doc = json.loads((path / "zarr.json").read_text())
    doc["attributes"][key] = value
    (path / "zarr.json").write_text(json.dumps(doc))


def test_schema_version_mismatch(tmp_path: Path) -> None:
    write(tmp_path, 0, [0])
    _set_attr(shard_path(tmp_path, 0), "schema_version", SCHEMA_VERSION + 1)
    for opener in (
        lambda: ShardReader(shard_path(tmp_path, 0)),
        lambda: ShardWriter(tmp_path, 0, META),
        lambda: open_dataset(tmp_path),
        lambda: open_dataset(tmp_path, skip_corrupt=True),
    ):
        with pytest.raises(SchemaVersionError, match=f"schema version {SCHEMA_VERSION + 1}"):
            opener()


def test_version_1_data_is_refused_with_what_to_do(tmp_path: Path) -> None:
    write(tmp_path, 0, [0])
    _set_attr(shard_path(tmp_path, 0), "schema_version", 1)
    for opener in (lambda: ShardReader(shard_path(tmp_path, 0)), lambda: open_dataset(tmp_path)):
        with pytest.raises(SchemaVersionError, match="schema version 1.*regenerate"):
            opener()


def _delete_chunk(p: Path) -> None:
    (p / "attempts" / "label" / "c" / "0").unlink()


def _garbage_json(p: Path) -> None:
    (p / "zarr.json").write_text("{ this is not json")


def _garbage_array_json(p: Path) -> None:
    (p / "scenes" / "bps" / "zarr.json").write_bytes(b"\x00\x01garbage")


def _short_array(p: Path) -> None:
    zarr.open_array(p / "attempts" / "seed", mode="r+").resize((3,))


def _overcommit(p: Path) -> None:
    _set_attr(p, "committed_attempts", 11)


@pytest.mark.parametrize(
    "damage", [_delete_chunk, _garbage_json, _garbage_array_json, _short_array, _overcommit]
)
def test_corrupt_shard_is_named_and_others_untouched(tmp_path: Path, damage: object) -> None:
    write(tmp_path, 0, [0, 1])
    write(tmp_path, 1, [2, 3])
    bad, good = shard_path(tmp_path, 1), shard_path(tmp_path, 0)
    damage(bad)  # type: ignore[operator]
    before = tree_digest(good)
    with pytest.raises(DataError, match=re.escape(bad.name)):
        open_dataset(tmp_path)
    with pytest.raises(DataError, match=re.escape(bad.name)):
        ShardWriter(tmp_path, 1, META)
    with ShardWriter(tmp_path, 0, META) as w:  # the healthy shard still opens and resumes
        assert w.completed_scene_ids() == {0, 1}
    assert tree_digest(good) == before
    with pytest.warns(UserWarning, match="skipping corrupt shard"):
        r = open_dataset(tmp_path, skip_corrupt=True)
    assert [s.path for s in r.shards] == [good] and len(r.bad_shards) == 1
    assert r.n_scenes == 2


def test_damaged_chunk_bytes_caught_by_verify(tmp_path: Path) -> None:
    write(tmp_path, 0, [0, 1])
    chunk = shard_path(tmp_path, 0) / "scenes" / "cloud" / "c" / "0" / "0" / "0"
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0xFF
    chunk.write_bytes(bytes(data))
    r = open_dataset(tmp_path)  # cheap checks pass: the chunk exists
    with pytest.raises(DataError, match="shard-0000"):
        r.verify()


def _bad(**changes: object) -> tuple[SceneRecord, list[AttemptRecord]]:
    sc, at = make_scene(0, 2)
    scene_changes = {k: v for k, v in changes.items() if k in SceneRecord.__dataclass_fields__}
    att_changes = {k: v for k, v in changes.items() if k not in scene_changes}
    sc = dataclasses.replace(sc, **scene_changes)  # type: ignore[arg-type]
    at = [at[0], dataclasses.replace(at[1], **att_changes)]  # type: ignore[arg-type]
    return sc, at


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"cloud": np.zeros((5, 3))}, r"cloud: expected shape \(32, 3\)"),
        ({"bps": np.full(64, np.nan)}, "bps: non-finite"),
        ({"T_world_object": np.eye(4) * 2}, "not a rigid transform"),
        ({"object_pose_world": np.array([0, 0, 0, 2.0, 0, 0, 0])}, "quaternion"),
        ({"object_name": ""}, "object_name"),
        ({"target_theta_pre": np.zeros(15)}, r"0/1.target_theta_pre: expected shape \(16,\)"),
        ({"position_error": float("nan")}, "position_error: non-finite"),
        ({"object_rise": float("inf")}, "object_rise: non-finite"),
        ({"label": 1}, "label must be a bool"),
        ({"attempt_index": 0}, "attempt indices repeat"),
        ({"scene_id": 5}, "appended with scene 5"),
        ({"max_penetration": -1.0}, "max_penetration must be >= 0"),
    ],
)
def test_invalid_records_rejected_and_nothing_written(tmp_path: Path, changes: dict, match: str) -> None:
    with ShardWriter(tmp_path, 0, META) as w:
        with pytest.raises(DataError, match=match):
            w.append_scene(*_bad(**changes))
        assert w.completed_scene_ids() == set()
    r = ShardReader(shard_path(tmp_path, 0))
    assert r.n_scenes == 0 and r.object_names == () and r.planner_names == ()


def test_docs_list_every_field() -> None:
    text = DOCS.read_text()
    assert f"version {SCHEMA_VERSION}" in text
    for f in (*SCENE_FIELDS, *ATTEMPT_FIELDS):
        shape = (
            "()"
            if not f.shape
            else "(" + ", ".join(map(str, f.shape)) + ("," if len(f.shape) == 1 else "") + ")"
        )
        row = re.search(rf"^\| `{f.name}` +\| {f.dtype} +\| {re.escape(shape)} +\|", text, re.M)
        assert row, f"docs/data-schema.md lacks a row for {f.name} ({f.dtype}, {shape})"


def test_lock_files_are_ignored(tmp_path: Path) -> None:
    write(tmp_path, 0, [0])
    assert (tmp_path / ".shard-0000.lock").exists()
    assert list_shards(tmp_path) == [shard_path(tmp_path, 0)]
    assert os.listdir(shard_path(tmp_path, 0)).count("zarr.json") == 1


def test_version_2_data_is_refused_with_the_version_that_reads_it(tmp_path: Path) -> None:
    write(tmp_path, 0, [0])
    _set_attr(shard_path(tmp_path, 0), "schema_version", 2)
    with pytest.raises(SchemaVersionError, match="schema version 2.*git checkout v0.20.0"):
        open_dataset(tmp_path)

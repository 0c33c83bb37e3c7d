"""Resumes verify before they write: a dataset with one truncated chunk is refused by name with
a repair hint and not one byte of it changes (`ShardWriter` and `fpte datagen`); job files with
`"randomization": null` and the like are one-line `ConfigError`s; damaged shards (truncated or
flipped chunk and metadata files) raise only `FpteError`s when opened, read and verified."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest
from data_records import META, write_dataset
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fpte.data import ShardWriter
from fpte.data.generate import GenerationConfig, config_from_json, run_job
from fpte.data.shards import shard_path
from fpte.errors import ConfigError, DataError, FpteError


def _digest(path: Path) -> dict[str, str]:
    return {
        str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(path.rglob("*"))
        if p.is_file()
    }


def _truncate_a_chunk(root: Path) -> Path:
    chunk = shard_path(root, 0) / "attempts" / "T_world_palm" / "c" / "0" / "0" / "0" / "0"
    if not chunk.exists():
        chunk = next(p for p in sorted((shard_path(root, 0) / "attempts").rglob("c/*")) if p.is_file())
    chunk.write_bytes(chunk.read_bytes()[: max(1, chunk.stat().st_size // 3)])
    return chunk


def test_a_resume_into_a_damaged_shard_writes_nothing(tmp_path: Path) -> None:
    root = write_dataset(tmp_path / "ds", 6, 4)
    _truncate_a_chunk(root)
    before = _digest(root)
    with pytest.raises(
        DataError, match=r"cannot resume: shard shard-0000.zarr is damaged.*Repair: move"
    ) as e:
        ShardWriter(root, 0, META)
    assert "\n" not in str(e.value)
    with pytest.raises(DataError, match="shard-0000.zarr is damaged.*nothing was written"):
        run_job(GenerationConfig(n_scenes=8), root, progress=False)
    assert _digest(root) == before  # not one file rewritten, no job file added


def test_a_good_shard_still_resumes(tmp_path: Path) -> None:
    from data_records import make_scene

    root = write_dataset(tmp_path / "ds", 3, 2)
    with ShardWriter(root, 0, META) as w:
        assert w.n_scenes == 3
        w.append_scene(*make_scene(3, 2))
    with ShardWriter(root, 0, META) as w:
        assert w.n_scenes == 4


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"randomization": None}, "'randomization' must be a JSON object, got null"),
        ({"randomization": {"no_such": 1}}, "not a generation job"),
        ({"scale_range": 3}, "'scale_range' must be a JSON list"),
        ({"execution_overrides": [1]}, "not a generation job"),
        ({"objects": None, "n_scenes": 4}, "not a generation job"),
    ],
)
def test_bad_job_files(change: dict, match: str) -> None:
    import dataclasses

    from fpte._version import version_stamp

    d = json.loads(json.dumps({**dataclasses.asdict(GenerationConfig()), **version_stamp()}))
    d.pop("n_scenes")
    config_from_json(dict(d))  # the valid document reads
    d.update(change)
    with pytest.raises(ConfigError, match=match) as e:
        config_from_json(d)
    assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match="JSON object"):
        config_from_json([1, 2])  # type: ignore[arg-type]


_PRISTINE: dict[str, Path] = {}


def _pristine(tmp_root: Path) -> Path:
    if "p" not in _PRISTINE:
        _PRISTINE["p"] = write_dataset(tmp_root / "pristine", 4, 3)
    return _PRISTINE["p"]


@st.composite
def _damage(draw: st.DrawFn, files: list[str]) -> tuple[str, str, int, bytes]:
    name = draw(st.sampled_from(files))
    how = draw(st.sampled_from(["truncate", "flip", "replace"]))
    return name, how, draw(st.integers(0, 10**6)), draw(st.binary(min_size=1, max_size=16))


def _damaged_dataset_raises_only_fpte_errors(tmp_path: Path, case: tuple[str, str, int, bytes]) -> None:
    from fpte.data import open_dataset

    src = _PRISTINE["p"]
    dst = tmp_path / f"d{abs(hash(case)) % 10**9}"
    shutil.rmtree(dst, ignore_errors=True)
    shutil.copytree(src, dst)
    name, how, at, blob = case
    p = dst / name
    data = bytearray(p.read_bytes())
    if how == "truncate":
        data = data[: at % max(1, len(data))]
    elif how == "flip" and data:
        for k, b in enumerate(blob):
            data[(at + 7 * k) % len(data)] ^= b or 1
    else:
        data = bytearray(blob)
    p.write_bytes(bytes(data))
    try:
        r = open_dataset(dst)
        r.scenes()
        r.attempts()
        r.verify()
    except FpteError as exc:
        assert "\n" not in str(exc)
    try:
        with ShardWriter(dst, 0, META):
            pass
    except FpteError as exc:
        assert "\n" not in str(exc)
    shutil.rmtree(dst, ignore_errors=True)


def _files(tmp_root: Path) -> list[str]:
    root = _pristine(tmp_root)
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file() and ".lock" not in p.name)


@pytest.fixture(scope="module")
def shard_files(tmp_path_factory: pytest.TempPathFactory) -> list[str]:
    return _files(tmp_path_factory.mktemp("shards"))


def test_property_damaged_shards(tmp_path: Path, shard_files: list[str]) -> None:
    @settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
    @given(case=_damage(shard_files))
    def run(case: tuple[str, str, int, bytes]) -> None:
        _damaged_dataset_raises_only_fpte_errors(tmp_path, case)

    run()


@pytest.mark.slow
def test_property_damaged_shards_slow(tmp_path: Path, shard_files: list[str]) -> None:
    seen: list[int] = []

    @settings(max_examples=1000, deadline=None, suppress_health_check=list(HealthCheck))
    @given(case=_damage(shard_files))
    def run(case: tuple[str, str, int, bytes]) -> None:
        seen.append(1)
        _damaged_dataset_raises_only_fpte_errors(tmp_path, case)

    run()
    assert len(seen) >= 1000

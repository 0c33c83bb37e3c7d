"""A saved-decision file, damaged in any way, raises only `DecisionFileError` with one line: a
corrupt deflate member (`zlib.error` before) as a regression, random truncations, byte flips and
splices as property tests."""

from __future__ import annotations

import sys
import zipfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fpte.errors import DecisionFileError
from fpte.pipeline.decision_file import load_decision_file
from fpte.robot import RobotModel

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "viewer"))
from decisions import write_synthetic  # noqa: E402

_VALID: dict[str, bytes] = {}


def _valid() -> bytes:
    if not _VALID:
        import tempfile

        with tempfile.TemporaryDirectory() as d:
            p = write_synthetic(Path(d) / "s.npz", RobotModel.lbr4_allegro(), 5)
            _VALID["npz"] = Path(p).read_bytes()
    return _VALID["npz"]


def _load(path: Path) -> None:
    try:
        load_decision_file(path)
    except DecisionFileError as exc:
        assert "\n" not in str(exc)


def test_a_corrupt_deflate_member(tmp_path: Path) -> None:
    src = tmp_path / "ok.npz"
    src.write_bytes(_valid())
    load_decision_file(src)  # the valid file reads
    with zipfile.ZipFile(src) as z:
        infos = z.infolist()
    assert any(i.compress_type == zipfile.ZIP_DEFLATED for i in infos)
    data = bytearray(_valid())
    for info in infos:  # damage the compressed bytes of every member, keep the zip's directory
        start = info.header_offset + 30 + len(info.filename) + len(info.extra)
        for j in range(start + 2, start + min(info.compress_size, 40), 3):
            data[j] ^= 0x5A
    bad = tmp_path / "bad.npz"
    bad.write_bytes(bytes(data))
    with pytest.raises(DecisionFileError) as e:
        load_decision_file(bad)
    assert "\n" not in str(e.value)


@st.composite
def _damaged(draw: st.DrawFn) -> bytes:
    data = bytearray(_valid())
    how = draw(st.sampled_from(["truncate", "flip", "splice"]))
    if how == "truncate":
        return bytes(data[: draw(st.integers(0, len(data) - 1))])
    if how == "flip":
        for _ in range(draw(st.integers(1, 6))):
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        return bytes(data)
    i = draw(st.integers(0, len(data)))
    data[i:i] = draw(st.binary(min_size=1, max_size=64))
    return bytes(data)


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=_damaged())
def test_property_damaged_decision_files(tmp_path: Path, data: bytes) -> None:
    p = tmp_path / "d.npz"
    p.write_bytes(data)
    _load(p)


@pytest.mark.slow
@settings(max_examples=1000, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=_damaged())
def test_property_damaged_decision_files_slow(tmp_path: Path, data: bytes) -> None:
    p = tmp_path / "d.npz"
    p.write_bytes(data)
    _load(p)

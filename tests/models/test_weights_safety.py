"""A model file's config is checked, with bounds, before any tensor is allocated: `width:
"wide"`, `256.5` and `1e7` (which asked for 164 GB) are one-line `ModelError`s; damaged files
(truncations, byte flips, random headers) raise only `ModelError` (property tests)."""

from __future__ import annotations

import json
import struct
import tracemalloc
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fpte.errors import ModelError
from fpte.models import load_model, make_model, save_model

_VALID: dict[str, bytes] = {}


def _valid() -> bytes:
    if not _VALID:
        import tempfile

        torch.manual_seed(0)
        with tempfile.TemporaryDirectory() as d:
            p = save_model(
                make_model("evaluator", width=8, blocks=1, bps_blocks=1, n_bps=16), Path(d) / "m.safetensors"
            )
            _VALID["m"] = p.read_bytes()
    return _VALID["m"]


def _with_config(data: bytes, **changes: object) -> bytes:
    """The same file with its header's fpte_config changed (the tensors as they were)."""
    n = struct.unpack("<Q", data[:8])[0]
    head = json.loads(data[8 : 8 + n])
    cfg = json.loads(head["__metadata__"]["fpte_config"])
    cfg.update(changes)
    head["__metadata__"]["fpte_config"] = json.dumps(cfg)
    raw = json.dumps(head).encode()
    raw += b" " * (-len(raw) % 8)
    return struct.pack("<Q", len(raw)) + raw + data[8 + n :]


def test_the_valid_file_loads(tmp_path: Path) -> None:
    p = tmp_path / "m.safetensors"
    p.write_bytes(_valid())
    assert load_model(p, kind="evaluator").config.width == 8


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"width": "wide"}, "width = 'wide' must be an integer"),
        ({"width": 256.5}, "width = 256.5 must be an integer"),
        ({"width": 1e7}, "width = 10000000.0 must be an integer"),
        ({"width": 10**7}, "must be an integer in 0..1,048,576"),
        ({"width": 100_000}, "asks for .* numbers, more than 50,000,000"),
        ({"dropout": "none"}, "dropout = 'none' must be a finite number"),
        ({"blocks": True}, "blocks = True must be an integer"),
        ({"widht": 8}, "unknown fields"),
    ],
)
def test_bad_configs_are_refused_before_any_allocation(tmp_path: Path, changes: dict, match: str) -> None:
    p = tmp_path / "bad.safetensors"
    p.write_bytes(_with_config(_valid(), **changes))
    tracemalloc.start()
    try:
        with pytest.raises(ModelError, match=match) as e:
            load_model(p)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert "\n" not in str(e.value) and peak < 50e6  # nothing near the model's size was allocated


def test_an_evaluator_asked_for_as_a_generator(tmp_path: Path) -> None:
    p = tmp_path / "m.safetensors"
    p.write_bytes(_valid())
    with pytest.raises(ModelError, match="holds an evaluator"):
        load_model(p, kind="generator")


@st.composite
def _damaged(draw: st.DrawFn) -> bytes:
    data = bytearray(_valid())
    how = draw(st.sampled_from(["truncate", "flip", "splice", "config"]))
    if how == "truncate":
        return bytes(data[: draw(st.integers(0, len(data) - 1))])
    if how == "flip":
        for _ in range(draw(st.integers(1, 6))):
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        return bytes(data)
    if how == "splice":
        i = draw(st.integers(0, len(data)))
        data[i:i] = draw(st.binary(min_size=1, max_size=32))
        return bytes(data)
    field = draw(
        st.sampled_from(["width", "blocks", "bps_blocks", "n_bps", "n_hand", "dropout", "hard_negatives"])
    )
    value = draw(
        st.one_of(
            st.integers(-(10**12), 10**12),
            st.floats(allow_nan=True),
            st.text(max_size=4),
            st.none(),
            st.booleans(),
            st.lists(st.integers(), max_size=2),
        )
    )
    return _with_config(bytes(data), **{field: value})


def _load(tmp_path: Path, data: bytes) -> None:
    p = tmp_path / "d.safetensors"
    p.write_bytes(data)
    try:
        load_model(p)
    except ModelError as exc:
        assert "\n" not in str(exc)


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=_damaged())
def test_property_damaged_model_files(tmp_path: Path, data: bytes) -> None:
    _load(tmp_path, data)


@pytest.mark.slow
@settings(max_examples=1000, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=_damaged())
def test_property_damaged_model_files_slow(tmp_path: Path, data: bytes) -> None:
    _load(tmp_path, data)

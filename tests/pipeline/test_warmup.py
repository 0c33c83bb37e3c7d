"""`fpte warmup` and the compile notices: what numba compiles is reported, saved, and loaded."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from fpte.errors import ConfigError
from fpte.pipeline.warmup import compile_notices, printed_notices, warm_up


def test_compile_notices_report_a_compile_once_and_fold_nested_ones() -> None:
    @njit
    def inner(x):  # type: ignore[no-untyped-def]
        return x + 1.0

    @njit
    def outer(x):  # type: ignore[no-untyped-def]
        return inner(x) * 2.0

    starts: list[str] = []
    with compile_notices(on_start=starts.append) as compiled:
        assert outer(np.float64(1.0)) == 4.0
        assert outer(np.float64(2.0)) == 6.0  # the same types: no second compile
    assert len(compiled) == 1 and len(starts) == 1  # inner compiled within outer's compile
    assert compiled[0].name.endswith("outer") and compiled[0].seconds > 0.0
    lines: list[str] = []
    with printed_notices(lines.append) as again:
        outer(np.int64(3))  # a new argument type is a new specialization
    assert len(again) == 1 and any("compiling" in ln and "outer" in ln for ln in lines)


def test_an_unknown_stage_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="unknown warmup stage"):
        warm_up(("everything",))


def _warmup(cache: Path, out: Path) -> dict:  # type: ignore[type-arg]
    # compiled for this host's CPU: the shipped kernels (x86-64-v3) do not apply, so it compiles
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CPU")}
    env.update(NUMBA_CACHE_DIR=str(cache), FPTE_KERNEL_CPU="native")
    proc = subprocess.run(
        [sys.executable, "-m", "fpte.cli.main", "warmup", "--stages", "kinematics", "--json", str(out)],
        capture_output=True,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr.decode()[-2000:]
    return json.loads(out.read_text())  # type: ignore[no-any-return]


def test_warmup_fills_an_empty_cache_that_the_next_process_loads(tmp_path: Path) -> None:
    cache = tmp_path / "numba-cache"
    cold = _warmup(cache, tmp_path / "cold.json")
    names = {c["name"] for c in cold["compiled"]}
    assert any("palm_poses" in n for n in names), names
    assert cold["cache_dir"] == str(cache / "fpte")
    saved = list(cache.rglob("*.nbi")), list(cache.rglob("*.nbc"))
    assert saved[0] and saved[1]  # an index and compiled code per kernel
    warm = _warmup(cache, tmp_path / "warm.json")
    assert warm["compiled"] == []  # every kernel came from the cache

"""The machine record of the bench JSONs: what /proc/cpuinfo says, and the versions."""

from __future__ import annotations

import json
from pathlib import Path

from fpte.experiments.machine import _cpu_id, _cpuinfo, machine_info, machine_line, with_machine


def test_cpuinfo_gives_the_model_and_the_flags_of_the_first_processor(tmp_path: Path) -> None:
    f = tmp_path / "cpuinfo"
    f.write_text(
        "processor\t: 0\nmodel name\t: Some CPU 9000\nflags\t\t: fpu sse4_2 avx avx2 fma\n\n"
        "processor\t: 1\nmodel name\t: Other\nflags\t\t: fpu avx512f\n"
    )
    model, flags = _cpuinfo(f)
    assert model == "Some CPU 9000"
    assert "avx2" in flags and "avx512f" not in flags
    assert _cpuinfo(tmp_path / "missing") == ("", set())


def test_the_cpu_is_told_apart_by_family_and_model(tmp_path: Path) -> None:
    f = tmp_path / "cpuinfo"
    f.write_text(
        "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 26\nmodel\t\t: 2\n"
        "model name\t: AMD EPYC\n\nprocessor\t: 1\nvendor_id\t: Other\ncpu family\t: 6\n"
    )
    assert _cpu_id(f) == "AuthenticAMD family 26 model 2"
    assert _cpu_id(tmp_path / "missing") == ""
    m = machine_info()
    line = machine_line(m)
    if m["cpu_id"]:
        assert m["cpu_id"] in line
    if m["cpu_arch"]:
        assert m["cpu_arch"] in line and m["cpu_arch"] == m["cpu_arch"].lower()


def test_a_bench_payload_carries_the_machine_as_json() -> None:
    out = json.loads(json.dumps(with_machine({"rows": [1]})))
    m = out["machine"]
    assert out["rows"] == [1] and m == json.loads(json.dumps(machine_info()))
    assert set(m["vector_extensions"]) >= {"avx2", "avx512f", "avx512_bf16"}
    assert m["usable_cores"] >= 1 and m["versions"]["torch"] and m["versions"]["numba"]
    assert m["versions"]["mujoco"]
    import fpte
    from fpte._kernel_cache import PORTABLE_CPU, compiling_for_host

    assert m["fpte"] == fpte.__version__
    assert (m["kernel_cpu"] == PORTABLE_CPU) != compiling_for_host()

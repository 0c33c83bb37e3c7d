"""The machine a benchmark ran on, recorded in every ``fpte bench ...`` JSON.

Timings depend on the CPU (its model, its vector extensions: AVX2, AVX-512, bf16), the cores
the process may use, the thread counts and the versions of the libraries that do the work, so
`machine_info` records them and `with_machine` puts them under ``"machine"`` in a bench
payload. Read from ``/proc/cpuinfo`` where there is one (Linux), else from `platform`.
"""

from __future__ import annotations

import os
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

# the vector extensions that decide the speed of the compiled kernels and of torch's CPU ops
VECTOR_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni", "amx_bf16")
LIBRARIES = ("torch", "numba", "llvmlite", "mujoco", "numpy", "ompl")


def _cpuinfo(path: Path = Path("/proc/cpuinfo")) -> tuple[str, set[str]]:
    """(CPU model name, the flags of its first processor) from /proc/cpuinfo; ('', {}) elsewhere."""
    try:
        text = path.read_text()
    except OSError:
        return "", set()
    model, flags = "", set[str]()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name" and not model:
            model = value.strip()
        elif key == "flags" and not flags:
            flags = set(value.split())
    return model, flags


def _cpu_id(path: Path = Path("/proc/cpuinfo")) -> str:
    """The first processor's vendor, family and model numbers ("AuthenticAMD family 26 model 2"):
    what tells apart CPUs that share a model name ("AMD EPYC" names Zen 2 to Zen 5 alike); ""
    where /proc/cpuinfo does not say."""
    try:
        text = path.read_text()
    except OSError:
        return ""
    got: dict[str, str] = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key in ("vendor_id", "cpu family", "model") and key not in got:
            got[key] = value.strip()
        if not line.strip() and got:
            break
    if "cpu family" not in got:
        return ""
    return f"{got.get('vendor_id', '?')} family {got['cpu family']} model {got.get('model', '?')}"


def _host_cpu_name() -> str | None:
    """LLVM's name for this CPU ("znver2", "znver5", "skylake-avx512"): what numba compiles a
    native kernel for."""
    try:
        import llvmlite.binding as llvm

        return str(llvm.get_host_cpu_name())
    except Exception:  # pragma: no cover - llvmlite always ships with numba
        return None


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def _threads() -> dict[str, int | None]:
    out: dict[str, int | None] = {"torch": None, "numba": None}
    try:
        import torch

        out["torch"] = int(torch.get_num_threads())
    except ImportError:  # pragma: no cover - torch is a dependency
        pass
    try:
        import numba

        out["numba"] = int(numba.get_num_threads())
    except ImportError:  # pragma: no cover - numba is a dependency
        pass
    return out


def _gpu() -> str | None:
    try:
        import torch

        return str(torch.cuda.get_device_name(0)) if torch.cuda.is_available() else None
    except (ImportError, RuntimeError):  # pragma: no cover - no usable CUDA
        return None


def _kernel_cpu() -> str:
    """The CPU fpte's numba kernels are compiled for: ``x86-64-v3`` (the shipped kernels) or the
    host's own (`fpte._kernel_cache.choose_cpu_target`)."""
    try:
        from numba.core import config

        name = getattr(config, "CPU_NAME", None)
        if name:
            return str(name)
        import llvmlite.binding as ll

        return f"native ({ll.get_host_cpu_name()})"
    except ImportError:  # pragma: no cover - numba is a dependency
        return "none"


def machine_info() -> dict[str, Any]:
    """The machine, as a JSON-ready dict: CPU model, vector extensions, cores, threads, GPU,
    Python, platform, library versions, and the CPU the kernels are compiled for."""
    from fpte import __version__ as fpte_version

    model, flags = _cpuinfo()
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        usable = os.cpu_count() or 1
    return {
        "cpu_model": model or platform.processor() or platform.machine(),
        "cpu_id": _cpu_id(),
        "cpu_arch": _host_cpu_name(),
        "vector_extensions": {f: f in flags for f in VECTOR_FLAGS},
        "logical_cores": os.cpu_count(),
        "usable_cores": usable,
        "threads": _threads(),
        "gpu": _gpu(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "versions": {name: _version(name) for name in LIBRARIES},
        "fpte": fpte_version,
        "kernel_cpu": _kernel_cpu(),
    }


def with_machine(payload: dict[str, Any]) -> dict[str, Any]:
    """``payload`` with the `machine_info` under ``"machine"`` (a new dict)."""
    return {**payload, "machine": machine_info()}


def machine_line(info: dict[str, Any] | None = None) -> str:
    """One line naming the machine for a bench's printed header."""
    m = info or machine_info()
    ext = [f for f, on in m["vector_extensions"].items() if on and f in ("avx2", "avx512f", "avx512_bf16")]
    arch = ", ".join(x for x in (m.get("cpu_arch"), m.get("cpu_id")) if x)
    name = f"{m['cpu_model']} ({arch})" if arch else m["cpu_model"]
    return (
        f"{name}, {m['usable_cores']} cores, {'/'.join(ext) or 'no AVX2'}; "
        f"torch {m['versions']['torch']}, numba {m['versions']['numba']}, mujoco {m['versions']['mujoco']}"
        + (f"; kernels for {m['kernel_cpu']}" if m.get("kernel_cpu") else "")
    )

"""fpte's kernel cache: a cached kernel is current exactly while the kernel modules it is built
from are; every kernel is filed by fpte's locator; the shipped kernels are the sources' and load
without a compile where the CPU runs them."""

from __future__ import annotations

import ast
import json
import os
import pickle
import subprocess
import sys
import types
from pathlib import Path

import pytest

from fpte import _kernel_cache as kc


def _package(tmp: Path, name: str = "pkg") -> Path:
    root = tmp / name
    files = {
        "a.py": "from numba import njit\nfrom pkg.b import g\nfrom pkg import c\n\n"
        "@njit(cache=True)\ndef f(x):\n    return g(x)\n",
        "b.py": "from numba import njit\n\nK = 2.0\n\n@njit\ndef g(x):\n    return K * x\n",
        "c.py": "SETTING = 1\n",
        "sub/__init__.py": "",
        "sub/d.py": "from ..b import g\nfrom numba import njit\n\n@njit\ndef h(x):\n    return g(x)\n",
    }  # fmt: skip
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return root


def test_the_stamp_follows_the_kernel_modules_a_kernel_imports(tmp_path: Path) -> None:
    root = _package(tmp_path)
    kc._imported_files.cache_clear()
    kc._is_kernel_module.cache_clear()
    assert [p.name for p in kc.kernel_modules(root)] == ["a.py", "b.py", "d.py"]
    stamp = kc.kernel_stamp(root / "a.py", root)
    os.utime(root / "a.py", ns=(1, 1))  # a touch is not a change
    (root / "c.py").write_text("SETTING = 2\n")  # not a kernel module: nothing compiled reads it
    kc._imported_files.cache_clear()
    kc._is_kernel_module.cache_clear()
    assert kc.kernel_stamp(root / "a.py", root) == stamp
    other = _package(tmp_path / "elsewhere")  # the same sources at another path
    assert kc.kernel_stamp(other / "a.py", other) == stamp
    b = root / "b.py"
    b.write_text(b.read_text().replace("K = 2.0", "K = 3.0"))  # a constant the kernel freezes
    kc._imported_files.cache_clear()
    kc._is_kernel_module.cache_clear()
    assert kc.kernel_stamp(root / "a.py", root) != stamp
    # a relative import from a sub-package reaches b.py as well
    assert (root / "b.py") in kc._closure((root / "sub" / "d.py").resolve(), root.resolve())


def _kernel_modules_imported() -> dict[Path, types.ModuleType]:
    import importlib

    out = {}
    for p in kc.kernel_modules():
        name = "fpte." + ".".join(p.relative_to(kc._ROOT).with_suffix("").parts)
        out[p] = importlib.import_module(name)
    return out


def _dispatchers(mod: types.ModuleType) -> list:
    from numba.core.registry import CPUDispatcher

    return [v for v in vars(mod).values() if isinstance(v, CPUDispatcher) and v.__module__ == mod.__name__]


def test_every_cached_kernel_is_filed_by_fptes_locator() -> None:
    pytest.importorskip("numba")
    mods = _kernel_modules_imported()
    assert len(mods) >= 9
    cached = 0
    for path, mod in mods.items():
        for d in _dispatchers(mod):
            cache = d._cache
            if type(cache).__name__ == "NullCache":
                continue  # not cache=True: compiled into the kernels that call it
            cached += 1
            loc = cache._impl.locator
            assert type(loc).__name__ == "FpteKernelLocator", (mod.__name__, d.__name__)
            assert Path(loc.get_cache_path()).parent == kc.cache_root()
            assert loc.get_source_stamp() == kc.kernel_stamp(path)
    assert cached >= 20


def _global_names(code: types.CodeType) -> set[str]:
    names = set(code.co_names)
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            names |= _global_names(c)
    return names


def test_kernels_read_globals_only_from_kernel_modules() -> None:
    """A constant or function a kernel reads is frozen into its compiled code, so it must come
    from a file in the kernel's stamp: its own module, another kernel module, or outside fpte."""
    pytest.importorskip("numba")
    kernel_files = {p.resolve() for p in kc.kernel_modules()}
    for path, mod in _kernel_modules_imported().items():
        origin: dict[str, str] = {}
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("fpte"):
                for a in node.names:
                    origin[a.asname or a.name] = node.module
        for d in _dispatchers(mod):
            for name in _global_names(d.py_func.__code__) & set(origin):
                src = kc._module_file(origin[name], kc._ROOT)
                sub = kc._module_file(f"{origin[name]}.{name}", kc._ROOT)
                where = f"{mod.__name__}.{d.__name__} reads {name} from {origin[name]}"
                assert (src is not None and src.resolve() in kernel_files) or sub is not None, (
                    f"{where}, which is not a kernel module"
                )


def test_the_shipped_kernels_are_the_sources() -> None:
    man = kc.shipped_manifest()
    assert man is not None, "no shipped kernels: run python scripts/ship_kernels.py"
    assert man["cpu"] == kc.PORTABLE_CPU
    shipped = man["modules"]
    wanted = {str(p.relative_to(kc._ROOT)) for p in kc.kernel_modules()}
    assert set(shipped) == wanted
    stale = [rel for rel, e in shipped.items() if e["stamp"] != kc.kernel_stamp(kc._ROOT / rel)]
    assert not stale, f"shipped kernels of {stale} are stale: run python scripts/ship_kernels.py and commit"
    for rel, e in shipped.items():
        sub = kc.SHIPPED_DIR / kc._subdir(kc._ROOT / rel)
        for index in e["indexes"]:
            assert (sub / index).is_file()
            assert list(sub.glob(index.removesuffix(".nbi") + ".*.nbc")), index


def _write_index(path: Path, stamp: str, version: str) -> None:
    with open(path, "wb") as f:
        pickle.dump(version, f)
        f.write(pickle.dumps((stamp, {})))


def test_seed_copies_current_shipped_kernels_and_nothing_else(tmp_path: Path) -> None:
    numba = pytest.importorskip("numba")
    root = _package(tmp_path)
    kc._imported_files.cache_clear()
    kc._is_kernel_module.cache_clear()
    stamp = kc.kernel_stamp(root / "a.py", root)
    shipped = tmp_path / "shipped"
    (shipped / "fpte").mkdir(parents=True)
    index = "a.f-5.py311.nbi"
    _write_index(shipped / "fpte" / index, stamp, numba.__version__)
    (shipped / "fpte" / "a.f-5.py311.1.nbc").write_bytes(b"code")
    man = {"numba": numba.__version__, "python": kc._python_tag(), "cpu": kc.PORTABLE_CPU,
           "modules": {"a.py": {"stamp": stamp, "indexes": [index]}}}  # fmt: skip
    (shipped / kc.SHIPPED_MANIFEST).write_text(json.dumps(man))
    cache = tmp_path / "cache"
    cache.mkdir()
    assert kc.seed(root / "a.py", cache, shipped=shipped, root=root) == 1
    assert (cache / index).read_bytes() == (shipped / "fpte" / index).read_bytes()
    assert (cache / "a.f-5.py311.1.nbc").read_bytes() == b"code"
    assert kc.seed(root / "a.py", cache, shipped=shipped, root=root) == 0  # already current
    # a stale entry of the cache's own is replaced; a stale shipped set is never copied
    _write_index(cache / index, "old", numba.__version__)
    assert kc.seed(root / "a.py", cache, shipped=shipped, root=root) == 1
    (root / "b.py").write_text((root / "b.py").read_text() + "\n# changed\n")
    kc._imported_files.cache_clear()
    kc._is_kernel_module.cache_clear()
    _write_index(cache / index, "old", numba.__version__)
    assert kc.seed(root / "a.py", cache, shipped=shipped, root=root) == 0
    man["numba"] = "0.0.0"  # kernels of another numba are never copied
    (shipped / kc.SHIPPED_MANIFEST).write_text(json.dumps(man))
    assert kc.seed(root / "a.py", tmp_path / "cache2", shipped=shipped, root=root) == 0


def _python(code: str, env: dict[str, str]) -> str:
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip()


def _clean_env(tmp_path: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_CPU", "FPTE_KERNEL"))}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba")
    env.update(extra)
    return env


def test_the_cpu_target_is_portable_where_the_cpu_runs_it(tmp_path: Path) -> None:
    show = "import os, fpte, numba.core.config as c; print(os.environ.get('NUMBA_CPU_NAME'), c.CPU_NAME)"
    want = kc.PORTABLE_CPU if kc._host_has_v3() else None
    assert _python(show, _clean_env(tmp_path)) == f"{want} {want}"
    assert _python(show, _clean_env(tmp_path, FPTE_KERNEL_CPU="native")) == "None None"
    assert _python(show, _clean_env(tmp_path, NUMBA_CPU_NAME="generic")) == "generic generic"
    # once `fpte warmup` compiled the host's own kernels into this cache, they are preferred
    env = _clean_env(tmp_path)
    mark = "from fpte import _kernel_cache as kc; kc.mark_native(); print(kc.native_kernels_cached())"
    assert _python(mark, env) == "True"
    assert _python(show, env) == "None None"
    assert _python(show, dict(env, FPTE_KERNEL_CPU="portable")) == f"{want} {want}"
    path = tmp_path / "numba" / "fpte" / kc.NATIVE_MARK
    path.write_text(path.read_text().replace('"digest": "', '"digest": "0'))  # other sources
    assert _python(show, env) == f"{want} {want}"


def test_a_fresh_cache_loads_the_shipped_kernels_without_compiling(tmp_path: Path) -> None:
    numba = pytest.importorskip("numba")
    man = kc.shipped_manifest()
    usable = man is not None and (man["numba"], man["python"]) == (numba.__version__, kc._python_tag())
    if not kc._host_has_v3() or not usable:
        pytest.skip("the shipped kernels are not for this CPU, numba or Python")
    code = (
        "from fpte.pipeline.warmup import warm_up\n"
        "r = warm_up(('kinematics',))\n"
        "print(len(r.compiled))\n"
    )  # fmt: skip
    assert _python(code, _clean_env(tmp_path)) == "0"
    assert any((tmp_path / "numba" / "fpte" / "robot").glob("numba_kinematics.palm_poses-*.nbi"))
    # with the host's own CPU target the same fresh cache has nothing to load: it compiles
    assert int(_python(code, _clean_env(tmp_path / "native", FPTE_KERNEL_CPU="native"))) >= 1

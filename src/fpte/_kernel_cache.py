"""Where fpte's numba kernels are cached, when a cached kernel is current, and the kernels fpte ships.

fpte's compiled kernels live in nine *kernel modules* (the files that define ``njit``
functions). Three things decide whether a process compiles them or loads them:

- **The cache folder** (`cache_root`): ``$NUMBA_CACHE_DIR/fpte`` where that is set, else
  ``$FPTE_CACHE_DIR/kernels`` (``~/.cache/fpte/kernels``), one sub-folder per source folder
  named by its path inside the package (``planning_fabrics``), so a second install, a
  reinstall or a container at another path finds the same entries. numba's own locators would
  name the folder by a hash of the absolute source path.
- **The stamp** (`kernel_stamp`): numba keeps a cached kernel only while the stamp it was saved
  with equals the source's. numba stamps the defining file alone, but a kernel inlines functions
  and freezes constants of the kernel modules it imports (the fabrics rollout inlines the
  distance code of `planning/collision/cpu.py` and the object grid), so fpte's stamp is a digest
  of the contents of the defining file and of every kernel module it imports, transitively. An
  edit anywhere in that closure recompiles; an edit elsewhere, a touch or a new path does not.
  Kernels read globals only from kernel modules (`tests/test_kernel_cache.py` checks every one).
- **The CPU** (`choose_cpu_target`): numba compiles for the host CPU by name and features and
  keys each entry by them, so a cache made on one CPU model is of no use on another. On an
  x86-64 CPU with AVX2 and FMA (x86-64-v3: Intel since Haswell, AMD since Excavator and every
  Zen), fpte has numba compile for that level instead (``NUMBA_CPU_NAME=x86-64-v3``), which is
  what lets the package ship its kernels compiled: `seed` copies them from
  ``fpte/assets/kernels`` into the cache folder before numba looks, when the shipped stamp
  equals the installed sources' and numba and Python are the versions they were compiled with
  (`SHIPPED_MANIFEST`). ``FPTE_KERNEL_CPU=native`` compiles for the host instead (once per
  machine, about a minute and a half on a 2-core CPU), as does any CPU without AVX2 or a
  process that set ``NUMBA_CPU_NAME`` itself; after `fpte warmup` compiled the host's own
  kernels into the cache (`mark_native`), later processes on that CPU use those.

`scripts/ship_kernels.py` compiles the shipped set (`fpte warmup` in a fresh cache) and writes
its manifest; `tests/test_kernel_cache.py` fails while the shipped stamps are not the sources'.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import json
import os
import platform
import shutil
import sys
from pathlib import Path

__all__ = [
    "PORTABLE_CPU",
    "SHIPPED_DIR",
    "cache_root",
    "choose_cpu_target",
    "install",
    "compiling_for_host",
    "kernel_modules",
    "kernel_stamp",
    "mark_native",
    "native_kernels_cached",
    "seed",
    "shipped_manifest",
]

_ROOT = Path(__file__).resolve().parent
SHIPPED_DIR = _ROOT / "assets" / "kernels"
SHIPPED_MANIFEST = "manifest.json"
PORTABLE_CPU = "x86-64-v3"
# x86-64-v3 as /proc/cpuinfo names it (lzcnt is "abm" there); v2's sse4_2/popcnt/cx16 included
_V3_CPUINFO = tuple("avx avx2 bmi1 bmi2 f16c fma abm movbe xsave popcnt sse4_2 ssse3 cx16".split())
_V3_LLVM = tuple("avx avx2 bmi bmi2 f16c fma lzcnt movbe xsave popcnt sse4.2 ssse3 cx16".split())


def _host_has_v3() -> bool:
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return False
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    flags = set(line.split(":", 1)[1].split())
                    return all(x in flags for x in _V3_CPUINFO)
    except OSError:
        pass
    try:  # not Linux: ask LLVM, as numba does
        import llvmlite.binding as ll

        feats = ll.get_host_cpu_features()
        return all(feats.get(x, False) for x in _V3_LLVM)
    except Exception:  # pragma: no cover - no llvmlite: numba is missing too
        return False


def _host_id() -> str:
    """The CPU model and its features, as the kernel cache tells CPUs apart."""
    h = hashlib.sha256(platform.machine().encode())
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(("model name", "flags")):
                    h.update(line.encode())
                if line.strip() == "":
                    break  # the first processor's block
    except OSError:
        h.update(platform.processor().encode())
    return h.hexdigest()


def _numba_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("numba")
    except PackageNotFoundError:  # pragma: no cover - numba is a dependency
        return ""


def _files_digest(rels: list[str], root: Path = _ROOT) -> str:
    h = hashlib.sha256()
    for rel in rels:
        try:
            h.update(rel.encode() + b"\0" + hashlib.sha256((root / rel).read_bytes()).digest())
        except OSError:
            return ""
    return h.hexdigest()


NATIVE_MARK = "native.json"


def mark_native() -> Path:
    """Record in the cache that it holds kernels compiled for this host's own CPU (what `fpte
    warmup` compiles), for these kernel sources and this numba: later processes then use them
    (`choose_cpu_target`) instead of the shipped x86-64-v3 ones."""
    rels = [str(p.relative_to(_ROOT)) for p in kernel_modules()]
    mark = {"host": _host_id(), "numba": _numba_version(), "modules": rels, "digest": _files_digest(rels)}
    path = cache_root() / NATIVE_MARK
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(mark))
    os.replace(tmp, path)
    return path


def native_kernels_cached() -> bool:
    """Whether the cache holds kernels `fpte warmup` compiled for this CPU, these kernel
    sources and this numba (`mark_native`)."""
    try:
        mark = json.loads((cache_root() / NATIVE_MARK).read_text())
    except (OSError, ValueError):
        return False
    return (
        mark.get("host") == _host_id()
        and mark.get("numba") == _numba_version()
        and mark.get("digest") == _files_digest(list(mark.get("modules", [])))
    )


def choose_cpu_target() -> str | None:
    """Choose the CPU numba compiles fpte's kernels for, before numba compiles anything (fpte
    calls this when it is imported; the choice goes to child processes too): returns the CPU
    name set, or None where numba compiles for the host.

    ``FPTE_KERNEL_CPU``: ``native`` compiles for the host; ``portable`` uses `PORTABLE_CPU`
    (the shipped kernels) where the host runs it; unset, the host's own kernels where `fpte
    warmup` compiled them for this CPU and these sources (`native_kernels_cached`: about 10 %
    faster plans at K = 512 on a Zen 2, docs/planning.md), else the shipped ones. A process that
    set ``NUMBA_CPU_NAME`` itself keeps it."""
    mode = os.environ.get("FPTE_KERNEL_CPU", "auto").strip().lower()
    if mode == "native":
        return None
    if os.environ.get("NUMBA_CPU_NAME"):
        return os.environ["NUMBA_CPU_NAME"] if os.environ["NUMBA_CPU_NAME"] == PORTABLE_CPU else None
    if not _host_has_v3() or (mode != "portable" and native_kernels_cached()):
        return None
    os.environ["NUMBA_CPU_NAME"] = PORTABLE_CPU
    os.environ.setdefault("NUMBA_CPU_FEATURES", "")
    cfg = sys.modules.get("numba.core.config")
    if cfg is not None:  # numba was imported first: its config has read the environment already
        cfg.CPU_NAME = PORTABLE_CPU  # type: ignore[attr-defined]
        cfg.CPU_FEATURES = os.environ["NUMBA_CPU_FEATURES"]  # type: ignore[attr-defined]
    return PORTABLE_CPU


def compiling_for_host() -> bool:
    """Whether this process's numba compiles for the host's own CPU."""
    from numba.core import config

    return config.CPU_NAME is None  # type: ignore[attr-defined]


def cache_root() -> Path:
    """The folder fpte's kernels are cached in (``$NUMBA_CACHE_DIR/fpte``, else
    ``$FPTE_CACHE_DIR/kernels``, else ``$XDG_CACHE_HOME/fpte/kernels``, else ``~/.cache/fpte/kernels``)."""
    env = os.environ.get("NUMBA_CACHE_DIR", "")
    if env:
        return Path(env) / "fpte"
    from fpte._paths import cache_dir

    return cache_dir() / "kernels"


def _subdir(py_file: Path, root: Path = _ROOT) -> str:
    rel = py_file.resolve().parent.relative_to(root.resolve())
    return "_".join(rel.parts) or "fpte"


def _module_file(name: str, root: Path) -> Path | None:
    parts = name.split(".")
    if parts[0] != root.name:
        return None
    base = root.joinpath(*parts[1:])
    for p in (base.with_suffix(".py"), base / "__init__.py"):
        if p.is_file():
            return p
    return None


@functools.cache
def _imported_files(py_file: Path, root: Path) -> tuple[Path, ...]:
    """The package's files a module imports (``from X import a``: X and X.a where a is a
    module), without the parents' ``__init__`` files Python runs on the way."""
    tree = ast.parse(py_file.read_text(), filename=str(py_file))
    pkg = py_file.parent.relative_to(root.parent).parts
    out: set[Path] = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = pkg[: len(pkg) - node.level + 1]
                mod = ".".join(base_parts + ((node.module,) if node.module else ()))
            else:
                mod = node.module or ""
            names = [mod] + [f"{mod}.{a.name}" for a in node.names]
        for n in names:
            p = _module_file(n, root)
            if p is not None and p != py_file:
                out.add(p)
    return tuple(sorted(out))


def _decorator_name(node: ast.expr) -> str:
    if isinstance(node, ast.Call):
        node = node.func
    if isinstance(node, ast.Attribute):
        return node.attr
    return node.id if isinstance(node, ast.Name) else ""


@functools.cache
def _is_kernel_module(py_file: Path) -> bool:
    """Whether the file defines a function decorated by numba's ``njit`` or ``jit``."""
    tree = ast.parse(py_file.read_text(), filename=str(py_file))
    return any(
        _decorator_name(d) in ("njit", "jit")
        for node in ast.walk(tree)
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
        for d in node.decorator_list
    )


def kernel_modules(root: Path = _ROOT) -> list[Path]:
    """The files under ``root`` that define compiled kernels (functions decorated by ``njit``)."""
    return sorted(p for p in root.rglob("*.py") if "assets" not in p.parts and _is_kernel_module(p))


def _closure(py_file: Path, root: Path) -> list[Path]:
    seen = {py_file}
    todo = [py_file]
    while todo:
        for dep in _imported_files(todo.pop(), root):
            if dep not in seen and _is_kernel_module(dep):
                seen.add(dep)
                todo.append(dep)
    return sorted(seen)


def kernel_stamp(py_file: str | Path, root: Path = _ROOT) -> str:
    """A digest of the contents of ``py_file`` and of every kernel module it imports,
    transitively (paths relative to ``root``): what a cached kernel of ``py_file`` was built from."""
    py_file, root = Path(py_file).resolve(), root.resolve()
    h = hashlib.sha256()
    for p in _closure(py_file, root):
        h.update(str(p.relative_to(root)).encode() + b"\0")
        h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def _python_tag() -> str:
    return f"py{sys.version_info[0]}{sys.version_info[1]}{getattr(sys, 'abiflags', '')}"


def shipped_manifest(shipped: Path = SHIPPED_DIR) -> dict | None:
    """The shipped kernels' manifest (numba and Python versions, CPU, stamp and files per
    kernel module), or None where the package ships none."""
    try:
        return json.loads((shipped / SHIPPED_MANIFEST).read_text())
    except (OSError, ValueError):
        return None


def _index_stamp(path: Path) -> object:
    import pickle

    try:
        with open(path, "rb") as f:
            pickle.load(f)  # numba's version
            stamp, _ = pickle.loads(f.read())
        return stamp
    except Exception:
        return None


def _copy(src: Path, dst: Path) -> None:
    tmp = dst.with_name(f"{dst.name}.{os.getpid()}.tmp")
    shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def seed(py_file: str | Path, cache_path: Path, *, shipped: Path = SHIPPED_DIR, root: Path = _ROOT) -> int:
    """Copy the shipped compiled kernels of ``py_file`` into ``cache_path`` where they are
    current (the shipped stamp is the sources', numba and Python are the versions they were
    compiled with) and the cache holds no current entry of its own; returns how many index
    files were copied. Data files are copied before their index, each by an atomic rename, so
    a process reading the cache meanwhile sees the old entry or the new one."""
    man = shipped_manifest(shipped)
    if man is None:
        return 0
    try:
        import numba

        numba_version = numba.__version__
    except ImportError:  # pragma: no cover - numba is a dependency
        return 0
    if man.get("numba") != numba_version or man.get("python") != _python_tag():
        return 0
    py_file, root = Path(py_file).resolve(), root.resolve()
    rel = str(py_file.relative_to(root))
    entry = man.get("modules", {}).get(rel)
    stamp = kernel_stamp(py_file, root)
    if not entry or entry.get("stamp") != stamp:
        return 0
    src_dir = shipped / _subdir(py_file, root)
    copied = 0
    for index in entry.get("indexes", []):
        dst = cache_path / index
        if dst.exists() and _index_stamp(dst) == stamp:
            continue  # this cache already has current entries of its own
        base = index.removesuffix(".nbi")
        try:
            for data in sorted(src_dir.glob(f"{base}.*.nbc")):
                _copy(data, cache_path / data.name)
            _copy(src_dir / index, dst)
            copied += 1
        except OSError:
            continue
    return copied


_installed = False


def install() -> None:
    """Put fpte's cache locator first in numba's list (once per process): every kernel module
    calls this before it defines a kernel, so numba files fpte's kernels under `cache_root`
    with `kernel_stamp`, seeded from the shipped kernels."""
    global _installed
    if _installed:
        return
    _installed = True
    from numba.core import caching

    class FpteKernelLocator(caching._CacheLocator):
        """numba's cache locator for fpte's kernel modules (the module docstring)."""

        _seeded: set[str] = set()

        def __init__(self, py_func, py_file: str) -> None:  # type: ignore[no-untyped-def]
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = str(cache_root() / _subdir(Path(py_file)))

        def get_cache_path(self) -> str:
            return self._cache_path

        def get_source_stamp(self) -> str:
            return kernel_stamp(self._py_file)

        def get_disambiguator(self) -> str:
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func, py_file):  # type: ignore[no-untyped-def]
            try:
                Path(py_file).resolve().relative_to(_ROOT)
            except ValueError:
                return None  # not fpte's: numba's own locators
            self = cls(py_func, py_file)
            try:
                self.ensure_cache_path()
            except OSError:
                return None  # a cache we cannot write: numba's own fallbacks
            if py_file not in cls._seeded:
                cls._seeded.add(py_file)
                seed(py_file, Path(self._cache_path))
            return self

    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # type: ignore[attr-defined]
    impl._locator_classes.insert(0, FpteKernelLocator)

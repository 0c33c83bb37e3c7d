"""Keep numba's cache of fpte's kernels in step with fpte's sources.

numba keys a cached kernel by the source file that defines it (path, modification time and
size), not by the files of the functions it calls or inlines: a kernel in
`planning/fabrics/cpu.py` inlines distance code from `planning/collision/cpu.py` and the object
grid, and an edit there, or an upgrade that changed only those files, would leave the cached
rollout running the old code without a word. So, once per process, before any kernel is
loaded, `invalidate_stale_kernels` stamps the package's Python sources (every file's relative
path, size and modification time); where the stamp differs from the one saved beside the cache,
it removes every cached fpte kernel from each place numba may have put one (the package's
``__pycache__`` folders, ``NUMBA_CACHE_DIR``, numba's user-wide cache) and saves the new stamp.
The next call of each kernel then compiles it anew (`fpte warmup` does that ahead of time).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

__all__ = ["cache_dirs", "invalidate_once", "invalidate_stale_kernels", "sources_stamp"]

_ROOT = Path(__file__).resolve().parent
_STAMP_NAME = "fpte-kernel-sources.stamp"
_done = False


def sources_stamp(root: Path = _ROOT) -> str:
    """A digest of every Python source under ``root`` (relative path, size, mtime)."""
    h = hashlib.sha1()
    for p in sorted(root.rglob("*.py")):
        try:
            st = p.stat()
        except OSError:
            continue
        h.update(f"{p.relative_to(root)}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def _subpath(source_dir: Path) -> str:
    # numba's own reduction of a source folder to a cache folder name (its cache locators)
    return "_".join([source_dir.name, hashlib.sha1(str(source_dir).encode()).hexdigest()])


def cache_dirs(root: Path = _ROOT) -> list[Path]:
    """Every folder where numba may keep a cached kernel of a module under ``root``."""
    dirs = {p.parent for p in root.rglob("*.py")}
    out = [d / "__pycache__" for d in sorted(dirs)]
    bases = []
    env = os.environ.get("NUMBA_CACHE_DIR", "")
    if env:
        bases.append(Path(env))
    try:
        from numba.misc.appdirs import AppDirs

        bases.append(Path(AppDirs(appname="numba", appauthor=False).user_cache_dir))
    except Exception:  # pragma: no cover - numba's layout moved; the in-tree folders remain
        pass
    for base in bases:
        out += [base / _subpath(d) for d in sorted(dirs)]
    return out


def _stamp_file(root: Path) -> Path:
    env = os.environ.get("NUMBA_CACHE_DIR", "")
    if env:
        return Path(env) / f"{_STAMP_NAME}.{hashlib.sha1(str(root).encode()).hexdigest()[:12]}"
    return root / "__pycache__" / _STAMP_NAME


def invalidate_stale_kernels(root: Path = _ROOT) -> int:
    """Remove fpte's cached kernels when the sources changed since they were saved; returns
    how many cache files were removed (0: the cache matched, or could not be written)."""
    stamp = sources_stamp(root)
    where = _stamp_file(root)
    try:
        if where.read_text() == stamp:
            return 0
    except OSError:
        pass
    removed = 0
    for d in cache_dirs(root):
        if not d.is_dir():
            continue
        for f in list(d.glob("*.nbi")) + list(d.glob("*.nbc")):
            try:
                f.unlink()
                removed += 1
            except OSError:
                continue
    try:  # a read-only install: numba falls back to its user-wide cache, cleaned above
        where.parent.mkdir(parents=True, exist_ok=True)
        tmp = where.with_name(f"{where.name}.{os.getpid()}")
        tmp.write_text(stamp)
        tmp.replace(where)
    except OSError:
        pass
    return removed


def invalidate_once() -> None:
    """`invalidate_stale_kernels` on the first call in a process."""
    global _done
    if not _done:
        _done = True
        invalidate_stale_kernels()

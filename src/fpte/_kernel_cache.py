"""Keep numba's cache of fpte's kernels in step with fpte's sources.

numba keys a cached kernel by the source file that defines it (path, modification time and
size), not by the files of the functions it calls or inlines: a kernel in
`planning/fabrics/cpu.py` inlines distance code from `planning/collision/cpu.py` and the object
grid, and an edit there, or an upgrade that changed only those files, would leave the cached
rollout running the old code without a word. So, once per process, before any kernel is
loaded, `invalidate_stale_kernels` stamps the package's Python sources (every file's relative
path, size and modification time); where the stamp differs from the one saved beside the cache,
it removes every cached fpte kernel from the cache this process's numba uses (under
``NUMBA_CACHE_DIR`` where it is set, else the package's ``__pycache__`` folders and numba's
user-wide fallback) and saves the new stamp there. A process with another ``NUMBA_CACHE_DIR``
keeps its own stamp and leaves the other caches alone.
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


def _user_wide() -> Path | None:
    try:
        from numba.misc.appdirs import AppDirs

        return Path(AppDirs(appname="numba", appauthor=False).user_cache_dir)
    except Exception:  # pragma: no cover - numba's layout moved; the in-tree folders remain
        return None


def cache_dirs(root: Path = _ROOT) -> list[Path]:
    """Every folder where this process's numba may keep a cached kernel of a module under
    ``root``: under ``NUMBA_CACHE_DIR`` where it is set, else the ``__pycache__`` folders
    beside the sources and numba's user-wide fallback for folders it cannot write."""
    dirs = sorted({p.parent for p in root.rglob("*.py")})
    env = os.environ.get("NUMBA_CACHE_DIR", "")
    if env:
        return [Path(env) / _subpath(d) for d in dirs]
    out = [d / "__pycache__" for d in dirs]
    wide = _user_wide()
    if wide is not None:
        out += [wide / _subpath(d) for d in dirs]
    return out


def _stamp_file(root: Path) -> Path:
    # beside the cache this process uses: another process with another NUMBA_CACHE_DIR keeps
    # its own stamp and cleans only its own cache
    env = os.environ.get("NUMBA_CACHE_DIR", "")
    if env:
        return Path(env) / f"{_STAMP_NAME}.{hashlib.sha1(str(root).encode()).hexdigest()[:12]}"
    return root / "__pycache__" / _STAMP_NAME


def invalidate_stale_kernels(root: Path = _ROOT) -> int:
    """Remove fpte's cached kernels from the cache this process uses when the sources changed
    since they were saved; returns how many cache files were removed (0: the cache matched,
    or could not be written)."""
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

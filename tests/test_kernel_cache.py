"""numba's cache of fpte's kernels follows fpte's sources: a change to any source removes every
cached kernel (numba itself would keep a kernel whose inlined callee in another file changed)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from fpte._kernel_cache import _subpath, cache_dirs, invalidate_stale_kernels, sources_stamp


def _package(tmp: Path) -> Path:
    root = tmp / "pkg"
    for rel in ("a.py", "sub/b.py", "sub/c.py"):
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(f"# {rel}\n")
    return root


def _cached(root: Path) -> list[Path]:
    files = []
    for d in (root / "__pycache__", root / "sub" / "__pycache__"):
        d.mkdir(exist_ok=True)
        for name in ("k.f-10.py311.nbi", "k.f-10.py311.1.nbc"):
            (d / name).write_bytes(b"x")
            files.append(d / name)
    (root / "sub" / "__pycache__" / "b.cpython-311.pyc").write_bytes(b"x")  # not numba's
    return files


def test_a_source_change_removes_the_cached_kernels_once(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    root = _package(tmp_path)
    files = _cached(root)
    assert invalidate_stale_kernels(root) == len(files)  # no stamp yet: nothing is trusted
    assert not any(f.exists() for f in files)
    assert (root / "sub" / "__pycache__" / "b.cpython-311.pyc").exists()
    files = _cached(root)
    assert invalidate_stale_kernels(root) == 0  # the same sources: the cache is kept
    assert all(f.exists() for f in files)
    (root / "sub" / "c.py").write_text("# another inlined callee\n")
    assert invalidate_stale_kernels(root) == len(files)
    assert not any(f.exists() for f in files)


def test_numba_cache_dir_is_cleaned_and_holds_the_stamp(tmp_path: Path, monkeypatch) -> None:
    cache = tmp_path / "numba_cache"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(cache))
    root = _package(tmp_path)
    d = cache / _subpath(root / "sub")
    assert d in cache_dirs(root)
    d.mkdir(parents=True)
    (d / "k.f-1.py311.nbi").write_bytes(b"x")
    assert invalidate_stale_kernels(root) == 1
    assert not (d / "k.f-1.py311.nbi").exists()
    assert any(p.name.startswith("fpte-kernel-sources.stamp") for p in cache.iterdir())
    assert not (root / "__pycache__").exists()  # the stamp went to NUMBA_CACHE_DIR
    stamp = sources_stamp(root)
    os.utime(root / "a.py", ns=(1, 1))  # a touch alone changes the stamp, as it does numba's
    assert sources_stamp(root) != stamp


def test_the_cache_folders_are_numbas() -> None:
    caching = pytest.importorskip("numba.core.caching")
    here = Path(__file__).resolve()
    want = caching.UserProvidedCacheLocator.get_suitable_cache_subpath(str(here))
    assert _subpath(here.parent) == want


def test_a_process_with_its_own_cache_leaves_the_in_tree_cache_alone(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    root = _package(tmp_path)
    invalidate_stale_kernels(root)  # the in-tree cache is stamped
    files = _cached(root)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert invalidate_stale_kernels(root) == 0  # nothing of its own to remove yet
    assert all(f.exists() for f in files)  # and the in-tree kernels are kept
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    assert invalidate_stale_kernels(root) == 0 and all(f.exists() for f in files)

"""fpte's cache folder on this machine (mesh decompositions, compiled kernels)."""

from __future__ import annotations

import os
from pathlib import Path

CACHE_ENV = "FPTE_CACHE_DIR"


def cache_dir() -> Path:
    """fpte's cache folder: ``$FPTE_CACHE_DIR``, else ``$XDG_CACHE_HOME/fpte``, else ``~/.cache/fpte``."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "fpte"

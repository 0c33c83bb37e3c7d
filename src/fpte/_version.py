"""fpte's version, and the git commit of the source it runs from.

Every datagen job file (``generation.json``) and every model file records both
(``fpte_version``, ``fpte_commit``), so old data can be replayed with the fpte that wrote it
(releases are tagged ``v<version>``; see ``CHANGELOG.md``).

The version is ``pyproject.toml``'s when fpte runs from a checkout (installed editable, or on
``PYTHONPATH``: an editable install's metadata keeps the version of the day it was installed),
else the installed distribution's (`importlib.metadata`). The commit is
``git rev-parse HEAD`` of the checkout the package was imported from, with ``+dirty`` when tracked
files differ from it, and ``None`` where there is no git or no checkout (an installed wheel):
looking it up never fails.

`check_version_compatible` is the one rule for reading a file an fpte wrote: the same
major.minor version is required; the commit is informative only.
"""

from __future__ import annotations

import functools
import importlib.metadata
import re
import subprocess
from pathlib import Path

from fpte.errors import ConfigError

_SOURCE_ROOT = Path(__file__).resolve().parents[2]  # src/fpte/_version.py -> the checkout


def _pyproject_version() -> str | None:
    """``version = "..."`` of the checkout's pyproject.toml, when this file lies in one."""
    path = _SOURCE_ROOT / "pyproject.toml"
    try:
        import tomllib

        project = tomllib.loads(path.read_text())["project"]
    except (OSError, ValueError, KeyError):
        return None
    if project.get("name") != "fpte":
        return None
    return str(project.get("version")) if project.get("version") else None


def _installed_version() -> str | None:
    try:
        return importlib.metadata.version("fpte")
    except importlib.metadata.PackageNotFoundError:
        return None


@functools.cache
def package_version() -> str:
    """fpte's version: the source tree's ``pyproject.toml`` when fpte runs from a checkout (an
    editable install's metadata keeps the version it was installed at), else the installed
    distribution's."""
    return _pyproject_version() or _installed_version() or "0+unknown"


def _git(*args: str) -> subprocess.CompletedProcess[str] | None:
    try:
        return subprocess.run(
            ["git", "-C", str(_SOURCE_ROOT), *args], capture_output=True, text=True, timeout=5, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None


@functools.cache
def git_commit() -> str | None:
    """The commit fpte's source was checked out at (``+dirty`` if edited); None without git."""
    if not (_SOURCE_ROOT / "src" / "fpte").is_dir():
        return None
    head = _git("rev-parse", "HEAD")
    if head is None or head.returncode != 0 or not re.fullmatch(r"[0-9a-f]{40}", head.stdout.strip()):
        return None
    commit = head.stdout.strip()
    diff = _git("diff", "--quiet", "HEAD", "--", "src")
    return commit + "+dirty" if diff is not None and diff.returncode == 1 else commit


def version_stamp() -> dict[str, str | None]:
    """``{"fpte_version": ..., "fpte_commit": ...}``, as recorded in job and model files."""
    return {"fpte_version": package_version(), "fpte_commit": git_commit()}


VERSION_KEYS = ("fpte_version", "fpte_commit")


def _major_minor(version: str) -> tuple[int, int] | None:
    m = re.match(r"(\d+)\.(\d+)", version)
    return (int(m.group(1)), int(m.group(2))) if m else None


def check_version_compatible(recorded: str | None, what: str) -> None:
    """Refuse to continue ``what`` (e.g. a data job) that another major.minor version of fpte
    wrote; a file without a version was written before 0.20.0, when versions were first stamped."""
    if recorded is None:
        raise ConfigError(
            f"{what} records no fpte version: it was written before fpte 0.20.0; replay or continue "
            "it with the version that wrote it (git checkout v0.19.0 or older) or start a new one"
        )
    here = package_version()
    if _major_minor(str(recorded)) != _major_minor(here):
        raise ConfigError(
            f"{what} was written by fpte {recorded}, this is fpte {here}: continue it with fpte "
            f"{recorded} (git checkout v{recorded}) or start a new one"
        )


__version__ = package_version()

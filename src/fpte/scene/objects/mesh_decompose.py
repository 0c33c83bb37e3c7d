"""Convex decomposition of a closed solid (coacd) for MuJoCo, which collides with the convex
hull of every mesh geom; results cached by the mesh's hash.

coacd runs in a child process with a cap on its CPU time (so that a loaded machine does not
turn a decomposition into a timeout; the wall clock stops it at ten times the cap). Its time grows
with the faces and with its search settings, so the solid is decimated first
(`DECOMPOSE_MAX_FACES`) and run with `FAST_COACD`; when
that runs past the cap, a second try decimates further and searches less (`FASTER_COACD`), and only
when that too runs past the cap does the caller fall back to the convex hull. Every outcome,
timeouts included, is cached under :func:`cache_dir` (``$FPTE_CACHE_DIR``, else
``$XDG_CACHE_HOME/fpte`` or ``~/.cache/fpte``).
"""

from __future__ import annotations

import hashlib
import math
import os
import resource
import signal
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from fpte._paths import CACHE_ENV as CACHE_ENV
from fpte._paths import cache_dir
from fpte.errors import MeshError

_CACHE_VERSION = 3  # bump when the cached content or its meaning changes
# the cap is on coacd's CPU time (a loaded machine does not turn a 10 s run into a timeout); the
# wall clock stops it at this many times the cap
_WALL_FACTOR = 10.0


@dataclass(frozen=True)
class CoacdSettings:
    """One coacd try: the solid decimated to at most ``max_faces`` faces, coacd's concavity
    ``threshold``, at most ``max_convex_hull`` pieces, and its search effort (``resolution``
    samples, ``mcts_iterations``, ``mcts_nodes``, ``mcts_max_depth``)."""

    max_faces: int = 8000
    threshold: float = 0.08
    max_convex_hull: int = 16
    resolution: int = 2000
    mcts_iterations: int = 150
    mcts_nodes: int = 20
    mcts_max_depth: int = 3

    def key(self) -> str:
        return (
            f"{self.max_faces}:{self.threshold:.6g}:{self.max_convex_hull}:{self.resolution}:"
            f"{self.mcts_iterations}:{self.mcts_nodes}:{self.mcts_max_depth}"
        )


DECOMPOSE_MAX_FACES = 8000
# measured on the dev meshes (docs/meshes.md): the first try, then the one after a timeout
FAST_COACD = CoacdSettings(max_faces=DECOMPOSE_MAX_FACES, resolution=1000, mcts_iterations=60, mcts_nodes=12)
FASTER_COACD = CoacdSettings(
    max_faces=2000, threshold=0.12, resolution=500, mcts_iterations=25, mcts_nodes=8, mcts_max_depth=2
)

# run by the child process: decompose the mesh in argv[1] (npz) into argv[2] (npz)
_COACD_CHILD = """
import sys
import numpy as np
import coacd
if hasattr(coacd, "set_log_level"):
    coacd.set_log_level("error")
a = np.load(sys.argv[1])
pieces = coacd.run_coacd(coacd.Mesh(a["vertices"], a["faces"]), threshold=float(a["threshold"]),
                         max_convex_hull=int(a["max_convex_hull"]), resolution=int(a["resolution"]),
                         mcts_iterations=int(a["mcts_iterations"]), mcts_nodes=int(a["mcts_nodes"]),
                         mcts_max_depth=int(a["mcts_max_depth"]))
np.savez(sys.argv[2], *[np.asarray(v, dtype=np.float64) for v, _ in pieces])
"""


def _key(mesh: trimesh.Trimesh, settings: CoacdSettings, cap: float) -> str:
    h = hashlib.sha256()
    h.update(f"coacd:{_CACHE_VERSION}:{settings.key()}:{cap:.6g}".encode())
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return h.hexdigest()


def _read_pieces(z: np.lib.npyio.NpzFile) -> list[np.ndarray]:
    return [z[k] for k in sorted(z.files, key=lambda k: int(k.split("_")[1]))]


def decimated(mesh: trimesh.Trimesh, max_faces: int) -> trimesh.Trimesh:
    """``mesh``, or a quadric decimation of it to ``max_faces`` faces where it has more (coacd's
    time grows with the faces; its pieces are hulls at a tolerance far above what they add)."""
    if len(mesh.faces) <= max_faces:
        return mesh
    try:
        with np.errstate(all="ignore"):
            small = mesh.simplify_quadric_decimation(face_count=max_faces)
    except Exception:  # no fast_simplification, or it gave up: decompose the full mesh
        return mesh
    return small if len(small.faces) >= 4 else mesh


def _cpu_limit(seconds: float) -> Callable[[], None]:
    def limit() -> None:  # runs in the child before coacd starts
        cap = max(1, math.ceil(seconds))
        resource.setrlimit(resource.RLIMIT_CPU, (cap, cap + 1))

    return limit


def coacd_pieces(
    mesh: trimesh.Trimesh, settings: CoacdSettings, time_cap_s: float, label: str
) -> list[np.ndarray] | None:
    """coacd's convex pieces (vertex arrays) of ``mesh`` decimated as ``settings`` say, from the
    cache or a capped child process; None when the decomposition ran past ``time_cap_s`` seconds
    of CPU time (or ten times that of wall-clock time)."""
    small = decimated(mesh, settings.max_faces)
    folder = cache_dir() / "decompositions"
    path = folder / f"{_key(small, settings, time_cap_s)}.npz"
    if path.exists():
        try:
            with np.load(path) as z:
                return None if "timed_out" in z.files else _read_pieces(z)
        except (OSError, ValueError):
            pass  # a damaged cache entry is recomputed
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        src, dst = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(
            src,
            vertices=np.asarray(small.vertices, dtype=np.float64),
            faces=np.asarray(small.faces, dtype=np.int64),
            threshold=settings.threshold,
            max_convex_hull=settings.max_convex_hull,
            resolution=settings.resolution,
            mcts_iterations=settings.mcts_iterations,
            mcts_nodes=settings.mcts_nodes,
            mcts_max_depth=settings.mcts_max_depth,
        )
        try:
            done = subprocess.run(
                [sys.executable, "-c", _COACD_CHILD, str(src), str(dst)],
                timeout=_WALL_FACTOR * time_cap_s,
                check=False,
                capture_output=True,
                preexec_fn=_cpu_limit(time_cap_s),
            )
            if done.returncode in (-signal.SIGXCPU, -signal.SIGKILL):  # past the CPU-time cap
                raise subprocess.TimeoutExpired(done.args, time_cap_s)
            done.check_returncode()
        except subprocess.TimeoutExpired:
            np.savez(Path(tmp) / "timeout.npz", timed_out=np.array(True))
            os.replace(Path(tmp) / "timeout.npz", path)
            return None
        except subprocess.CalledProcessError as exc:
            raise MeshError(
                f"convex decomposition of {label} failed ({exc.stderr.decode(errors='replace')[-300:]}); "
                "load it with convex_decomposition='hull'"
            ) from exc
        with np.load(dst) as z:
            pieces = _read_pieces(z)
        os.replace(dst, path)  # atomic: a concurrent reader sees all or nothing
    return pieces

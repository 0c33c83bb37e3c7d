"""Run data-generation scenes as Ray tasks (the optional ``ray`` extra).

Each Ray worker process builds its `SceneGenerator` once and reuses it; the driver keeps a
bounded number of tasks in flight and yields results as they finish, and writes them itself,
so the cluster needs no shared file system.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from typing import Any

from fpte.errors import ConfigError


def ray_results(cfg: Any, todo: Sequence[int], workers: int, address: str) -> Iterator[tuple[int, Any]]:
    try:
        import ray
    except ImportError as exc:
        raise ConfigError("--ray needs the optional extra: pip install 'fpte[ray]'") from exc
    os.environ.setdefault("RAY_AUTH_MODE", "disabled")
    started_here = False
    if not ray.is_initialized():
        if address == "local":
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
        started_here = True
    try:
        remote = ray.remote(num_cpus=1)(_ray_scene)
        pending: dict[Any, int] = {}
        it = iter(todo)
        limit = 2 * max(1, int(ray.cluster_resources().get("CPU", workers)))
        for i in it:
            pending[remote.remote(cfg, i)] = i
            if len(pending) >= limit:
                break
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                i = pending.pop(ref)
                yield i, ray.get(ref)
                nxt = next(it, None)
                if nxt is not None:
                    pending[remote.remote(cfg, nxt)] = nxt
    finally:
        if started_here:
            ray.shutdown()


_GEN: Any = None


def _ray_scene(cfg: Any, scene_id: int) -> Any:
    global _GEN
    from fpte.data.generate import SceneGenerator, run_or_skip

    if _GEN is None or _GEN.cfg != cfg:
        _GEN = SceneGenerator(cfg)
    return run_or_skip(_GEN, scene_id)

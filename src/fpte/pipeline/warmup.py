"""Compile the planning core's numba kernels ahead of the first decision (`fpte warmup`).

The compiled kernels (`planning/collision`, `planning/fabrics`, `planning/trajopt`, the palm
IK, the kinematics, the heuristic's) are compiled on their first call and saved to fpte's
kernel cache (`fpte._kernel_cache`: ``$NUMBA_CACHE_DIR/fpte``, else ``~/.cache/fpte/kernels``);
later processes load them in a fraction of a second. On an x86-64-v3 CPU (AVX2 and FMA) with
the numba and Python the package's kernels were compiled with, the shipped kernels are copied
into that cache instead, and `warm_up` compiles nothing; elsewhere (another CPU family, another
numba, ``FPTE_KERNEL_CPU=native``) a fresh install would pay the compile inside its first
decision, and `warm_up` pays it ahead by running the stages a decision runs on the default
scene; `compile_notices` says which kernel is compiling while one does (`fpte demo` prints it).

A cached kernel is current while the contents of its file and of the kernel modules it imports
are (`fpte._kernel_cache.kernel_stamp`): an edit there recompiles it, a reinstall at another
path does not. The kernels' argument types are fixed where they enter (float64, int64, bool,
C-contiguous), so one decision compiles each kernel once.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from fpte._defaults import DEFAULT_GENERATOR, DEFAULT_OVERSAMPLE
from fpte.errors import ConfigError

WARMUP_STAGES = ("kinematics", "decision", "heuristic", "trajopt")
DEFAULT_STAGES = ("kinematics", "decision")


@dataclass(frozen=True)
class CompiledKernel:
    """One kernel numba compiled (a cache miss): its qualified name and seconds."""

    name: str
    seconds: float


@dataclass(frozen=True)
class WarmupResult:
    """What `warm_up` did: the kernels it had to compile (empty where the cache held them
    all), its wall time per stage and in all, and where numba's cache is."""

    compiled: tuple[CompiledKernel, ...]
    stage_s: dict[str, float]
    wall_s: float
    cache_dir: str


def numba_cache_dir() -> str:
    """Where fpte's kernels are cached (`fpte._kernel_cache.cache_root`)."""
    from fpte._kernel_cache import cache_root

    return str(cache_root())


def _kernel_name(dispatcher: object) -> str:
    py = getattr(dispatcher, "py_func", None)
    mod = getattr(py, "__module__", "?")
    return f"{mod.removeprefix('fpte.')}.{getattr(py, '__qualname__', '?')}"


@contextlib.contextmanager
def compile_notices(
    on_start: Callable[[str], None] | None = None, on_end: Callable[[str, float], None] | None = None
) -> Iterator[list[CompiledKernel]]:
    """Within the block, call ``on_start(name)`` when numba starts compiling a kernel (not one
    it loads from its cache) and ``on_end(name, seconds)`` when it is done; kernels compiled
    as part of another one's compile are folded into it. Yields the list of kernels compiled."""
    done: list[CompiledKernel] = []
    try:
        from numba.core import event
    except ImportError:  # pragma: no cover - numba is a dependency
        yield done
        return
    local = threading.local()

    class _Listener(event.Listener):  # type: ignore[misc]
        def on_start(self, ev: event.Event) -> None:
            depth = getattr(local, "depth", 0)
            local.depth = depth + 1
            if depth == 0:
                local.t0 = time.perf_counter()
                local.name = _kernel_name(ev.data["dispatcher"])
                if on_start is not None:
                    on_start(local.name)

        def on_end(self, ev: event.Event) -> None:
            local.depth -= 1
            if local.depth == 0:
                k = CompiledKernel(local.name, time.perf_counter() - local.t0)
                done.append(k)
                if on_end is not None:
                    on_end(k.name, k.seconds)

    with event.install_listener("numba:compile", _Listener()):
        yield done


def printed_notices(
    print_fn: Callable[[str], None] = print, hint: str = ""
) -> contextlib.AbstractContextManager[list[CompiledKernel]]:
    """`compile_notices` that prints a line when a kernel starts compiling (with ``hint``
    after its name) and one when it is done."""

    def start(name: str) -> None:
        print_fn(f"  compiling {name}{hint} ...")

    def end(name: str, seconds: float) -> None:
        print_fn(f"  compiled {name} in {seconds:.1f} s")

    return compile_notices(start, end)


def _stage_kinematics() -> None:
    """The forward kinematics and palm poses of the shipped robot (the cheapest stage)."""
    import numpy as np

    from fpte.robot import RobotModel
    from fpte.robot.core import robot_core

    robot = RobotModel.lbr4_allegro()
    core = robot_core(robot)
    q = np.tile(np.asarray(robot.q_home, dtype=np.float64), (2, 1))
    core.palm_poses(q)


def _stage_decision(generator: str, planner: str, k: int, strategies: tuple[str, ...]) -> None:
    """The demo's side-by-side on the default scene at a small K, executed in physics."""
    from fpte.bps import BasisPointSet, BpsConfig
    from fpte.pipeline.components import load_evaluator, make_proposer
    from fpte.pipeline.side_by_side import run_side_by_side
    from fpte.pipeline.strategy import StrategyConfig, make_strategy
    from fpte.robot import RobotModel
    from fpte.scene.scene import build_scene
    from fpte.scene.scene_config import ObjectPlacement, SceneConfig

    robot = RobotModel.lbr4_allegro()
    ev = load_evaluator("evaluator")
    proposer = make_proposer(generator, robot, ev, DEFAULT_OVERSAMPLE if generator != "heuristic" else 1)
    scene = build_scene(SceneConfig(objects=(ObjectPlacement("box_01"),), seed=0), robot=robot)
    cfg = StrategyConfig(k=k, planner=planner, seed=0)
    chosen = [make_strategy(s, proposer, ev, robot, config=cfg) for s in strategies]
    run_side_by_side(scene, chosen, BasisPointSet.from_config(BpsConfig()), seed=0)


def warm_up(
    stages: tuple[str, ...] = DEFAULT_STAGES,
    generator: str = DEFAULT_GENERATOR,
    planner: str = "fabrics",
    k: int = 32,
    strategies: tuple[str, ...] = ("fpte", "traditional"),
    progress: Callable[[str], None] | None = None,
) -> WarmupResult:
    """Run ``stages`` (of `WARMUP_STAGES`) so that numba compiles and caches what they call:
    ``kinematics`` (the forward kinematics), ``decision`` (the demo's strategies with
    ``generator`` and ``planner`` on the default scene at ``k``, executed: the collision
    checks, the planner, the goal IK, the execution's kinematics), ``heuristic`` (the same with
    the heuristic proposer, whose kernels the learned generators do not call), ``trajopt``
    (FPTE with the trajopt planner). Where this process compiles for the host's own CPU and
    the stages include the kinematics and the decision, the cache is marked as holding the
    host's kernels, which later processes then prefer to the shipped ones. ``progress``
    gets a line per stage and per compiled kernel."""
    bad = [s for s in stages if s not in WARMUP_STAGES]
    if bad:
        raise ConfigError(f"unknown warmup stage(s) {', '.join(bad)}; available: {', '.join(WARMUP_STAGES)}")
    say = progress or (lambda _line: None)
    t0 = time.perf_counter()
    stage_s: dict[str, float] = {}
    with printed_notices(say) if progress else compile_notices() as compiled:
        for stage in stages:
            say(f"warmup: {stage} ...")
            ts = time.perf_counter()
            if stage == "kinematics":
                _stage_kinematics()
            elif stage == "decision":
                _stage_decision(generator, planner, k, strategies)
            elif stage == "heuristic":
                _stage_decision("heuristic", planner, k, ("fpte",))
            else:
                _stage_decision(generator, "trajopt", k, ("fpte",))
            stage_s[stage] = time.perf_counter() - ts
    from fpte._kernel_cache import compiling_for_host, mark_native

    if compiling_for_host() and {"kinematics", "decision"} <= set(stages):
        mark_native()  # later processes use these kernels rather than the shipped ones
    return WarmupResult(tuple(compiled), stage_s, time.perf_counter() - t0, numba_cache_dir())

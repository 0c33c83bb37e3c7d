"""`fpte warmup`: compile the planning core's kernels now (at install, or on a new machine)."""

from __future__ import annotations

import argparse

from fpte._defaults import DEFAULT_GENERATOR
from fpte.cli._common import k_int, write_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    from fpte.pipeline.warmup import DEFAULT_STAGES, WARMUP_STAGES

    p = sub.add_parser(
        "warmup",
        help="compile and cache the numba kernels a decision runs, so the first decision does not",
    )
    p.add_argument(
        "--stages",
        default=",".join(DEFAULT_STAGES),
        help=f"comma-separated, of {', '.join(WARMUP_STAGES)} "
        "(heuristic: the heuristic proposer's kernels; trajopt: the trajopt planner's)",
    )
    p.add_argument("--generator", default=DEFAULT_GENERATOR, help="as `fpte demo --generator`")
    p.add_argument("--planner", default="fabrics", help="as `fpte demo --planner`")
    p.add_argument("--k", type=k_int, default=32, help="grasp targets of the warm-up decision")
    p.add_argument(
        "--cpu",
        choices=("native", "portable"),
        default="native",
        help="native (default): compile for this machine's CPU, the kernels later processes then use; "
        "portable: load or compile the x86-64-v3 kernels the package ships",
    )
    p.add_argument("--json", default=None, help="also write what was compiled as JSON")
    p.set_defaults(func=run)


def _target_differs(cpu: str) -> bool:
    from fpte._kernel_cache import compiling_for_host

    return compiling_for_host() != (cpu == "native")


def run(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from fpte._kernel_cache import PORTABLE_CPU
    from fpte.pipeline.components import check_planner
    from fpte.pipeline.warmup import warm_up

    check_planner(args.planner)
    import os

    if _target_differs(args.cpu) and not os.environ.get("FPTE_WARMUP_CHILD"):
        # numba's target is chosen when fpte is imported: a fresh process compiles for the other
        import subprocess
        import sys

        env = dict(os.environ, FPTE_KERNEL_CPU=args.cpu, FPTE_WARMUP_CHILD="1")
        if os.environ.get("NUMBA_CPU_NAME") == PORTABLE_CPU:
            env.pop("NUMBA_CPU_NAME", None)  # set by fpte's own choice in this process
            env.pop("NUMBA_CPU_FEATURES", None)
        return subprocess.run([sys.executable, "-m", "fpte.cli.main", *sys.argv[1:]], env=env).returncode
    stages = tuple(s.strip() for s in args.stages.split(",") if s.strip())
    res = warm_up(
        stages,
        generator=args.generator,
        planner=args.planner,
        k=args.k,
        progress=lambda m: print(m, flush=True),
    )
    compile_s = sum(c.seconds for c in res.compiled)
    if _target_differs(args.cpu):
        from numba.core import config

        target = config.CPU_NAME or "this CPU"
        print(f"warmup: compiled for {target}, not for --cpu {args.cpu} (NUMBA_CPU_NAME is set, or no AVX2)")
    print(
        f"warmup: {len(res.compiled)} kernels compiled ({compile_s:.1f} s), the rest loaded from the cache; "
        f"{res.wall_s:.1f} s in all; cache: {res.cache_dir}"
    )
    write_json(args.json, asdict(res))
    return 0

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
        help=f"comma-separated, of {', '.join(WARMUP_STAGES)} (heuristic: the heuristic proposer's kernels; trajopt: the trajopt planner's)",
    )
    p.add_argument("--generator", default=DEFAULT_GENERATOR, help="as `fpte demo --generator`")
    p.add_argument("--planner", default="fabrics", help="as `fpte demo --planner`")
    p.add_argument("--k", type=k_int, default=32, help="grasp targets of the warm-up decision")
    p.add_argument("--json", default=None, help="also write what was compiled as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from fpte.pipeline.components import check_planner
    from fpte.pipeline.warmup import warm_up

    check_planner(args.planner)
    stages = tuple(s.strip() for s in args.stages.split(",") if s.strip())
    res = warm_up(
        stages,
        generator=args.generator,
        planner=args.planner,
        k=args.k,
        progress=lambda m: print(m, flush=True),
    )
    compile_s = sum(c.seconds for c in res.compiled)
    print(
        f"warmup: {len(res.compiled)} kernels compiled ({compile_s:.1f} s), the rest loaded from the cache; "
        f"{res.wall_s:.1f} s in all; cache: {res.cache_dir}"
    )
    write_json(args.json, asdict(res))
    return 0

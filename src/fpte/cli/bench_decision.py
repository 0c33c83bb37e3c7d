"""`fpte bench decision`: one FPTE decision timed stage by stage, per proposer and K."""

from __future__ import annotations

import argparse

from fpte.cli._common import write_json
from fpte.experiments.machine import machine_line, with_machine


def add_parser(bsub: argparse._SubParsersAction) -> None:
    p = bsub.add_parser(
        "decision", help="observation -> BPS -> proposals -> plan all K -> evaluate -> choice, timed"
    )
    p.add_argument("--k", default="1,32,128", help="comma-separated K values")
    p.add_argument(
        "--proposers", default="cvae,diffusion,mdn,heuristic", help="comma-separated proposer names"
    )
    p.add_argument("--planner", default="fabrics")
    p.add_argument(
        "--planner-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a field of the planner's config (e.g. brake_range=0.03 for fabrics); repeatable",
    )
    p.add_argument(
        "--check-paths",
        default="best-first",
        help="the final path check: best-first (FPTE's default), all, or both comma-separated",
    )
    p.add_argument("--seed", type=int, default=0, help="scene seed")
    p.add_argument("--repeat", type=int, default=1, help="decisions per row; the median is kept")
    p.add_argument("--sample-k", type=int, default=512, help="also time sampling alone at this K (0: skip)")
    p.add_argument(
        "--weights",
        action="append",
        default=[],
        metavar="NAME=FILE",
        help="a weights file for a model (cvae, diffusion, mdn, evaluator), over --models",
    )
    p.add_argument(
        "--models",
        choices=("shipped", "fresh"),
        default="shipped",
        help="the models without --weights: the shipped ones (diffusion: the default generator, "
        "diffusion_d8) or freshly initialised ones, whose timings compare across weight versions",
    )
    p.add_argument(
        "--threads", type=int, default=0, help="torch intra-op threads (0: torch's default, OMP_NUM_THREADS)"
    )
    p.add_argument("--json", default=None)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import torch

    from fpte.errors import ConfigError
    from fpte.experiments.decision_bench import DecisionBenchConfig, format_report, run_decision_bench

    if args.threads > 0:
        torch.set_num_threads(args.threads)
    weights = []
    for w in args.weights:
        name, sep, path = w.partition("=")
        if not sep or not path:
            raise ConfigError(f"--weights expects NAME=FILE, got {w!r}")
        weights.append((name, path))
    cfg = DecisionBenchConfig(
        ks=tuple(int(k) for k in args.k.split(",") if k),
        proposers=tuple(p for p in args.proposers.split(",") if p),
        planner=args.planner,
        seed=args.seed,
        repeat=args.repeat,
        sample_k=args.sample_k,
        weights=tuple(weights),
        models=args.models,
        check_paths=tuple(c.strip() for c in args.check_paths.split(",") if c.strip()),
        planner_options=tuple(args.planner_option),
    )
    report = run_decision_bench(
        cfg, progress=lambda r: print(f"  {r.proposer} K={r.k}: {r.decision_s:.3f} s", flush=True)
    )
    print(format_report(report))
    print(f"machine: {machine_line()}")
    write_json(args.json, with_machine(report.to_dict()))
    return 0

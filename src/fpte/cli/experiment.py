"""`fpte experiment compare`: FPTE against the traditional pipeline on the same scenes."""

from __future__ import annotations

import argparse
from pathlib import Path

from fpte._defaults import DEFAULT_K
from fpte.cli._common import k_int, scenes_int, seed_int, write_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    e = sub.add_parser("experiment", help="the paper's experiments")
    esub = e.add_subparsers(dest="experiment_command", required=True)
    c = esub.add_parser("compare", help="grasp success of FPTE vs the traditional pipeline, same scenes")
    c.add_argument("--generator", required=True, help="generator model file, or 'heuristic'")
    c.add_argument("--evaluator", required=True, help="evaluator model file")
    c.add_argument(
        "--objects", default="train", help="object set (train, test, all) or comma-separated names"
    )
    c.add_argument("--scenes", type=scenes_int, default=20)
    c.add_argument("--strategies", default="fpte,traditional")
    c.add_argument("--k", type=k_int, default=DEFAULT_K, help="grasp targets per decision")
    c.add_argument("--planner", default="fabrics")
    c.add_argument("--max-plans", type=int, default=3, help="traditional: targets tried")
    c.add_argument("--seed", type=seed_int, default=0)
    c.add_argument("--quiet", action="store_true", help="no line per episode")
    c.add_argument("--json", default=None)
    c.set_defaults(func=run_compare_cmd)
    s = esub.add_parser(
        "sensitivity", help="evaluator precision on targets vs terminal grasps, by planner miss"
    )
    s.add_argument("--evaluator", required=True, help="evaluator model file")
    s.add_argument("--data", required=True, help="dataset directory (e.g. the validation split)")
    s.add_argument("--edges", default="0,0.005,0.01,0.02,0.05,inf", help="position-error bin edges, m")
    s.add_argument("--json", default=None)
    s.set_defaults(func=run_sensitivity_cmd)
    r = esub.add_parser("report", help="the paper's tables and figures, resumable -> docs/results.md")
    r.add_argument(
        "--results", required=True, help="results directory (one JSON line per episode; resumable)"
    )
    r.add_argument("--scenes-per-cell", type=scenes_int, default=30)
    r.add_argument("--generators", default="cvae,diffusion,mdn", help="shipped names, files or 'heuristic'")
    r.add_argument("--planners", default="fabrics,trajopt,teleport")
    r.add_argument("--evaluator", default="evaluator", help="shipped model name or .safetensors file")
    r.add_argument("--objects", default="test")
    r.add_argument("--studies", default="main,reach,abstain,env", help="any of main, reach, abstain, env")
    r.add_argument("--reach-cm", default="0.5,1,2,3,5")
    r.add_argument("--k", type=k_int, default=DEFAULT_K)
    r.add_argument(
        "--oversample", type=int, default=None, help="evaluator-guided sampling (default: 4, or the job's)"
    )
    r.add_argument("--seed", type=seed_int, default=0)
    r.add_argument("--workers", type=int, default=1)
    r.add_argument("--ray", default=None, metavar="ADDRESS")
    r.add_argument(
        "--doc", default="docs/results.md", help="the markdown written (figures in img/<its stem>/ beside it)"
    )
    r.add_argument("--no-progress", action="store_true")
    r.set_defaults(func=run_report_cmd)


def _csv(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def run_report_cmd(args: argparse.Namespace) -> int:
    from fpte.errors import ConfigError
    from fpte.experiments.report import ReportConfig, job_oversample, run_report, write_document

    try:
        reach = tuple(float(x) for x in _csv(args.reach_cm))
    except ValueError as exc:
        raise ConfigError(f"--reach-cm: comma-separated numbers, got {args.reach_cm!r}") from exc
    oversample = args.oversample
    if oversample is None:  # a job already in --results keeps its own
        oversample = job_oversample(args.results)
    cfg = ReportConfig(
        scenes_per_cell=args.scenes_per_cell,
        generators=_csv(args.generators),
        planners=_csv(args.planners),
        evaluator=args.evaluator,
        objects=args.objects,
        k=args.k,
        seed=args.seed,
        oversample=oversample,
        studies=_csv(args.studies),
        reach_cm=reach,
    )
    episodes = run_report(
        cfg, args.results, workers=args.workers, ray_address=args.ray, progress=not args.no_progress
    )
    for p in write_document(cfg, episodes, args.doc):
        print(f"wrote {p}")
    return 0


def run_compare_cmd(args: argparse.Namespace) -> int:
    import json

    from fpte.experiments import CompareConfig, EpisodeRow, format_summary, run_compare
    from fpte.models import GraspEvaluator, GraspGenerator, load_model
    from fpte.pipeline import GeneratorProposer, HeuristicProposer
    from fpte.robot import RobotModel

    robot = RobotModel.lbr4_allegro()
    ev = load_model(args.evaluator, kind="evaluator")
    assert isinstance(ev, GraspEvaluator)
    if args.generator == "heuristic":
        proposer: object = HeuristicProposer(robot)
    else:
        gen = load_model(Path(args.generator), kind="generator")
        assert isinstance(gen, GraspGenerator)
        proposer = GeneratorProposer(gen, robot)
    cfg = CompareConfig(
        objects=args.objects,
        n_scenes=args.scenes,
        strategies=tuple(s.strip() for s in args.strategies.split(",")),
        k=args.k,
        planner=args.planner,
        max_plans=args.max_plans,
        seed=args.seed,
    )

    def show(r: EpisodeRow) -> None:
        out = (
            "SUCCESS"
            if r.success
            else ("abstained" if r.abstained else ("failure" if r.executed else "no trajectory"))
        )
        print(
            f"scene {r.scene:3d} {r.object_name:16s} {r.strategy:12s} {out:13s} score {r.score:.2f} "
            f"plans {r.plan_calls} {r.wall_s:.1f} s",
            flush=True,
        )

    rep = run_compare(cfg, proposer, ev, progress=None if args.quiet else show, robot=robot)
    print(format_summary(rep.summary()))
    for e in rep.errors:
        print(f"error: {e}")
    print(f"{len(rep.rows)} episodes in {rep.seconds:.1f} s")
    if args.json:
        write_json(args.json, json.loads(rep.to_json()))
    return 0


def run_sensitivity_cmd(args: argparse.Namespace) -> int:
    import dataclasses

    from fpte.errors import ConfigError
    from fpte.experiments.sensitivity import evaluator_sensitivity
    from fpte.models import GraspEvaluator, load_model

    ev = load_model(args.evaluator, kind="evaluator")
    assert isinstance(ev, GraspEvaluator)
    try:
        edges = tuple(float(x) for x in args.edges.split(","))
    except ValueError as exc:
        raise ConfigError(f"--edges: comma-separated numbers, got {args.edges!r}") from exc
    rows = evaluator_sensitivity(ev, args.data, edges)
    print("position error       attempts  positive  AP target  AP result  AUC target  AUC result")
    for r in rows:
        print(
            f"[{r.lo * 100:5.1f}, {r.hi * 100:5.1f}) cm  {r.attempts:8d}  {r.positive_rate:8.3f}"
            f"  {r.ap_target:9.3f}  {r.ap_result:9.3f}  {r.auc_target:10.3f}  {r.auc_result:10.3f}"
        )
    write_json(
        args.json,
        {"evaluator": args.evaluator, "data": args.data, "rows": [dataclasses.asdict(r) for r in rows]},
    )
    return 0

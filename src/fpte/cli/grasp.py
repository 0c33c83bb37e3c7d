"""`fpte grasp`: the real-robot entry point, files in, a grasp command out; no simulator and no
mesh (file formats: docs/pipeline.md, `fpte.pipeline.robot_files`)."""

from __future__ import annotations

import argparse

from fpte._defaults import DEFAULT_GENERATOR, DEFAULT_OVERSAMPLE
from fpte.cli._common import write_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    g = sub.add_parser("grasp", help="plan a grasp for a real robot: cloud, obstacles, joints -> command")
    g.add_argument(
        "--cloud", required=True, help="segmented object cloud, world frame, m (.npy/.ply/.xyz/.csv)"
    )
    g.add_argument("--obstacles", required=True, help="JSON obstacle boxes and table")
    g.add_argument("--joints", required=True, help="the robot's 23 joint values now (.json or .npy)")
    g.add_argument(
        "--out",
        required=True,
        help="JSON file for the command; removed first, so that after a failure (exit status 2: "
        "bad input; 3: nothing to execute) no older command is left there",
    )
    g.add_argument(
        "--generator",
        default=DEFAULT_GENERATOR,
        help=f"shipped model name (default {DEFAULT_GENERATOR}), .safetensors file, 'heuristic' or "
        "'heuristic-pinch'",
    )
    g.add_argument(
        "--evaluator", default="evaluator", help="shipped model name (default evaluator) or .safetensors file"
    )
    g.add_argument("--planner", default="fabrics", help="fabrics (default), trajopt or rrt")
    g.add_argument("--strategy", default="fpte", help="fpte (default), traditional, plan-all-reached")
    g.add_argument("--k", type=int, default=64, help="grasp targets (default 64)")
    g.add_argument(
        "--oversample",
        type=int,
        default=DEFAULT_OVERSAMPLE,
        help="evaluator-guided sampling: propose OVERSAMPLE x K, plan to the K best",
    )
    g.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    g.add_argument(
        "--abstain-below",
        type=float,
        default=None,
        help="execute nothing below this score (exit status 3); default: execute the best",
    )
    g.set_defaults(func=run_grasp_cmd)


def run_grasp_cmd(args: argparse.Namespace) -> int:
    import sys
    import time
    from pathlib import Path

    from fpte.bps import BasisPointSet, BpsConfig
    from fpte.errors import NoGraspError
    from fpte.pipeline import GraspRequest, StrategyConfig, make_strategy, plan_grasp
    from fpte.pipeline.components import check_planner, check_strategies, load_evaluator, make_proposer
    from fpte.pipeline.robot_files import command_payload, read_cloud, read_joints, read_obstacles
    from fpte.robot import RobotModel

    t0 = time.perf_counter()
    Path(args.out).unlink(missing_ok=True)  # a failure below leaves no older command behind
    robot = RobotModel.lbr4_allegro()
    check_planner(args.planner)
    check_strategies((args.strategy,))
    ev = load_evaluator(args.evaluator)
    proposer = make_proposer(args.generator, robot, ev, args.oversample)
    cloud, obstacles, q = (
        read_cloud(args.cloud),
        read_obstacles(args.obstacles),
        read_joints(args.joints, robot),
    )
    req = GraspRequest.create(
        points_world=cloud,
        q_current=q,
        box_centers=obstacles.box_centers,
        box_half_sizes=obstacles.box_half_sizes,
        box_rotations=obstacles.box_rotations,
        T_world_base=obstacles.T_world_base,
        table_z=obstacles.table_z,
    )
    cfg = StrategyConfig(k=args.k, planner=args.planner, seed=args.seed, abstain_below=args.abstain_below)
    strategy = make_strategy(args.strategy, proposer, ev, robot, config=cfg)
    try:
        cmd = plan_grasp(req, strategy, BasisPointSet.from_config(BpsConfig()))
    except NoGraspError as exc:
        print(f"fpte grasp: {exc}; nothing written to {args.out}", file=sys.stderr)
        return NO_GRASP_STATUS
    write_json(args.out, command_payload(cmd, robot))
    d = cmd.decision
    reached = d.index is not None and bool(d.reached[d.index])
    print(
        f"{d.strategy}: grasp {d.index} of {len(d.proposals)}, score {d.score:.3f}, "
        f"{'reached' if reached else 'stops short of'} its target; approach of {len(cmd.approach)} "
        f"waypoints, {cmd.dt * len(cmd.approach):.2f} s long; decided in {time.perf_counter() - t0:.2f} s "
        f"-> {args.out}"
    )
    if d.score < LOW_SCORE:
        print(
            f"fpte grasp: warning: the evaluator gives the chosen grasp {d.score:.3f}, i.e. it expects "
            f"it to fail; pass --abstain-below {LOW_SCORE:g} to execute nothing in such a case",
            file=sys.stderr,
        )
    return 0


NO_GRASP_STATUS = 3  # exit status when the decision executes nothing (2: bad input)
LOW_SCORE = 0.5  # a chosen grasp scored below this is reported with a warning

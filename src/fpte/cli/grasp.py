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
    g.add_argument("--out", required=True, help="JSON file for the command")
    g.add_argument(
        "--generator", default=DEFAULT_GENERATOR, help="shipped model name, .safetensors file, or 'heuristic'"
    )
    g.add_argument("--evaluator", default="evaluator", help="shipped model name or .safetensors file")
    g.add_argument("--planner", default="fabrics")
    g.add_argument("--strategy", default="fpte")
    g.add_argument("--k", type=int, default=64, help="grasp targets")
    g.add_argument(
        "--oversample",
        type=int,
        default=DEFAULT_OVERSAMPLE,
        help="evaluator-guided sampling: propose OVERSAMPLE x K, plan to the K best",
    )
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--abstain-below", type=float, default=None, help="execute nothing below this score")
    g.set_defaults(func=run_grasp_cmd)


def run_grasp_cmd(args: argparse.Namespace) -> int:
    from fpte.bps import BasisPointSet, BpsConfig
    from fpte.pipeline import GraspRequest, StrategyConfig, make_strategy, plan_grasp
    from fpte.pipeline.components import check_planner, check_strategies, load_evaluator, make_proposer
    from fpte.pipeline.robot_files import command_payload, read_cloud, read_joints, read_obstacles
    from fpte.robot import RobotModel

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
    cmd = plan_grasp(req, strategy, BasisPointSet.from_config(BpsConfig()))
    write_json(args.out, command_payload(cmd, robot))
    d = cmd.decision
    print(
        f"{d.strategy}: grasp {d.index} of {len(d.proposals)}, score {d.score:.3f}, "
        f"{len(cmd.approach)} waypoints ({cmd.dt * len(cmd.approach):.2f} s) -> {args.out}"
    )
    return 0

"""`fpte eval`: strategies on the same scenes (built-in objects or a mesh directory), success
with Wilson intervals and McNemar's test per pair, every episode as a JSON row."""

from __future__ import annotations

import argparse

from fpte._defaults import DEFAULT_GENERATOR, DEFAULT_K, DEFAULT_MESH_DENSITY, DEFAULT_OVERSAMPLE
from fpte.cli._common import add_mesh_pose_argument, k_int, scenes_int, seed_int, write_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    e = sub.add_parser("eval", help="grasp success of strategies on the same scenes, JSON rows")
    e.add_argument(
        "--objects",
        required=True,
        help="object set (train, test, all), comma-separated names, or a directory of OBJ/STL/PLY meshes (m)",
    )
    e.add_argument("--scenes", type=scenes_int, required=True)
    e.add_argument(
        "--generator",
        default=DEFAULT_GENERATOR,
        help="shipped model name (default diffusion_d8), .safetensors file, 'heuristic', or "
        "'heuristic-pinch' (with the table pinch for small objects); parts joined by '+' mix them "
        "(e.g. diffusion_d8:3+cvae:1: three quarters of K from one, a quarter from the other)",
    )
    e.add_argument("--evaluator", default="evaluator", help="shipped model name or .safetensors file")
    e.add_argument("--planner", default="fabrics")
    e.add_argument(
        "--planner-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a field of the planner's config (e.g. brake_range=0.03 for fabrics); repeatable",
    )
    e.add_argument("--strategies", default="fpte,traditional", help="comma-separated strategy names")
    e.add_argument(
        "--k", type=k_int, default=DEFAULT_K, help=f"grasp targets per decision (default {DEFAULT_K})"
    )
    e.add_argument("--max-plans", type=int, default=3, help="traditional: targets tried")
    e.add_argument(
        "--oversample",
        type=int,
        default=DEFAULT_OVERSAMPLE,
        help="evaluator-guided sampling: propose OVERSAMPLE x K, plan to the K best",
    )
    e.add_argument(
        "--reach-screen",
        choices=("auto", "on", "off"),
        default="auto",
        help="turned copies of the proposals screened by IK (auto: where a box is over the object)",
    )
    e.add_argument(
        "--lift-room",
        choices=("on", "off"),
        default="on",
        help="FPTE under a board over the object: prefer candidates with room to lift (default on)",
    )
    e.add_argument(
        "--occluded-depth",
        type=float,
        default=None,
        metavar="M",
        help="the planner's world fills the target's unseen side M metres deep behind its seen "
        "surface, along the camera's rays (0: the seen cloud only; default: fpte's)",
    )
    e.add_argument(
        "--refine-steps",
        type=int,
        default=0,
        help="evaluator-guided refinement: gradient steps on each kept proposal (0: none)",
    )
    add_mesh_pose_argument(e)
    e.add_argument(
        "--density",
        type=float,
        default=DEFAULT_MESH_DENSITY,
        metavar="KG_M3",
        help=f"a mesh directory's meshes: mass = density x volume (default {DEFAULT_MESH_DENSITY:g} kg/m^3)",
    )
    from fpte.scene.scene_config import SHELVES

    e.add_argument(
        "--table-height", type=float, default=0.6, metavar="M", help="the table top's height (default 0.6 m)"
    )
    e.add_argument(
        "--shelf",
        default=None,
        type=_shelf_name,
        help=f"stand the objects in this shelf on the table: {', '.join(sorted(SHELVES))}, or HxD (its top "
        "board H m over the table, D m deep, e.g. 0.32x0.38)",
    )
    e.add_argument(
        "--clutter",
        type=int,
        default=1,
        metavar="N",
        help="objects on the table, the target included (the others drawn from --objects; default 1)",
    )
    e.add_argument("--boxes", type=int, default=0, help="box obstacles beside the objects (0-4)")
    e.add_argument(
        "--camera",
        choices=("drawn", "nominal"),
        default="drawn",
        help="each episode's camera drawn from its seed (the data generator's ranges; default), or "
        "the nominal CameraNoise()",
    )
    e.add_argument(
        "--camera-refine",
        choices=("none", "table", "robot"),
        default="none",
        help="refine the believed camera pose against the table it sees (table: its tilt and height) "
        "or the table and then the robot's own pixels (robot: all six; docs/camera.md); default "
        "none, as the shipped models were trained",
    )
    e.add_argument("--seed", type=seed_int, default=0)
    e.add_argument("--workers", type=int, default=1, help="local worker processes")
    e.add_argument(
        "--ray", default=None, metavar="ADDRESS", help="run scenes as Ray tasks ('local' starts one)"
    )
    e.add_argument("--no-progress", action="store_true")
    e.add_argument("--json", default=None, metavar="FILE")
    e.add_argument(
        "--save-decisions",
        default=None,
        metavar="DIR",
        help="write each scene's decisions here (scene_NNNNN.npz, for `fpte view decision`)",
    )
    e.set_defaults(func=run_eval_cmd)


def _shelf_name(text: str) -> str:
    """A shelf `get_shelf` knows (a name or HxD), else an argparse error."""
    from fpte.errors import ConfigError
    from fpte.scene.scene_config import get_shelf

    try:
        get_shelf(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def run_eval_cmd(args: argparse.Namespace) -> int:
    from fpte.experiments.evaluate import Environment, EvalConfig, format_eval, run_eval

    cfg = EvalConfig(
        objects=args.objects,
        n_scenes=args.scenes,
        generator=args.generator,
        evaluator=args.evaluator,
        planner=args.planner,
        planner_options=tuple(args.planner_option),
        strategies=tuple(s.strip() for s in args.strategies.split(",") if s.strip()),
        k=args.k,
        max_plans=args.max_plans,
        seed=args.seed,
        save_decisions=args.save_decisions,
        oversample=args.oversample,
        refine_steps=args.refine_steps,
        reach_screen=args.reach_screen,
        lift_room=args.lift_room == "on",
        occluded_depth=args.occluded_depth,
        mesh_rest_pose=args.mesh_pose,
        mesh_density=args.density,
        camera=args.camera,
        camera_refine=args.camera_refine,
        environment=Environment.named(args.table_height, args.shelf, args.clutter, args.boxes),
    )
    if args.save_decisions:
        from pathlib import Path

        Path(args.save_decisions).mkdir(parents=True, exist_ok=True)
    rep = run_eval(cfg, workers=args.workers, ray_address=args.ray, progress=not args.no_progress)
    print(format_eval(rep))
    print(f"{len(rep.rows)} episodes in {rep.seconds:.1f} s")
    write_json(args.json, rep.to_dict())
    return 0

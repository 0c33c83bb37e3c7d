"""`fpte grasp`: the real-robot entry point, files in, a grasp command out; no simulator and no
mesh (file formats: docs/pipeline.md, `fpte.pipeline.robot_files`)."""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING

from fpte._defaults import DEFAULT_GENERATOR, DEFAULT_K, DEFAULT_OVERSAMPLE
from fpte.cli._common import MAX_K, bounded_int, check_outputs_spare_inputs, k_int, seed_int, write_json

if TYPE_CHECKING:
    import numpy as np

    from fpte.pipeline import GraspRequest
    from fpte.robot import RobotModel


def add_parser(sub: argparse._SubParsersAction) -> None:
    g = sub.add_parser("grasp", help="plan a grasp for a real robot: cloud, obstacles, joints -> command")
    g.add_argument(
        "--cloud",
        default=None,
        help="segmented object cloud, world frame, m (.npy/.ply/.xyz/.csv); may be left out when "
        "--scene-cloud is labelled",
    )
    g.add_argument(
        "--scene-cloud",
        default=None,
        help="the rest of the scene, world frame, m (.npz/.npy/.ply/.xyz/.csv; labels 0 target, "
        "1.. other objects, -1 environment; docs/pipeline.md): its objects become obstacles",
    )
    g.add_argument(
        "--camera-pos",
        default=None,
        metavar="X,Y,Z",
        help="the camera's position, world frame, m: the object frame is then turned about z to the "
        "view the generator was trained on (docs/pipeline.md); default: world-aligned",
    )
    g.add_argument(
        "--occluded-depth",
        type=float,
        default=0.0,
        metavar="M",
        help="the planner's world fills the object's unseen side M metres deep behind the seen "
        "surface, along the rays from --camera-pos (which it needs): fewer approaches touch the "
        "object before closing (docs/pipeline.md); default 0, the seen cloud only",
    )
    g.add_argument(
        "--refine-table",
        action="store_true",
        help="level the clouds against the table seen in --scene-cloud before planning: the tilt and "
        "height a camera calibration error gives them, turned about --camera-pos, the table's height "
        "from --obstacles (docs/camera.md); needs all three",
    )
    g.add_argument("--obstacles", required=True, help="JSON obstacle boxes and table")
    g.add_argument("--joints", required=True, help="the robot's 23 joint values now (.json or .npy)")
    g.add_argument(
        "--out",
        required=True,
        help="JSON file for the command (never one of the inputs); written atomically after success; "
        "an older command there is removed first, so that after a failure "
        "(exit status 2: bad input; 3: nothing to execute; 10-19: refused by the safety gate) none is left",
    )
    g.add_argument(
        "--generator",
        default=DEFAULT_GENERATOR,
        help=f"shipped model name (default {DEFAULT_GENERATOR}), .safetensors file, 'heuristic' or "
        "'heuristic-pinch'; parts joined by '+' mix them (e.g. diffusion_d8:3+cvae:1)",
    )
    g.add_argument(
        "--evaluator", default="evaluator", help="shipped model name (default evaluator) or .safetensors file"
    )
    g.add_argument("--planner", default="fabrics", help="fabrics (default), trajopt or rrt")
    g.add_argument("--strategy", default="fpte", help="fpte (default), traditional, plan-all-reached")
    g.add_argument(
        "--k", type=k_int, default=DEFAULT_K, help=f"grasp targets (default {DEFAULT_K}, at most {MAX_K})"
    )
    g.add_argument(
        "--oversample",
        type=bounded_int(1, MAX_OVERSAMPLE, "OVERSAMPLE"),
        default=DEFAULT_OVERSAMPLE,
        help=f"evaluator-guided sampling: propose OVERSAMPLE x K (1..{MAX_OVERSAMPLE}), plan to the K best",
    )
    g.add_argument("--seed", type=seed_int, default=0, help="sampling seed (default 0)")
    g.add_argument(
        "--abstain-below",
        type=float,
        default=None,
        help="execute nothing below this score (exit status 3); default: execute the best",
    )
    g.add_argument(
        "--waive",
        action="append",
        default=[],
        metavar="CHECK",
        help="waive one safety-gate check (repeatable; each is still reported as a warning): "
        + ", ".join(WAIVABLE),
    )
    g.set_defaults(func=run_grasp_cmd)


def _read_request(args: argparse.Namespace, robot: RobotModel) -> GraspRequest:
    from fpte.errors import ConfigError
    from fpte.pipeline import GraspRequest
    from fpte.pipeline.robot_files import read_cloud, read_joints, read_obstacles
    from fpte.pipeline.scene_cloud import read_scene_cloud

    scene = read_scene_cloud(args.scene_cloud) if args.scene_cloud else None
    if args.cloud is None:
        if scene is None or scene.labels is None:
            raise ConfigError("give --cloud, or a labelled --scene-cloud holding the target (label 0)")
        cloud = scene.target()
    else:
        cloud = read_cloud(args.cloud)
    obstacles, q = read_obstacles(args.obstacles), read_joints(args.joints, robot)
    rest = None if scene is None else scene.rest()
    if args.refine_table:
        cloud, rest = _refine_table(cloud, rest, obstacles.table_z, args.camera_pos)
    return GraspRequest.create(
        points_world=cloud,
        q_current=q,
        box_centers=obstacles.box_centers,
        box_half_sizes=obstacles.box_half_sizes,
        box_rotations=obstacles.box_rotations,
        T_world_base=obstacles.T_world_base,
        table_z=obstacles.table_z,
        scene_points_world=rest,
        waive=args.waive,
        camera_pos_world=None if args.camera_pos is None else _camera_pos(args.camera_pos),
    )


def _refine_table(
    cloud: np.ndarray, rest: np.ndarray | None, table_z: float | None, camera_pos: str | None
) -> tuple[np.ndarray, np.ndarray]:
    """``--refine-table``: the target's and the scene's clouds levelled against the scene's table
    (`fpte.scene.table_registration.level_to_table`), or unchanged with a warning where the fit
    declines; a `ConfigError` without a scene cloud, a camera position or a table height."""
    import sys

    import numpy as np

    from fpte.errors import ConfigError
    from fpte.scene.table_registration import level_to_table

    missing = [
        flag
        for flag, v in (
            ("--scene-cloud", rest),
            ("--camera-pos", camera_pos),
            ("a table in --obstacles", table_z),
        )
        if v is None
    ]
    if missing:
        raise ConfigError(f"--refine-table needs {', '.join(missing)}")
    assert rest is not None and table_z is not None and camera_pos is not None
    T, fit = level_to_table(rest, cloud, table_z, np.asarray(_camera_pos(camera_pos)))
    if not fit.applied:
        print(f"fpte grasp: warning: --refine-table left the clouds as given: {fit.reason}", file=sys.stderr)
        return cloud, rest
    moved = cloud @ T[:3, :3].T + T[:3, 3]
    shift = float(np.linalg.norm(moved - cloud, axis=1).mean())
    print(
        f"fpte grasp: levelled the clouds against the table: tilt {fit.tilt_deg:.2f} deg, the target "
        f"moved {1000 * shift:.1f} mm ({fit.n_points} table points, {1000 * fit.residual_rms_m:.1f} mm RMS)"
    )
    return moved, rest @ T[:3, :3].T + T[:3, 3]


def _camera_pos(text: str) -> tuple[float, float, float]:
    """``--camera-pos X,Y,Z`` -> three finite floats, or a `ConfigError`."""
    from fpte.errors import ConfigError

    try:
        v = tuple(float(t) for t in text.split(","))
    except ValueError:
        v = ()
    if len(v) != 3 or not all(math.isfinite(t) for t in v):
        raise ConfigError(f"--camera-pos: expected three finite numbers X,Y,Z (m), got {text!r}")
    return v[0], v[1], v[2]


def run_grasp_cmd(args: argparse.Namespace) -> int:
    import sys
    import time
    import warnings
    from pathlib import Path

    from fpte.bps import BasisPointSet, BpsConfig
    from fpte.errors import ConfigError, NoGraspError, SanityError, SanityWaivedWarning
    from fpte.pipeline import StrategyConfig, make_strategy, plan_grasp
    from fpte.pipeline.components import check_planner, check_strategies, load_evaluator, make_proposer
    from fpte.pipeline.observation import check_occluded_depth
    from fpte.pipeline.robot_files import command_payload
    from fpte.pipeline.sanity import gate
    from fpte.robot import RobotModel

    t0 = time.perf_counter()
    inputs = {"--cloud": args.cloud, "--scene-cloud": args.scene_cloud, "--obstacles": args.obstacles}
    inputs["--joints"] = args.joints
    inputs = {k: v for k, v in inputs.items() if v is not None}
    check_outputs_spare_inputs({"--out": args.out}, inputs)
    check_occluded_depth(args.occluded_depth, "--occluded-depth")
    if args.occluded_depth > 0 and args.camera_pos is None:
        raise ConfigError("--occluded-depth needs --camera-pos (the rays it fills along)")
    Path(args.out).unlink(missing_ok=True)  # not an input: a failure below leaves no older command
    robot = RobotModel.lbr4_allegro()
    check_planner(args.planner)
    check_strategies((args.strategy,))
    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always", SanityWaivedWarning)
            caught = rec
            req = _read_request(args, robot)
            r = req  # the gate before the models load: a refusal costs nothing
            gate(robot, r.points_world, r.q_current, r.T_world_base, r.table_z, r.box_centers,
                 r.box_half_sizes, r.box_rotations, waive=r.waive)  # fmt: skip
            ev = load_evaluator(args.evaluator)
            proposer = make_proposer(args.generator, robot, ev, args.oversample)
            cfg = StrategyConfig(
                k=args.k, planner=args.planner, seed=args.seed, abstain_below=args.abstain_below
            )
            strategy = make_strategy(args.strategy, proposer, ev, robot, config=cfg)
            cmd = plan_grasp(
                req, strategy, BasisPointSet.from_config(BpsConfig()), occluded_depth=args.occluded_depth
            )
    except SanityError as exc:
        print(
            f"fpte grasp: refused by the safety gate: {exc}; nothing written to {args.out}", file=sys.stderr
        )
        return exc.exit_code
    except NoGraspError as exc:
        print(f"fpte grasp: {exc}; nothing written to {args.out}", file=sys.stderr)
        return NO_GRASP_STATUS
    finally:
        said: set[str] = set()
        for w in caught:
            if issubclass(w.category, SanityWaivedWarning):
                if str(w.message) not in said:  # the early gate and plan_grasp's say the same
                    print(f"fpte grasp: warning: {w.message}", file=sys.stderr)
                said.add(str(w.message))
            else:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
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


WAIVABLE = (
    "cloud-dtype",
    "cloud-extent",
    "cloud-shape",
    "cloud-reach",
    "cloud-table",
    "workspace",
)  # = sanity's
NO_GRASP_STATUS = 3  # exit status when the decision executes nothing (2: bad input; 10-19: the gate's)
LOW_SCORE = 0.5  # a chosen grasp scored below this is reported with a warning
MAX_OVERSAMPLE = 16  # proposals drawn per target

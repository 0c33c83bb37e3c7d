"""`fpte datagen` (generate labelled grasp attempts), `fpte data info DIR`, `fpte data replay DIR`."""

from __future__ import annotations

import argparse
import json

from fpte.cli._common import add_mesh_pose_argument, int_list, k_int, scenes_int, seed_int, write_json
from fpte.errors import ConfigError


def add_parser(sub: argparse._SubParsersAction) -> None:
    g = sub.add_parser("datagen", help="generate full-robot grasp attempts labelled in physics")
    g.add_argument(
        "--objects",
        default=None,
        help="object set: train, val, test or all (default train; mesh with --mesh-dir)",
    )
    g.add_argument(
        "--mesh-dir", default=None, help="draw objects from the OBJ/STL/PLY meshes in this directory"
    )
    add_mesh_pose_argument(g, default=None)
    g.add_argument(
        "--scale-range",
        default=None,
        metavar="LO,HI",
        help="rescale each scene's object uniformly by a factor drawn from [LO, HI] (density kept; "
        "default: the job's, else 1,1)",
    )
    g.add_argument("--scenes", type=scenes_int, default=10, help="number of scenes N")
    g.add_argument("--grasps-per-scene", type=k_int, default=32, help="grasp attempts per scene K")
    g.add_argument("--out", required=True, help="dataset directory (created; resumed if it exists)")
    g.add_argument("--workers", type=int, default=1)
    g.add_argument("--planner", default="fabrics")
    g.add_argument("--seed", type=seed_int, default=0)
    g.add_argument("--cloud-points", type=int, default=1024)
    g.add_argument(
        "--no-randomization",
        action="store_true",
        help="keep object masses and frictions, the table's friction, a noiseless camera",
    )
    g.add_argument(
        "--mass-range",
        default=None,
        metavar="LO,HI",
        help="draw each scene's object mass log-uniformly from [LO, HI] kg (default 0.03,0.5; e.g. "
        "0.002,0.03 for objects of 2-5 cm)",
    )
    g.add_argument(
        "--library-version",
        type=int,
        default=None,
        help="built-in object library version (default: the newest; a resumed job: its own)",
    )
    g.add_argument(
        "--part-grasps",
        choices=("on", "off"),
        default=None,
        help="the heuristic's part family (default on; a resumed job: its own)",
    )
    g.add_argument(
        "--pinch-grasps",
        choices=("on", "off"),
        default=None,
        help="the heuristic's table pinch family for small objects (default off; a resumed job: its own)",
    )
    g.add_argument(
        "--learned-proposals",
        type=int,
        default=None,
        metavar="L",
        help="FPTE in the loop: L of each scene's K proposals from --generator, ranked by --evaluator "
        "(as FPTE proposes), the rest from the heuristic (default 0; a resumed job: its own)",
    )
    g.add_argument(
        "--learned-from",
        choices=("proposals", "decision"),
        default=None,
        help="how the L learned proposals are chosen: 'proposals' (the evaluator's best of the "
        "generator's samples) or 'decision' (the targets of the best-scored collision-free "
        "trajectories of FPTE's own decision at --decision-k; default proposals; a resumed job: its own)",
    )
    g.add_argument(
        "--decision-k",
        type=int,
        default=None,
        metavar="K",
        help="with --learned-from decision: the proposals the decision plans to (default 512)",
    )
    g.add_argument(
        "--environments",
        default=None,
        metavar="LIST",
        help="comma-separated environments drawn per scene: table, table:H, shelf:NAME (e.g. "
        "table,table:0.9,shelf:tall,shelf:low-deep; default: the plain table; a resumed job: its own)",
    )
    g.add_argument("--generator", default=None, help="shipped generator name or .safetensors (with L > 0)")
    g.add_argument("--evaluator", default=None, help="shipped evaluator name or .safetensors")
    g.add_argument("--oversample", type=int, default=None, help="learned samples per kept proposal")
    g.add_argument(
        "--score-attempts",
        action="store_true",
        help="store the evaluator's scores of every attempt's target and result (implied by L > 0)",
    )
    g.add_argument("--ray", default=None, metavar="ADDRESS", help="run on a Ray cluster ('local' starts one)")
    g.add_argument("--no-progress", action="store_true")
    g.add_argument("--json", default=None)
    g.set_defaults(func=run_datagen)

    d = sub.add_parser("data", help="inspect datasets")
    dsub = d.add_subparsers(dest="data_command", required=True)
    i = dsub.add_parser("info", help="counts, positive rate per object, integrity check")
    i.add_argument("dir")
    i.add_argument("--json", default=None)
    i.set_defaults(func=run_info)
    r = dsub.add_parser("replay", help="recompute stored scenes from their seeds and compare every field")
    r.add_argument("dir")
    r.add_argument("--scenes", type=scenes_int, default=4, help="committed scenes to replay (random draw)")
    r.add_argument("--ids", type=int_list, default=None, help="comma-separated scene ids to replay instead")
    r.add_argument("--seed", type=seed_int, default=0, help="seed of the random draw of scenes")
    r.add_argument("--json", default=None)
    r.set_defaults(func=run_replay)


def run_datagen(args: argparse.Namespace) -> int:
    import dataclasses

    from fpte.data.generate import GenerationConfig, run_job
    from fpte.errors import ConfigError

    if args.mesh_dir and args.objects not in (None, "mesh"):
        raise ConfigError(f"--mesh-dir draws from the meshes; drop --objects {args.objects}")
    # what the flags leave open follows a job already in --out (so a resume needs no new flags)
    from pathlib import Path

    from fpte.data.generate import JOB_FILE
    from fpte.data.replay import job_config

    base = job_config(args.out) if (Path(args.out) / JOB_FILE).exists() else GenerationConfig()
    # every field a flag does not set is the job's own (a resumed job) or the default (a new one)
    rand = base.randomization
    if args.no_randomization:
        rand = dataclasses.replace(rand, enabled=False)
    if args.mass_range is not None:
        rand = dataclasses.replace(rand, mass_range=_scale_range(args.mass_range, "--mass-range"))
    cfg = dataclasses.replace(
        base,
        library_version=base.library_version if args.library_version is None else args.library_version,
        part_grasps=base.part_grasps if args.part_grasps is None else args.part_grasps == "on",
        pinch_grasps=base.pinch_grasps if args.pinch_grasps is None else args.pinch_grasps == "on",
        mesh_rest_pose=base.mesh_rest_pose if args.mesh_pose is None else args.mesh_pose,
        scale_range=base.scale_range if args.scale_range is None else _scale_range(args.scale_range),
        objects="mesh" if args.mesh_dir else (args.objects or "train"),
        mesh_dir=args.mesh_dir,
        randomization=rand,
        n_scenes=args.scenes,
        grasps_per_scene=args.grasps_per_scene,
        planner=args.planner,
        seed=args.seed,
        n_cloud_points=args.cloud_points,
        learned_proposals=(
            base.learned_proposals if args.learned_proposals is None else args.learned_proposals
        ),
        generator=base.generator if args.generator is None else args.generator,
        evaluator=base.evaluator if args.evaluator is None else args.evaluator,
        oversample=base.oversample if args.oversample is None else args.oversample,
        learned_from=base.learned_from if args.learned_from is None else args.learned_from,
        decision_k=base.decision_k if args.decision_k is None else args.decision_k,
        score_attempts=base.score_attempts or args.score_attempts,
        environments=(
            base.environments
            if args.environments is None
            else tuple(e.strip() for e in args.environments.split(",") if e.strip())
        ),
    )
    rep = run_job(cfg, args.out, workers=args.workers, ray_address=args.ray, progress=not args.no_progress)
    print(
        f"datagen: {rep.scenes_done} scenes ({rep.scenes_skipped} already done), {rep.attempts} attempts, "
        f"{rep.positives} positives ({100 * rep.positive_rate:.2f}%), {rep.wall_s:.1f} s, "
        f"{rep.attempts_per_s:.1f} attempts/s -> {rep.out}"
        + (f"; {len(rep.scenes_failed)} scenes left out (no plannable draw)" if rep.scenes_failed else "")
    )
    write_json(
        args.json,
        {
            "config": dataclasses.asdict(cfg),
            "scenes_done": rep.scenes_done,
            "scenes_skipped": rep.scenes_skipped,
            "scenes_failed": list(rep.scenes_failed),
            "attempts": rep.attempts,
            "positives": rep.positives,
            "positive_rate": rep.positive_rate,
            "wall_s": rep.wall_s,
            "attempts_per_s": rep.attempts_per_s,
            "timings": rep.timings,
        },
    )
    return 0


def run_info(args: argparse.Namespace) -> int:
    from fpte.data import open_dataset

    ds = open_dataset(args.dir)
    ds.verify()
    info = ds.info()
    payload = json.loads(info.to_json())
    print(f"dataset {args.dir}: integrity OK")
    for k in ("schema_version", "shards", "scenes", "attempts", "positives", "positive_rate"):
        if k in payload:
            print(f"  {k:15s} {payload[k]}")
    for k in ("per_split", "per_family", "per_source"):
        print(f"  {k} (scenes, attempts, positives, positive rate):")
        for name, row in sorted(payload[k].items()):
            print(f"    {name:20s} {row}")
    print("  randomization ranges (stored per scene, min..max):")
    for name, (lo, hi) in payload["randomization_observed"].items():
        print(f"    {name:20s} {lo:.4g} .. {hi:.4g}")
    per = payload.get("per_object") or {}
    if per:
        print("  per object (attempts, positive rate):")
        for name, row in sorted(per.items()):
            print(f"    {name:20s} {row}")
    write_json(args.json, payload)
    return 0


def run_replay(args: argparse.Namespace) -> int:
    from fpte.data.replay import replay_dataset

    ids = args.ids
    rep = replay_dataset(args.dir, scene_ids=ids, n_scenes=args.scenes, seed=args.seed)
    verdict = "bit-identical" if rep.exact else f"{len(rep.mismatches)} fields differ"
    print(
        f"replay {args.dir}: scenes {list(rep.scene_ids)}, {rep.n_attempts} attempts: {verdict}; "
        f"{rep.label_flips} labels flipped"
    )
    for m in rep.mismatches[:40]:
        print(
            f"  scene {m.scene_id} {m.table}/{m.field}: {m.n_rows} rows differ "
            f"(max |diff| {m.max_abs_diff:.3g})"
        )
    write_json(args.json, rep.to_json())
    return 0 if rep.exact else 1


def _scale_range(text: str, flag: str = "--scale-range") -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in text.split(","))
    except ValueError as exc:
        raise ConfigError(f"{flag} takes LO,HI (e.g. 0.3,1.3), got {text!r}") from exc
    return lo, hi

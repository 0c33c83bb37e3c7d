"""`fpte demo`: FPTE and the traditional pipeline on one scene, with the shipped models.

The default scene, one camera observation, K proposals from the shipped generator; FPTE plans
to all K and executes the best-scored terminal grasp, the traditional pipeline plans to the
best-ranked targets in turn; both are executed in physics. Prints what each did, draws pictures.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from fpte._defaults import DEFAULT_GENERATOR, DEFAULT_K, DEFAULT_OVERSAMPLE
from fpte.cli._common import add_mesh_pose_argument, k_int, seed_int, write_json

STRATEGIES = ("fpte", "traditional")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="FPTE vs the traditional pipeline on one scene, in physics")
    p.add_argument("--object", default="box_01", help="built-in object name (see `fpte scene --list`)")
    p.add_argument("--mesh", default=None, help="an OBJ/STL/PLY mesh file (metres) instead of --object")
    add_mesh_pose_argument(p)
    p.add_argument("--seed", type=seed_int, default=0, help="scene placement, camera noise and sampling seed")
    p.add_argument("--k", type=k_int, default=DEFAULT_K, help=f"grasp targets proposed (default {DEFAULT_K})")
    p.add_argument(
        "--generator",
        default=DEFAULT_GENERATOR,
        help="shipped generator name, .safetensors file, or 'heuristic'; parts joined by '+' mix "
        "them (e.g. diffusion_d8:3+cvae:1)",
    )
    p.add_argument("--evaluator", default="evaluator", help="shipped evaluator name or .safetensors file")
    p.add_argument("--planner", default="fabrics")
    p.add_argument(
        "--oversample",
        type=int,
        default=DEFAULT_OVERSAMPLE,
        help="evaluator-guided sampling: propose OVERSAMPLE x K, plan to the K the evaluator ranks best",
    )
    p.add_argument(
        "--strategies", default=",".join(STRATEGIES), help="comma-separated strategies (fpte strategies)"
    )
    p.add_argument("--out", default="fpte-demo", help="folder for the pictures and the animation")
    p.add_argument("--no-render", action="store_true", help="skip the pictures")
    p.add_argument("--json", default=None, help="also write both outcomes as JSON (keys: the strategies)")
    p.add_argument(
        "--save", default=None, metavar="FILE", help="save the decisions for `fpte view decision FILE` (.npz)"
    )
    p.set_defaults(func=run)


def _outcome(res: Any, k: int) -> dict[str, Any]:
    d = res.decision
    i = d.index
    return {
        "k": k,
        "collision_free": int(d.collision_free.sum()),
        "checked": int(d.path_checked.sum()),
        "reached": int((d.reached & d.collision_free).sum()),
        "planned": int(d.planned.sum()),
        "plan_calls": int(d.plan_calls),
        "executed": bool(res.executed),
        "chosen": None if i is None else int(i),
        "chosen_reached_target": None if i is None else bool(d.reached[i]),
        "score": float(d.score),
        "success": bool(res.success),
        "diverged": bool(res.diverged),
        "object_rise_m": float(res.object_rise),
        "reason": d.reason,
        "timings_s": {k2: round(float(v), 4) for k2, v in d.timings.items()},
    }


def _status(o: dict[str, Any]) -> str:
    if not o["executed"]:
        return f"NOTHING EXECUTED ({o['reason']})"
    if o["diverged"]:
        return "DIVERGED"
    return ("SUCCESS" if o["success"] else "FAILURE") + f", object rose {100 * o['object_rise_m']:.1f} cm"


def run(args: argparse.Namespace) -> int:
    import time

    from fpte.bps import BasisPointSet, BpsConfig
    from fpte.models import model_info
    from fpte.models.pretrained import pretrained_path
    from fpte.pipeline import StrategyConfig, make_strategy
    from fpte.pipeline.components import check_planner, check_strategies, load_evaluator, make_proposer
    from fpte.pipeline.side_by_side import run_side_by_side
    from fpte.pipeline.warmup import printed_notices
    from fpte.robot import RobotModel
    from fpte.scene.scene import build_scene
    from fpte.scene.scene_config import ObjectPlacement, SceneConfig

    t0 = time.perf_counter()
    names = check_strategies(tuple(s.strip() for s in args.strategies.split(",") if s.strip()))
    check_planner(args.planner)
    robot = RobotModel.lbr4_allegro()
    ev = load_evaluator(args.evaluator)
    proposer = make_proposer(args.generator, robot, ev, args.oversample)
    user: dict[str, Any] = {}
    if args.mesh:
        from fpte.scene.objects.mesh_import import load_mesh_object

        obj = load_mesh_object(args.mesh, rest_pose=args.mesh_pose)
        user[obj.name] = obj
        placement = ObjectPlacement(obj.name)
    else:
        placement = ObjectPlacement(args.object)
    scene = build_scene(SceneConfig(objects=(placement,), seed=args.seed), robot=robot, user_objects=user)
    cfg = StrategyConfig(k=args.k, planner=args.planner, seed=args.seed)
    strategies = [make_strategy(s, proposer, ev, robot, config=cfg) for s in names]
    basis = BasisPointSet.from_config(BpsConfig())

    def card(spec: str) -> str:
        try:
            path = Path(spec) if Path(spec).suffix == ".safetensors" else pretrained_path(spec)
            status = model_info(path)["info"].get("status", "")
            return f"{path.name}" + (f" [{status}]" if status else "")
        except Exception:  # noqa: BLE001 (a label only)
            return spec

    obj_name = scene.objects[0].name
    print(
        f"scene: {obj_name} ({scene.objects[0].mass():.3f} kg), seed {args.seed}; generator "
        f"{card(args.generator)}, evaluator {card(args.evaluator)}, planner {args.planner}, K = {args.k}"
    )
    print(f"observing, deciding and executing {', '.join(names)}", flush=True)
    # a kernel neither shipped for this CPU nor in the cache (a CPU without AVX2, another numba,
    # FPTE_KERNEL_CPU=native) compiles inside the first decision: say which one while it does
    hint = " (not shipped for this CPU nor cached: once per machine; `fpte warmup` compiles ahead)"
    with printed_notices(lambda line: print(line, flush=True), hint) as compiled:
        sbs = run_side_by_side(scene, strategies, basis, seed=args.seed)
    if compiled:
        print(
            f"compiled {len(compiled)} kernels in {sum(c.seconds for c in compiled):.1f} s (cached now: "
            "later runs load them; the decision times below include it)"
        )
    print(
        f"observation: {len(sbs.observation.points_world)} cloud points; "
        f"{'same' if sbs.same_proposals else 'DIFFERENT'} proposals for every strategy"
    )
    outcomes = {name: _outcome(res, args.k) for name, res in sbs.results.items()}
    for name, o in outcomes.items():
        t = o["timings_s"]
        print(
            f"{name:12s} K {o['k']}, collision-free {o['collision_free']} of {o['checked']} checked, "
            f"reached {o['reached']}, "
            f"plan calls {o['plan_calls']}, chosen score {o['score']:.3f} -> {_status(o)} "
            f"(decided in {t.get('total_s', float('nan')):.2f} s)"
        )
    pictures: dict[str, str] = {}
    if not args.no_render:
        from fpte.pipeline.pictures import render_decision, render_grasp, trajectory_animation

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        for name, res in sbs.results.items():
            key = name.replace("-", "_")
            pictures[f"{key}_decision"] = str(
                render_decision(scene, sbs.observation, res.decision, out / f"{key}_decision.png")
            )
            g = render_grasp(scene, sbs.observation, res.decision, out / f"{key}_grasp.png")
            if g is not None:
                pictures[f"{key}_grasp"] = str(g)
        first = sbs.results.get("fpte")
        if first is not None:
            a = trajectory_animation(scene, sbs.observation, first.decision, out / "fpte_trajectory.gif")
            if a is not None:
                pictures["fpte_trajectory"] = str(a)
        print(f"pictures: {', '.join(sorted(Path(p).name for p in pictures.values()))} in {out}/")
    if args.save:
        from fpte.pipeline.decision_file import save_decision_file, scene_description

        saved = save_decision_file(
            args.save,
            {name: res.decision for name, res in sbs.results.items()},
            sbs.observation,
            scene_description(scene),
            T_world_base=scene.T_world_base,
            q_start=scene.start,
            outcomes={n: (r.success if r.executed else None) for n, r in sbs.results.items()},
            meta={"command": "demo", "object": obj_name, "seed": args.seed, "planner": args.planner},
        )
        print(f"decisions saved: {saved} (fpte view decision {saved})")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    write_json(
        args.json,
        {
            "object": obj_name,
            "seed": args.seed,
            "k": args.k,
            "planner": args.planner,
            "generator": args.generator,
            "evaluator": args.evaluator,
            "same_proposals": sbs.same_proposals,
            **outcomes,
            "pictures": pictures,
        },
    )
    return 0

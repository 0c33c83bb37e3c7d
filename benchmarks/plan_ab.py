"""Interleaved A/B of the default fabrics planner between two source trees, on the same problems.

The problems: `fpte bench decision`'s (scene seeds 0 and 1, the observed 1024-point cloud's
world, the shipped diffusion_d8 proposals through `FpteStrategy.targets`) and `fpte bench
planners`' (`make_problem(0, K_max)`'s first K), at each K (the decision's first K proposals).
They are built once with the tree this script runs from and saved as plain arrays; then a
fresh process per tree and round (A, B, A, B, ...) imports fpte from that tree's ``src``,
plans each problem once to warm up and ``--repeat`` times timed. Reported per problem: the
B / A ratio of the median walls (in the same round, so a loaded machine's drift cancels), the
timings, and whether the two trees returned
the same reached and collision-free flags and terminal configurations.

    python benchmarks/plan_ab.py --a /path/to/tree_a --b /path/to/tree_b --k 128,512 \
        [--seeds 0,1] [--rounds 2] [--repeat 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time

import numpy as np

_CHILD = r"""
import pickle, sys, time, json
import numpy as np
from fpte.planning import WorldModel, make_planner
from fpte.planning.planner import PlanTargets
from fpte.robot.robot_model import RobotModel

probs = pickle.load(open(sys.argv[1], "rb"))
repeat, out_path = int(sys.argv[2]), sys.argv[3]
robot = RobotModel.lbr4_allegro()
res_all = {}
for key, p in probs.items():
    w = p["world"]
    world = WorldModel(w["box_centers"], w["box_rotations"], w["box_half_sizes"], tuple(w["box_names"]),
                       w["obj_c"], w["obj_r"], w["n_obstacle"])
    tg = PlanTargets.create(p["Ts"], p["th"], robot.n_hand)
    planner = make_planner("fabrics", robot, p["Twb"])
    planner.plan(p["q"], tg, world)
    walls, last = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        last = planner.plan(p["q"], tg, world)
        walls.append(time.perf_counter() - t)
    res_all[key] = dict(walls=walls, timings=last.timings, reached=last.reached.tolist(),
                        free=last.collision_free.tolist(), q_term=last.q_terminal.tolist())
json.dump(res_all, open(out_path, "w"))
"""


def _world_arrays(world: object) -> dict[str, object]:
    w = world
    return dict(
        box_centers=np.asarray(w.box_centers), box_rotations=np.asarray(w.box_rotations),  # type: ignore[attr-defined]
        box_half_sizes=np.asarray(w.box_half_sizes), box_names=list(w.box_names),  # type: ignore[attr-defined]
        obj_c=np.asarray(w.object_spheres_centers), obj_r=np.asarray(w.object_spheres_radii),  # type: ignore[attr-defined]
        n_obstacle=int(w.n_obstacle_spheres),  # type: ignore[attr-defined]
    )  # fmt: skip


def build_problems(ks: list[int], seeds: list[int]) -> dict[str, dict[str, object]]:
    """The decision's problems (at each scene seed) and the bench problem, at each K."""
    from fpte.bps import BasisPointSet, BpsConfig
    from fpte.models import load_model
    from fpte.pipeline import FpteStrategy, GeneratorProposer, StrategyConfig
    from fpte.pipeline.observation import observation_from_cloud
    from fpte.planning import WorldModel
    from fpte.planning.problems import make_problem
    from fpte.scene.camera import DepthCamera
    from fpte.scene.objects import list_objects
    from fpte.scene.scene import build_scene
    from fpte.scene.scene_config import ObjectPlacement, SceneConfig

    models, kmax = "src/fpte/assets/models", max(ks)
    gen = load_model(f"{models}/diffusion_d8.safetensors", kind="generator")
    ev = load_model(f"{models}/evaluator.safetensors", kind="evaluator")
    out: dict[str, dict[str, object]] = {}
    for seed in seeds:
        names = list_objects("train")
        name = names[int(np.random.default_rng(seed).integers(len(names)))]
        scene = build_scene(SceneConfig(objects=(ObjectPlacement(name),), seed=seed))
        robot = scene.robot
        cloud = DepthCamera(scene).observe(scene.new_data(), n_points=1024, rng=np.random.default_rng(seed))
        bps = BasisPointSet.from_config(BpsConfig())
        obs = observation_from_cloud(cloud.points_world, bps, float(scene.table_top_z))
        world = WorldModel.from_scene(scene, include_objects=False).with_object_cloud(obs.points_world)
        prop = GeneratorProposer(gen, robot)  # type: ignore[arg-type]
        st = FpteStrategy(prop, ev, robot, StrategyConfig(k=kmax, planner="fabrics", seed=seed))  # type: ignore[arg-type]
        tg = st.targets(obs, prop.propose(obs, kmax, seed))
        for k in ks:
            out[f"decision_seed{seed}_{name}_k{k}"] = dict(
                q=robot.q_home.copy(), Ts=tg.Ts_world_palm[:k], th=tg.thetas_pre[:k],
                world=_world_arrays(world), Twb=scene.T_world_base,
            )  # fmt: skip
    base = make_problem(0, kmax)  # as `fpte bench planners`: the first K of the most
    for k in ks:
        out[f"bench_k{k}"] = dict(
            q=base.q_start, Ts=base.targets.Ts_world_palm[:k], th=base.targets.thetas_pre[:k],
            world=_world_arrays(base.world), Twb=base.scene.T_world_base,
        )  # fmt: skip
    return out


def _run(tree: str, probs_path: str, repeat: int) -> dict[str, dict[str, object]]:
    env = dict(os.environ, PYTHONPATH=os.path.join(tree, "src"))
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as f:
        out = f.name
    cmd = [sys.executable, "-c", _CHILD, probs_path, str(repeat), out]
    subprocess.run(cmd, check=True, env=env, cwd=tree)
    with open(out) as fh:
        return json.load(fh)  # type: ignore[no-any-return]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--a", required=True, help="tree A (its src/ is imported)")
    ap.add_argument("--b", required=True, help="tree B")
    ap.add_argument("--k", default="128,512")
    ap.add_argument("--seeds", default="0,1", help="the decision problems' scene seeds")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    ks = [int(v) for v in args.k.split(",")]
    probs = build_problems(ks, [int(v) for v in args.seeds.split(",")])
    with tempfile.NamedTemporaryFile(suffix=".pkl", delete=False) as f:
        pickle.dump(probs, f)
        probs_path = f.name
    rounds = []
    for r in range(args.rounds):
        a = _run(args.a, probs_path, args.repeat)
        b = _run(args.b, probs_path, args.repeat)
        for key in probs:
            ra, rb = a[key], b[key]
            ratio = float(np.median(rb["walls"]) / np.median(ra["walls"]))
            same_reached = ra["reached"] == rb["reached"]
            same_free = ra["free"] == rb["free"]
            dq = float(np.abs(np.asarray(ra["q_term"]) - np.asarray(rb["q_term"])).max())
            ta = {k: round(v, 3) for k, v in ra["timings"].items()}
            tb = {k: round(v, 3) for k, v in rb["timings"].items()}
            print(f"round {r} {key}: wall A {np.median(ra['walls']):.3f} s B {np.median(rb['walls']):.3f} s "
                  f"B/A {ratio:.2f}; reached A {np.mean(ra['reached']):.3f} B {np.mean(rb['reached']):.3f} "
                  f"free A {np.mean(ra['free']):.3f} B {np.mean(rb['free']):.3f}; "
                  f"same reached {same_reached} same free {same_free} max |dq_terminal| {dq:.2e}\n"
                  f"  A {ta}\n  B {tb}", flush=True)  # fmt: skip
            rounds.append(dict(
                round=r, problem=key, ratio_b_over_a=ratio, wall_a=ra["walls"], wall_b=rb["walls"],
                timings_a=ra["timings"], timings_b=rb["timings"],
                reached_a=float(np.mean(ra["reached"])), reached_b=float(np.mean(rb["reached"])),
                free_a=float(np.mean(ra["free"])), free_b=float(np.mean(rb["free"])),
                same_reached=same_reached, same_free=same_free, max_abs_dq_terminal=dq,
            ))  # fmt: skip
    if args.json:
        from fpte.experiments.machine import machine_info

        summary = {
            "command": " ".join(sys.argv),
            "machine": machine_info(),
            "load_average": os.getloadavg(),
            "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "rounds": rounds,
        }
        with open(args.json, "w") as fh:
            json.dump(summary, fh, indent=1)


if __name__ == "__main__":
    main()

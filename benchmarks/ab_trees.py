"""Paired timing of one plan by two trees of fpte in one process: a git ref (the base) and the
working tree, calls alternating, so that a shared VM's drift (2x within minutes here) hits both
alike. The base's ``src/fpte`` is exported from git and imported under another name
(``fpte_ab_base``, its absolute imports rewritten), so both packages live side by side.

    python benchmarks/ab_trees.py REF [--planner fabrics] [--k 128] [--seed 0] [--object NAME]
        [--rounds 8] [--json FILE]

The scene is `fpte bench decision`'s (a seeded train object, or ``--object``), its targets the
shipped default generator's K proposals with the shipped evaluator (the same for both trees:
the weights are the working tree's). Reported: each tree's min / median wall time and planner
timings over the rounds, and the median of the paired ratios base / new. ``--fresh-world``
builds the planning world anew for every plan (outside the timer), as a new observation does,
so what a planner caches per world is paid in every timed plan. The two trees' plans
must agree on reached and collision-free rates, or the comparison is refused (unless
``--outcome-may-differ``: a change of the policy, both trees' rates reported).
"""

from __future__ import annotations

import argparse
import importlib
import json
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ALIAS = "fpte_ab_base"


def export_base(ref: str, into: Path) -> None:
    """``src/fpte`` at ``ref`` as package ``ALIAS`` under ``into``."""
    tar = subprocess.run(
        ["git", "-C", str(ROOT), "archive", ref, "src/fpte"], check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=tar, check=True)
    (into / "src" / "fpte").rename(into / ALIAS)
    pat = re.compile(r"\b(from|import) fpte\b")
    for f in (into / ALIAS).rglob("*.py"):
        text = f.read_text()
        text = pat.sub(lambda m: f"{m.group(1)} {ALIAS}", text).replace('"fpte.', f'"{ALIAS}.')
        f.write_text(text)


def make_plan(pkg: str, a: argparse.Namespace) -> tuple[Callable[[], object], str]:
    m = lambda n: importlib.import_module(pkg + n)  # noqa: E731
    rng = np.random.default_rng(a.seed)
    names = m(".scene.objects").list_objects("train")
    name = a.object or names[int(rng.integers(len(names)))]
    sc = m(".scene.scene_config")
    scene = m(".scene.scene").build_scene(sc.SceneConfig(objects=(sc.ObjectPlacement(name),), seed=a.seed))
    robot = scene.robot
    cloud = (
        m(".scene.camera")
        .DepthCamera(scene)
        .observe(scene.new_data(), n_points=1024, rng=np.random.default_rng(a.seed))
    )
    bps = m(".bps")
    obs = m(".pipeline.observation").observation_from_cloud(
        cloud.points_world, bps.BasisPointSet.from_config(bps.BpsConfig()), float(scene.table_top_z)
    )
    base_world = m(".planning.world_model").WorldModel.from_scene(scene, include_objects=False)
    world = base_world.with_object_cloud(obs.points_world)
    models, pp = m(".models"), m(".pipeline")
    weights = ROOT / "src" / "fpte" / "assets" / "models"
    default = importlib.import_module("fpte._defaults").DEFAULT_GENERATOR
    gen = models.load_model(weights / f"{default}.safetensors", kind="generator")
    ev = models.load_model(weights / "evaluator.safetensors", kind="evaluator")
    prop = pp.GeneratorProposer(gen, robot)
    st = pp.FpteStrategy(prop, ev, robot, pp.StrategyConfig(k=a.k, planner=a.planner, seed=a.seed))
    grasps = prop.propose(obs, a.k, a.seed)
    planner = st.planner_for(scene.T_world_base)
    targets = st.targets(obs, grasps)
    planner.plan(robot.q_home, targets, world)  # warm-up: kernels compiled or loaded
    if not a.fresh_world:
        return (lambda: planner.plan(robot.q_home, targets, world)), name
    holder: dict[str, object] = {}

    def fresh() -> object:  # a new observation's world: nothing cached for its cloud
        holder["w"] = base_world.with_object_cloud(obs.points_world)
        return planner.plan(robot.q_home, targets, holder["w"])

    return fresh, name


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ref")
    ap.add_argument("--planner", default="fabrics")
    ap.add_argument("--k", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--object", default=None)
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--fresh-world", action="store_true", help="a new world (cloud) for every plan")
    ap.add_argument(
        "--outcome-may-differ",
        action="store_true",
        help="time trees whose plans differ (a change of the policy); both outcomes are reported",
    )
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    from fpte.experiments.machine import machine_info

    tmp = Path(tempfile.mkdtemp(prefix="fpte_ab_"))
    export_base(a.ref, tmp)
    sys.path.insert(0, str(tmp))
    plans = {}
    for label, pkg in (("base", ALIAS), ("new", "fpte")):
        plans[label], name = make_plan(pkg, a)
    rows: dict[str, list[dict[str, float]]] = {"base": [], "new": []}
    last: dict[str, object] = {}
    for r in range(a.rounds):
        for label in ("base", "new") if r % 2 == 0 else ("new", "base"):
            t0 = time.perf_counter()
            res = plans[label]()
            wall = time.perf_counter() - t0
            last[label] = res
            rows[label].append(
                {
                    "wall_s": wall,
                    "reached": float(np.mean(res.reached)),  # type: ignore[attr-defined]
                    "collision_free": float(np.mean(res.collision_free)),  # type: ignore[attr-defined]
                    **{k: float(v) for k, v in res.timings.items()},  # type: ignore[attr-defined]
                }
            )
    for key in ("reached", "collision_free"):
        if {r[key] for r in rows["base"]} != {r[key] for r in rows["new"]} and not a.outcome_may_differ:
            sys.exit(f"the trees' plans differ in {key}: {rows['base'][0][key]} vs {rows['new'][0][key]}")
    same = {
        f: bool(np.array_equal(getattr(last["base"], f), getattr(last["new"], f)))
        for f in ("trajectories", "reached", "collision_free", "q_terminal")
    }
    print("identical to the base's plan, bit for bit: " + ", ".join(f"{f} {v}" for f, v in same.items()))
    ratio = [b["wall_s"] / n["wall_s"] for b, n in zip(rows["base"], rows["new"], strict=True)]
    out = {
        "ref": a.ref,
        "object": name,
        "planner": a.planner,
        "k": a.k,
        "rounds": a.rounds,
        "fresh_world": a.fresh_world,
        "identical": same,
        "machine": machine_info(),
        "summary": {
            label: {
                k: {"min": float(np.min([r[k] for r in rs])), "median": float(np.median([r[k] for r in rs]))}
                for k in rs[0]
            }
            for label, rs in rows.items()
        },
        "paired_ratio_base_over_new": {
            "median": float(np.median(ratio)),
            "min": float(min(ratio)),
            "max": float(max(ratio)),
        },
    }
    for label in ("base", "new"):
        s = out["summary"][label]  # type: ignore[index]
        print(
            f"{label:4s} wall min/median {s['wall_s']['min']:.3f} / {s['wall_s']['median']:.3f} s  "
            + "  ".join(
                f"{k} {s[k]['min']:.3f}/{s[k]['median']:.3f}"
                for k in ("rollout_s", "hold_check_s", "path_check_s", "final_check_s", "optimize_s")
                if k in s
            )
            + f"  reached {s['reached']['min']:.3f}"
        )
    print(f"{name}, {a.planner} at K = {a.k}: paired wall ratio base / new, median {np.median(ratio):.3f}")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

"""The reach screen and the via poses, scene by scene, in a shelf.

For `fpte eval`'s scenes of one environment (val objects, seed 0, drawn cameras): the shipped
generator's K proposals (evaluator-guided, as FPTE proposes them), and per scene

- how many of ``oversample * K`` proposals (the generator's own, no turned copies) and of the
  ``oversample * K`` best-scored turned copies (`fpte.pipeline.reach_screen`) have a
  collision-free goal IK solution against the observed world;
- for the K the screen keeps, fabrics pulled straight at them (``FabricsConfig(via=None)``),
  the same with the vias' longer horizon, and fabrics through its vias (the default): the share
  of targets reached and the evaluator's best score at a collision-free trajectory's end.

    python benchmarks/shelf_screen_vias.py [--env shelf:tall] [--scenes 3,4,5,6] [--k 64]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np


def main() -> None:
    from fpte.data.generate import scene_seed
    from fpte.experiments.evaluate import EvalConfig, SceneRunner, episode_camera, resolve_objects
    from fpte.pipeline.fpte_strategy import terminal_grasps
    from fpte.pipeline.observation import observe_world
    from fpte.pipeline.reach_screen import ReachScreenConfig, reach_screen
    from fpte.planning import make_planner
    from fpte.planning.fabrics import FabricsConfig
    from fpte.scene.environment import Environment
    from fpte.scene.scene import build_scene

    ap = argparse.ArgumentParser()
    ap.add_argument("--env", default="shelf:tall", help="an environment name (`Environment.parse`)")
    ap.add_argument("--scenes", default="3,4,5,6")
    ap.add_argument("--k", type=int, default=64)
    ap.add_argument("--generator", default="diffusion_d8")
    a = ap.parse_args()
    env = Environment.parse(a.env)
    cfg = EvalConfig(objects="val", generator=a.generator, strategies=("fpte",), environment=env)
    names, user = resolve_objects("val")
    runner = SceneRunner(cfg, user, names)
    st, robot = runner.strategies[0], runner.robot
    screen = ReachScreenConfig(mode="on")
    plain = dataclasses.replace(screen, yaws_deg=(0.0,))
    base = FabricsConfig()
    assert base.via is not None
    longer = base.horizon_s + base.via.extra_horizon_s
    planners = {
        "straight": FabricsConfig(via=None),
        "straight, longer horizon": FabricsConfig(via=None, horizon_s=longer),
        "vias": base,
    }
    for i in (int(x) for x in a.scenes.split(",")):
        name = names[i % len(names)]
        seed = int(np.random.default_rng(scene_seed(cfg.seed, i)).integers(2**31))
        scene = build_scene(env.scene_config(names, name, seed), robot=robot, user_objects=user)
        obs, world = observe_world(
            scene, scene.new_data(), runner.basis, rng=np.random.default_rng(seed), noise=episode_camera(seed)
        )
        wide = st.proposer.propose(obs, a.k * screen.oversample, seed)
        args = (obs, world, scene.start, scene.T_world_base, robot, st.evaluator)
        own = reach_screen(wide, a.k * screen.oversample, *args, plain)
        kept = reach_screen(st.proposer.propose(obs, a.k, seed), a.k, *args, screen)
        turned = reach_screen(st.proposer.propose(obs, a.k, seed), a.k * screen.oversample, *args, screen)
        parts = [
            f"IK-reachable: own {int(own.reachable.sum())}/{own.screened}, "
            f"turned {int(turned.reachable.sum())}/{turned.screened}"
        ]
        targets = st.targets(obs, kept.grasps)
        for label, c in planners.items():
            r = make_planner("fabrics", robot, scene.T_world_base, config=c).plan(scene.start, targets, world)
            res = terminal_grasps(obs, r.Ts_world_palm_terminal, r.q_terminal, kept.grasps, robot.n_arm)
            s = st.evaluator.score(obs.bps, res)
            best = float(s[r.collision_free].max()) if r.collision_free.any() else float("nan")
            parts.append(f"{label}: reached {r.reached.mean():.2f}, best {best:.2f}")
        print(f"{i} {name}: " + " | ".join(parts), flush=True)


if __name__ == "__main__":
    main()

"""Where fabrics leaves FPTE's targets in a shelf: reached share and final palm position per scene.

For `fpte eval`'s scenes of one environment (val objects, seed 0), the generator's K proposals
(evaluator-guided, as FPTE proposes them) are planned from the scene's start with the default
fabrics planner against the observed world; printed per scene: targets reached, collision-free
share, the targets' mean palm x and z, the unreached copies' median final palm x and z, the
median palm position error, and the shelf's open side and top board height.

    python benchmarks/shelf_reach.py [--shelf tall] [--scenes 0,3,5,7] [--k 64] [--generator diffusion_d8]
"""

from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    from fpte.data.generate import scene_seed
    from fpte.experiments.evaluate import EvalConfig, SceneRunner, episode_camera, resolve_objects
    from fpte.pipeline.observation import observe_world
    from fpte.scene.environment import Environment
    from fpte.scene.scene import build_scene
    from fpte.scene.scene_config import get_shelf

    ap = argparse.ArgumentParser()
    ap.add_argument("--shelf", default="tall")
    ap.add_argument("--scenes", default="0,3,5,7")
    ap.add_argument("--k", type=int, default=64)
    ap.add_argument("--generator", default="diffusion_d8")
    ap.add_argument("--evaluator", default="evaluator")
    a = ap.parse_args()
    env = Environment.named(shelf=a.shelf)
    cfg = EvalConfig(
        objects="val", generator=a.generator, evaluator=a.evaluator, strategies=("fpte",), environment=env
    )
    names, user = resolve_objects("val")
    runner = SceneRunner(cfg, user, names)
    strategy = runner.strategies[0]
    shelf = get_shelf(a.shelf)
    for i in (int(x) for x in a.scenes.split(",")):
        name = names[i % len(names)]
        seed = int(np.random.default_rng(scene_seed(cfg.seed, i)).integers(2**31))
        scene = build_scene(env.scene_config(names, name, seed), robot=runner.robot, user_objects=user)
        obs, world = observe_world(
            scene, scene.new_data(), runner.basis, rng=np.random.default_rng(seed), noise=episode_camera(seed)
        )
        targets = strategy.targets(obs, strategy.proposer.propose(obs, a.k, seed))  # type: ignore[attr-defined]
        res = strategy.planner_for(scene.T_world_base).plan(scene.start, targets, world)
        T, P, r = targets.Ts_world_palm, res.Ts_world_palm_terminal, res.reached
        err = np.linalg.norm(P[:, :3, 3] - T[:, :3, 3], axis=1)
        short = f"x {np.median(P[~r, 0, 3]):.2f} z {np.median(P[~r, 2, 3]):.2f}" if (~r).any() else "-"
        print(
            f"{name}: reached {int(r.sum())}/{len(r)}, free {res.collision_free.mean():.2f}, targets x "
            f"{T[:, 0, 3].mean():.2f} z {T[:, 2, 3].mean():.2f}, unreached end at palm {short}, "
            f"error median {np.median(err):.3f} m; shelf front x {shelf.front_x:.2f}, board z "
            f"{scene.table_top_z + shelf.board_height:.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()

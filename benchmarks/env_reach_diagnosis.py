"""Why grasps fail in an environment: the targets, their pre-grasp hands, IK to them.

Usage: python benchmarks/env_reach_diagnosis.py [--shelf NAME] [--camera env|table|shelf]
       [--objects book_v02,bottle_v01,...] [--generator cvae] [--k 64] [--oversample 4] [--seed 1]

Per scene (object i of --objects, its seed drawn as `fpte eval` draws it): of the K targets the
strategy plans to (evaluator-guided, ``oversample * K`` proposed), how many approach from above
(palm normal within 45 degrees of down); how many pre-grasp hands (theta_p at the target, and
backed off 10 cm along the approach) clear the environment's boxes; how many targets the arm
reaches by IK (`solve_goal_ik` against the boxes alone, 32 seeds); and how many of those IK
solutions also clear the observed clouds (the planner's whole world); and how many pre-grasp hands
at the target clear the observed clouds (no IK: ``--no-ik`` gives this column alone, quickly).
``--frame world`` expresses the grasps in the world-aligned object frame instead of the
view-canonical one (`object_frame_from_cloud`). ``--camera table`` / ``shelf``
observes with the table cell's / the shelf cell's camera pose instead of the environment's own:
it separates the viewpoint from the geometry."""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
import torch

from fpte.bps import BasisPointSet, BpsConfig
from fpte.data.generate import scene_seed
from fpte.experiments.evaluate import Environment
from fpte.grasp import Grasps
from fpte.pipeline import Observation, observe_world
from fpte.pipeline.components import load_evaluator, make_proposer
from fpte.planning import CollisionChecker, GoalIkConfig, WorldModel, solve_goal_ik
from fpte.planning.collision import box_signed_distance
from fpte.robot import RobotModel, robot_core
from fpte.robot.hand import HandKinematics
from fpte.scene.scene import Scene, build_scene
from fpte.scene.scene_config import CameraConfig, get_shelf

OBJECTS = "book_v02,bottle_v01,box_v01,can_v01,cup_v01,cylinder_v01"  # val split, one per family
BACK_OFF = 0.10  # m along the approach


def _camera(kind: str, h: float) -> CameraConfig | None:
    if kind == "table":
        return CameraConfig(pos=(1.25, 0.0, h + 0.55), lookat=(0.62, 0.0, h + 0.02))
    if kind == "shelf":  # the tall shelf cell's camera (`Environment.scene_config`)
        s = get_shelf("tall")
        x_mid = 0.5 * sum(s.placement().x_range)
        return CameraConfig(
            pos=(s.front_x - 0.33, 0.45, h + min(0.45, s.board_height + 0.17)), lookat=(x_mid, 0.0, h + 0.05)
        )
    return None


def _hands_clear(robot: RobotModel, Ts: np.ndarray, thetas: np.ndarray, boxes: tuple) -> np.ndarray:  # type: ignore[type-arg]
    """[K] the pre-grasp hand at the target and backed off along the approach clears the boxes."""
    hand = HandKinematics(robot)
    _, sph = hand.forward(thetas)  # [K, S, 3] palm frame
    ok = np.ones(len(Ts), bool)
    for back in (0.0, BACK_OFF):
        p = np.einsum("kij,ksj->ksi", Ts[:, :3, :3], sph) + Ts[:, None, :3, 3] - back * Ts[:, None, :3, 0]
        d = box_signed_distance(torch.from_numpy(p), *boxes).numpy().min(-1) - hand.sphere_radii
        ok &= d.min(1) > 0
    return ok


def _hands_clear_of_clouds(
    robot: RobotModel, Ts: np.ndarray, thetas: np.ndarray, world: WorldModel
) -> np.ndarray:
    """[K] the pre-grasp hand at the target clears the observed clouds (the planner's spheres)."""
    hand = HandKinematics(robot)
    _, sph = hand.forward(thetas)  # [K, S, 3] palm frame
    p = np.einsum("kij,ksj->ksi", Ts[:, :3, :3], sph) + Ts[:, None, :3, 3]
    c, r = world.object_spheres_centers, world.object_spheres_radii
    if len(c) == 0:
        return np.ones(len(Ts), bool)
    d = (
        np.linalg.norm(p[:, :, None] - c[None, None], axis=-1)
        - r[None, None]
        - hand.sphere_radii[None, :, None]
    )
    return d.min(axis=(1, 2)) > 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--shelf", default=None)
    ap.add_argument("--camera", default="env", choices=("env", "table", "shelf"))
    ap.add_argument(
        "--frame", default="view", choices=("view", "world", "both"),
        help="object frame: view-canonical (turned about z for the camera; default), world-aligned, or both"
        " (one row each, same scene and cloud)",
    )  # fmt: skip
    ap.add_argument("--no-ik", action="store_true", help="skip the IK columns (reported as -1): quick")
    ap.add_argument("--objects", default=OBJECTS)
    ap.add_argument("--generator", default="cvae")
    ap.add_argument("--k", type=int, default=64)
    ap.add_argument("--oversample", type=int, default=4)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    robot = RobotModel.lbr4_allegro()
    basis = BasisPointSet.from_config(BpsConfig())
    ev = load_evaluator("evaluator")
    prop = make_proposer(args.generator, robot, ev, args.oversample)
    names = args.objects.split(",")
    env = Environment.named(shelf=args.shelf)
    print(
        "scene object: targets / from above / hands clear boxes / hands clear of clouds / IK reached"
        " / IK clear of clouds"
    )
    frames = ("world", "view") if args.frame == "both" else (args.frame,)
    tot = {f: np.zeros(6, int) for f in frames}
    for i, name in enumerate(names):
        seed = int(np.random.default_rng(scene_seed(args.seed, i)).integers(2**31))
        cfg = env.scene_config(names, name, seed)
        cam = _camera(args.camera, cfg.table.height)
        scene = build_scene(cfg if cam is None else dataclasses.replace(cfg, camera=cam), robot=robot)
        for f in frames:
            obs, world = observe_world(
                scene, scene.new_data(), basis, rng=np.random.default_rng(seed), view_canonical=f == "view"
            )
            row = _row(robot, scene, obs, world, prop.propose(obs, args.k, seed), args.no_ik)
            tot[f] += row
            print(f"{i} {name} ({f} frame): " + " / ".join(map(str, row)), flush=True)
    for f in frames:
        print(f"total ({f} frame): " + " / ".join(map(str, tot[f])))


def _row(
    robot: RobotModel, scene: Scene, obs: Observation, world: WorldModel, g: Grasps, no_ik: bool
) -> np.ndarray:
    """[6] one scene's counts: targets, from above, hands clear of the boxes, hands clear of the
    clouds, IK reached, IK clear of the clouds (the last two -1 with ``no_ik``)."""
    Ts = g.to_world(obs.T_world_object)
    boxes = tuple(
        torch.from_numpy(np.array(a)) for a in (world.box_centers, world.box_rotations, world.box_half_sizes)
    )
    above = int(np.sum(Ts[:, 2, 0] < -np.cos(np.pi / 4)))
    clear = int(_hands_clear(robot, Ts, g.thetas_pre, boxes).sum())
    clear_clouds = int(_hands_clear_of_clouds(robot, Ts, g.thetas_pre, world).sum())
    if no_ik:
        return np.array([len(g), above, clear, clear_clouds, -1, -1])
    static = CollisionChecker(robot, world.without_object(), T_world_base=scene.T_world_base)
    ik = solve_goal_ik(
        robot_core(robot, scene.T_world_base), Ts, g.thetas_pre, scene.start, static,
        GoalIkConfig(seeds=32, restarts=2),
    )  # fmt: skip
    reached = ik.ok
    full = CollisionChecker(robot, world, T_world_base=scene.T_world_base)
    free = int((~full.in_collision(ik.qs[reached])).sum()) if reached.any() else 0
    return np.array([len(g), above, clear, clear_clouds, int(reached.sum()), free])


if __name__ == "__main__":
    main()

"""`fpte demo`: build the default scene, look at the object, grasp it in physics."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from fpte.cli._common import write_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="scene -> camera -> scripted top-down grasp in physics")
    p.add_argument("--object", default="box_01", help="built-in object name (see `fpte scene --list`)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="fpte-demo", help="folder for the pictures")
    p.add_argument("--no-render", action="store_true", help="skip the PNGs")
    p.add_argument("--json", default=None, help="also write the outcome as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fpte.grasp.scripted import scripted_top_down
    from fpte.robot import BatchKinematics
    from fpte.scene.camera import DepthCamera
    from fpte.scene.pointcloud import object_frame_from_cloud
    from fpte.scene.scene import build_scene
    from fpte.scene.scene_config import ObjectPlacement, SceneConfig
    from fpte.sim.execution import GraspExecutor

    t0 = time.perf_counter()
    scene = build_scene(SceneConfig(objects=(ObjectPlacement(args.object),), seed=args.seed))
    d = scene.new_data()
    obs = DepthCamera(scene).observe(d, rng=np.random.default_rng(args.seed))
    T_wo = object_frame_from_cloud(obs.points_world)
    pts = obs.points_world
    lo, hi = pts.min(0), pts.max(0)
    center = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (scene.table_top_z + hi[2]) / 2])
    print(
        f"scene: object {args.object} ({scene.objects[0].mass():.3f} kg), table top at "
        f"z = {scene.table_top_z:.2f} m; camera sees {obs.n_visible} object pixels"
    )
    print(f"object frame from the cloud: origin {np.round(T_wo[:3, 3], 3)}")
    out = Path(args.out)
    if not args.no_render:
        from fpte.scene.render import camera_view, depth_to_png, render_rgb, save_png

        out.mkdir(parents=True, exist_ok=True)
        save_png(render_rgb(scene, d, points=obs.points_world), out / "scene.png")
        save_png(camera_view(scene, d), out / "camera_rgb.png")
        depth_to_png(obs.depth, out / "camera_depth.png")
        print(f"pictures: {out}/scene.png, camera_rgb.png, camera_depth.png")
    kin = BatchKinematics(scene.robot, scene.T_world_base)
    # fingers along the object's shorter horizontal side: pinch across its narrow width
    ext = hi[:2] - lo[:2]
    yaw = 0.0 if ext[0] <= ext[1] else np.pi / 2
    grasp = scripted_top_down(kin, scene.robot.q_home, center, yaw=yaw)
    res = GraspExecutor(scene).execute(grasp.trajectory[None], grasp.traj_dt, grasp.theta_grasp[None])
    outcome = "SUCCESS" if res.success[0] else ("DIVERGED" if res.diverged[0] else "FAILURE")
    print(
        f"grasp: {outcome} — object rose {res.object_rise[0] * 100:.1f} cm, in hand: "
        f"{bool(res.object_in_hand[0])}, unintended contact: {bool(res.unintended_contact[0])}, "
        f"hand-table contact: {bool(res.hand_table_contact[0])}"
    )
    print(f"done in {time.perf_counter() - t0:.1f} s")
    write_json(
        args.json,
        {
            "object": args.object,
            "seed": args.seed,
            "success": bool(res.success[0]),
            "diverged": bool(res.diverged[0]),
            "object_rise_m": float(res.object_rise[0]),
            "unintended_contact": bool(res.unintended_contact[0]),
        },
    )
    return 0

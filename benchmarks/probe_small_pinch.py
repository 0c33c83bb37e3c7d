"""Can the hand lift the small random shapes with a tip pinch on the table? A physics probe.

For each mesh of DIR under ``--max-cm`` (largest extent), stood on the table at (0.62, 0): the
palm faces down with its finger direction along a horizontal pinch axis (``--yaws`` of them);
the index and thumb fingertip sites go to the object's two extreme points along that axis, at
the height where the tip spheres just clear the table (``--tip-lift`` above resting on it),
``--squeeze`` past them for theta_g and ``--pre-clear`` out for theta_p (fingertip IK; the middle
and ring fingers stay at theta_open); the palm height and its offset along the axis are
searched for the smallest IK residual. Each variant's arm goes start -> 10 cm above -> the
pre-grasp in joint space (no planner), and all variants of an object execute in one batched
physics run with the data engine's success test (no model anywhere).

Usage: python benchmarks/probe_small_pinch.py DIR [--max-cm 5] [--json F]
"""

from __future__ import annotations

import argparse
import json
import warnings

import mujoco
import numpy as np

from fpte.robot import BatchKinematics
from fpte.robot.hand import HandKinematics, fingertip_ik
from fpte.robot.ik import IkConfig, solve_palm_ik
from fpte.scene.objects import load_mesh_directory
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig
from fpte.sim.execution import GraspExecutor

INDEX, THUMB = 0, 3


def _object_points(scene, d) -> np.ndarray:
    m = scene.model
    body = scene.object_body_ids[0]
    pts = []
    for g in range(m.ngeom):
        if m.geom_bodyid[g] != body or m.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        mid = m.geom_dataid[g]
        v = m.mesh_vert[m.mesh_vertadr[mid] : m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
        pts.append(v @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g])
    return np.concatenate(pts)


def _palm_pose(origin: np.ndarray, axis: np.ndarray) -> np.ndarray:
    x = np.array([0.0, 0.0, -1.0])  # palm normal down: the fingers curl downward
    z = axis  # finger direction along the pinch axis
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = origin
    return T


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("--max-cm", type=float, default=5.0)
    ap.add_argument("--density", type=float, default=500.0)
    ap.add_argument("--yaws", type=int, default=8, help="pinch axes over 180 degrees")
    ap.add_argument("--tip-lift", type=float, default=0.002, help="tip sphere above the table (m)")
    ap.add_argument("--squeeze", type=float, default=0.01)
    ap.add_argument("--pre-clear", type=float, default=0.015)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        objs = load_mesh_directory(a.dir, density=a.density)
    out: dict[str, object] = {}
    total = [0, 0]
    for name, spec in sorted(objs.items()):
        ext = spec.extents()
        if 100 * float(ext.max()) >= a.max_cm:
            continue
        cfg = SceneConfig(objects=(ObjectPlacement(name, xy=(0.62, 0.0), yaw=0.0),))
        scene = build_scene(cfg, user_objects={name: spec})
        robot = scene.robot
        kin = BatchKinematics(robot, scene.T_world_base)
        hand = HandKinematics(robot)
        d = scene.new_data()
        mujoco.mj_forward(scene.model, d)
        P = _object_points(scene, d)
        c = P.mean(0)
        z_tip = scene.table_top_z + hand.tip_radius + a.tip_lift
        trajs, thetas, tags = [], [], []
        for yaw in np.linspace(0.0, np.pi, a.yaws, endpoint=False):
            axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])
            s = (P[:, :2] - c[:2]) @ axis[:2]
            far, near = c[:2] + s.max() * axis[:2], c[:2] + s.min() * axis[:2]
            r = hand.tip_radius

            def tips(out_m: float) -> tuple[np.ndarray, np.ndarray]:
                # tip-site targets: the sphere's surface at the extreme point, moved out_m outward
                i = np.r_[far + (r + out_m) * axis[:2], z_tip]
                t = np.r_[near - (r + out_m) * axis[:2], z_tip]
                return i, t

            best = None
            for h in np.arange(0.03, 0.13, 0.01):
                for off in np.arange(-0.10, 0.001, 0.01):
                    T = _palm_pose(np.r_[c[:2] + off * axis[:2], z_tip + h], axis)
                    Tinv = np.linalg.inv(T)
                    tg = np.tile(robot.theta_open, (2, 1))
                    targets = np.zeros((2, hand.n_tips, 3))
                    for b, out_m in enumerate((a.pre_clear, -a.squeeze)):
                        i, t = tips(out_m)
                        targets[b, INDEX] = (Tinv @ np.r_[i, 1.0])[:3]
                        targets[b, THUMB] = (Tinv @ np.r_[t, 1.0])[:3]
                    active = np.zeros((2, hand.n_tips), bool)
                    active[:, [INDEX, THUMB]] = True
                    th, res = fingertip_ik(hand, tg, targets, active, iterations=60)
                    err = float(res[0].max())  # theta_p must be exact; theta_g pushes past
                    if best is None or err < best[0]:
                        best = (err, T, th)
            assert best is not None
            err, T, th = best
            if err > 0.004:
                continue
            theta_p, theta_g = th
            # middle and ring stay open: they must clear the table
            tips_p, _ = hand.forward(theta_p[None])
            world_tips = (T[:3, :3] @ tips_p[0].T).T + T[:3, 3]
            if world_tips[[1, 2], 2].min() < scene.table_top_z + hand.tip_radius + 0.003:
                continue
            ikc = IkConfig(seeds=16, iterations=100)
            T_hover = T.copy()
            T_hover[2, 3] += 0.10
            ik_h = solve_palm_ik(kin, T_hover[None], theta_p[None], ikc, q_seed=robot.q_home)
            ik_p = solve_palm_ik(kin, T[None], theta_p[None], ikc, q_seed=ik_h.qs[0])
            if not (ik_h.converged[0] and ik_p.converged[0]):
                continue
            n = 20
            sgrid = np.linspace(0.0, 1.0, n)[:, None]
            q0 = robot.q_home.astype(float)
            q_h = ik_h.qs[0].copy()
            q_h[robot.n_arm :] = theta_p
            traj = np.concatenate([q0 + sgrid * (q_h - q0), q_h + sgrid[1:] * (ik_p.qs[0] - q_h)])
            trajs.append(traj)
            thetas.append(theta_g)
            tags.append(float(yaw))
        if not trajs:
            print(f"{name}: no pinch variant reachable")
            continue
        res = GraspExecutor(scene).execute(np.stack(trajs), 1.0 / 19, np.stack(thetas))
        ok = int(res.success.sum())
        total[0] += ok
        total[1] += len(tags)
        out[name] = {
            "extent_cm": [round(100 * float(e), 2) for e in ext],
            "mass_kg": spec.mass(),
            "variants": len(tags),
            "successes": ok,
            "yaws_ok_deg": [round(np.degrees(y)) for y, s in zip(tags, res.success) if s],
            "max_rise_cm": float(np.nanmax(res.object_rise) * 100),
            "diverged": int(res.diverged.sum()),
        }
        print(
            f"{name:10s} {100 * ext[0]:4.1f} x {100 * ext[1]:4.1f} x {100 * ext[2]:4.1f} cm "
            f"{1000 * spec.mass():6.1f} g: {ok}/{len(tags)} pinches lifted it "
            f"(highest rise {out[name]['max_rise_cm']:.1f} cm)"
        )
    print(f"all: {total[0]}/{total[1]}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()

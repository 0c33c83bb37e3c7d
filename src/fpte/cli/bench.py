"""`fpte bench sim|planners|decision|datagen`: timings (benchmarks, never tests)."""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from functools import partial

import numpy as np

from fpte.cli._common import write_json
from fpte.experiments.machine import machine_line, with_machine


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks")
    bsub = p.add_subparsers(dest="bench", required=True)
    s = bsub.add_parser("sim", help="mj_step, FK+Jacobians, point cloud, BPS timings")
    s.add_argument("--repeat", type=int, default=20)
    s.add_argument("--json", default=None)
    s.set_defaults(func=run_sim)
    try:
        from fpte.cli import bench_planners

        bench_planners.add_parser(bsub)
    except ImportError:
        pass
    try:
        from fpte.cli import bench_decision

        bench_decision.add_parser(bsub)
    except ImportError:
        pass
    try:
        from fpte.cli import bench_datagen

        bench_datagen.add_parser(bsub)
    except ImportError:
        pass


def _time(fn: Callable[[], object], repeat: int) -> float:
    fn()  # warm up
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def run_sim(args: argparse.Namespace) -> int:
    import mujoco

    from fpte.bps import BasisPointSet, BpsConfig
    from fpte.robot import BatchKinematics
    from fpte.scene.camera import DepthCamera
    from fpte.scene.scene import build_scene
    from fpte.scene.scene_config import SceneConfig

    scene = build_scene(SceneConfig())
    m = scene.model
    d = scene.new_data()
    rows: dict[str, float] = {}
    n = 2000

    def steps() -> None:
        for _ in range(n):
            mujoco.mj_step(m, d)

    rows["mj_step_us"] = _time(steps, 3) / n * 1e6
    kin = BatchKinematics(scene.robot, scene.T_world_base)
    lo, hi = scene.robot.joint_limits
    rng = np.random.default_rng(0)
    for B in (1, 128, 1024):
        qs = rng.uniform(lo, hi, size=(B, scene.robot.n_joints))
        rows[f"fk_B{B}_ms"] = _time(partial(kin.forward, qs), args.repeat) * 1e3
        rows[f"fk_jac_B{B}_ms"] = _time(partial(kin.jacobians, qs), args.repeat) * 1e3
    cam = DepthCamera(scene)
    rows["point_cloud_ms"] = _time(lambda: cam.observe(d), args.repeat) * 1e3
    cloud = cam.observe(d, n_points=2048).points_world
    bps = BasisPointSet.from_config(BpsConfig())
    rows["bps_1_ms"] = _time(lambda: bps.encode(cloud - cloud.mean(0)), args.repeat) * 1e3
    clouds = np.stack([cloud - cloud.mean(0)] * 64)
    rows["bps_64_ms"] = _time(lambda: bps.encode_batch(clouds), max(3, args.repeat // 4)) * 1e3
    w, h = scene.config.camera.width, scene.config.camera.height
    print(f"fpte bench sim  (scene: robot + table + 1 object, {m.nq} qpos; camera {w}x{h})")
    print(f"  machine: {machine_line()}")
    print(f"  mj_step (full scene)         {rows['mj_step_us']:8.1f} us")
    for B in (1, 128, 1024):
        print(f"  FK B={B:<5d}                  {rows[f'fk_B{B}_ms']:8.3f} ms")
        print(f"  FK+Jacobians B={B:<5d}        {rows[f'fk_jac_B{B}_ms']:8.3f} ms")
    print(f"  point cloud (ray cast)       {rows['point_cloud_ms']:8.3f} ms")
    print(f"  BPS 1 cloud                  {rows['bps_1_ms']:8.3f} ms")
    print(f"  BPS 64 clouds                {rows['bps_64_ms']:8.3f} ms")
    write_json(args.json, with_machine(rows))
    return 0

"""What labels v3 cost in physics: the box_01 top-down grasp in 8 copies, executed with the v3
defaults, without noslip, and with v2's pushes without noslip, interleaved over 3 rounds (the
median physics time; compare ratios only, on a shared machine).

Run: ``python benchmarks/execution_cost_labels.py``.
"""

from __future__ import annotations

import numpy as np

from fpte.grasp.scripted import scripted_top_down
from fpte.robot import BatchKinematics
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig
from fpte.sim.execution import ExecutionConfig, GraspExecutor

K = 8  # copies
ROUNDS = 3


def main() -> None:
    scene = build_scene(SceneConfig(objects=(ObjectPlacement("box_01", xy=(0.62, 0.0), yaw=0.0),)))
    kin = BatchKinematics(scene.robot, scene.T_world_base)
    c = scene.new_data().xpos[scene.object_body_ids[0]].copy()
    g = scripted_top_down(kin, scene.robot.q_home, c)
    qs, th = np.repeat(g.trajectory[None], K, 0), np.repeat(g.theta_grasp[None], K, 0)
    cfgs = {
        "v3": ExecutionConfig(nthread=1),
        "v3 noslip 0": ExecutionConfig(nthread=1, noslip_iterations=0),
        "v2 pushes, noslip 0": ExecutionConfig(
            nthread=1, noslip_iterations=0, disturb_accel=5.0, disturb_step_time=0.15
        ),
    }
    executors = {k: GraspExecutor(scene, v) for k, v in cfgs.items()}
    runs: dict[str, list[tuple[float, int, int]]] = {k: [] for k in cfgs}
    for _ in range(ROUNDS):  # interleaved: the machine's speed drifts
        for k, ex in executors.items():
            r = ex.execute(qs, g.traj_dt, th)
            runs[k].append((r.physics_s, int(r.sim_steps.sum()), int(r.success.sum())))
    for k, rows in runs.items():
        a = np.array(rows, float)
        t, steps = float(np.median(a[:, 0])), int(a[0, 1])
        print(
            f"{k:22s} physics {t:.3f} s for {steps} steps: {1e6 * t / steps:.1f} us/step; "
            f"successes {int(a[0, 2])}/{K}"
        )


if __name__ == "__main__":
    main()

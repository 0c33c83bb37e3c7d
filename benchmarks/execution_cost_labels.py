"""What labels v3 cost in physics: the box_01 top-down grasp in 8 copies, executed with the v3
defaults, without noslip, and with v2's pushes without noslip, interleaved over 3 rounds (the
median physics time; compare ratios only, on a shared machine).

Run: ``python benchmarks/execution_cost_labels.py``.
"""

import dataclasses, numpy as np
from fpte.grasp.scripted import scripted_top_down
from fpte.robot import BatchKinematics
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig
from fpte.sim.execution import ExecutionConfig, GraspExecutor

scene = build_scene(SceneConfig(objects=(ObjectPlacement("box_01", xy=(0.62, 0.0), yaw=0.0),)))
kin = BatchKinematics(scene.robot, scene.T_world_base)
c = scene.new_data().xpos[scene.object_body_ids[0]].copy()
g = scripted_top_down(kin, scene.robot.q_home, c)
K = 8
qs, th = np.repeat(g.trajectory[None], K, 0), np.repeat(g.theta_grasp[None], K, 0)
cfgs = {
    "v3": ExecutionConfig(nthread=1),
    "v3 noslip 0": ExecutionConfig(nthread=1, noslip_iterations=0),
    "v2 pushes, noslip 0": ExecutionConfig(
        nthread=1, noslip_iterations=0, disturb_accel=5.0, disturb_step_time=0.15
    ),
}
exs = {k: GraspExecutor(scene, v) for k, v in cfgs.items()}
acc = {k: [] for k in cfgs}
for rnd in range(3):
    for k, ex in exs.items():
        r = ex.execute(qs, g.traj_dt, th)
        acc[k].append((r.physics_s, r.sim_steps.sum(), r.success.sum()))
for k, v in acc.items():
    v = np.array(v, float)
    print(
        f"{k:22s} physics {np.median(v[:, 0]):.3f} s for {int(v[0, 1])} steps: {1e6 * np.median(v[:, 0]) / v[0, 1]:.1f} us/step; successes {int(v[0, 2])}/{K}"
    )

"""The heuristic's proposals (table pinch on) for library v4 objects, executed straight in
without a planner: which lift.

    python scripts/pinch_straight_in.py domino_06,ring_10 [HEURISTIC_OVERRIDES_JSON] [YAW]

Each object stands at (0.62, 0) at ``YAW`` rad (default 0.3) with its library mass; 8 proposals
(seed 0) from the camera's cloud; each is approached along a straight joint line from 12 cm
above its pre-grasp (`tests/grasp/grasp_helpers.approach_trajectories`), then closed, lifted and
disturbed by `GraspExecutor` with the data engine's execution settings (labels v3). Prints per
attempt: pinch or not, whether the approach's IK converged, the label, the rise, the fingers
touching at the end (thumb last), slip, hand-table contact and the hold before the disturbance.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "grasp"))
from grasp_helpers import approach_trajectories  # noqa: E402

from fpte.grasp import HandKinematics, HeuristicConfig, propose_grasps_detailed  # noqa: E402
from fpte.robot import RobotModel  # noqa: E402
from fpte.scene.camera import DepthCamera  # noqa: E402
from fpte.scene.objects import object_library  # noqa: E402
from fpte.scene.pointcloud import object_frame_from_cloud  # noqa: E402
from fpte.scene.scene import build_scene  # noqa: E402
from fpte.scene.scene_config import ObjectPlacement, SceneConfig  # noqa: E402
from fpte.sim.execution import ExecutionConfig, GraspExecutor  # noqa: E402


def main() -> None:
    over = json.loads(sys.argv[2]) if len(sys.argv) > 2 else {}
    yaw = float(sys.argv[3]) if len(sys.argv) > 3 else 0.3
    robot = RobotModel.lbr4_allegro()
    hand = HandKinematics(robot)
    lib = object_library("new", 4)
    for name in sys.argv[1].split(","):
        spec = lib[name]
        placement = ObjectPlacement(name, xy=(0.62, 0.0), yaw=yaw)
        scene = build_scene(SceneConfig(objects=(placement,)), robot=robot, user_objects={name: spec})
        mass = float(scene.model.body_mass[scene.object_body_ids[0]])
        print(f"{name} {np.round(100 * np.asarray(spec.extents()), 1).tolist()} cm {1000 * mass:.1f} g")
        pts = DepthCamera(scene).observe(scene.new_data(), rng=np.random.default_rng(0)).points_world
        T = object_frame_from_cloud(pts)
        cfg = HeuristicConfig(n_grasps=8, seed=0, pinch_grasps=True, **over)
        p = propose_grasps_detailed(pts, T, robot, cfg, scene.table_top_z, hand=hand)
        g = p.grasps
        traj, dt, ok = approach_trajectories(scene, g.to_world(T), g.thetas_pre)
        res = GraspExecutor(scene, ExecutionConfig(nthread=1)).execute(traj, dt, g.thetas_grasp)
        fc = res.finger_contacts.astype(int) @ (1 << np.arange(4))
        for k in range(len(g)):
            print(
                f"   pinch={int(p.is_pinch[k])} ik={int(ok[k])} label={int(res.success[k])} "
                f"rise={np.nan_to_num(res.object_rise[k]):.3f} fingers={fc[k]:04b} slip={res.slip[k]:.3f} "
                f"table={int(res.hand_table_contact[k])} held={int(res.held_before_disturbance[k])}"
            )


if __name__ == "__main__":
    main()

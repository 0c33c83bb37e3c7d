"""How close each FPTE target and terminal grasp brings the hand to the observed cloud.

For the decision files that `fpte eval --save-decisions DIR` writes (one per scene), prints per
scene: the cloud's extent, the hand's clearance from the cloud at each target's pre-grasp
(`theta_p` at the target palm pose) and at each trajectory's terminal state (the smallest
distance from a hand collision sphere to a cloud point, less the sphere's radius; percentiles
10/50/90 over the K), the share of targets whose pre-grasp overlaps the cloud, and how many
trajectories reached their target.

    python scripts/hand_clearance.py DIR [--json FILE]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from fpte.robot import RobotModel
from fpte.robot.hand import HandKinematics


def clearance(
    hand: HandKinematics, tree: cKDTree, Ts_world_palm: np.ndarray, thetas: np.ndarray
) -> np.ndarray:
    """[K] the hand's clearance from the cloud (m) at palm poses [K, 4, 4] and hand joints [K, H]."""
    _, centres_palm = hand.forward(thetas)  # [K, S, 3], palm frame
    world = np.einsum("kij,ksj->ksi", Ts_world_palm[:, :3, :3], centres_palm) + Ts_world_palm[:, None, :3, 3]
    d, _ = tree.query(world.reshape(-1, 3))
    return (d.reshape(world.shape[:2]) - hand.sphere_radii[None]).min(1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", help="decision files (scene_NNNNN.npz) of `fpte eval --save-decisions`")
    ap.add_argument("--strategy", default="fpte")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    hand = HandKinematics(RobotModel.lbr4_allegro())
    rows = []
    for f in sorted(Path(a.dir).glob("scene_*.npz")):
        z = np.load(f, allow_pickle=True)
        p = f"strategy/{a.strategy}/"
        cloud = z["cloud_world"]
        tree = cKDTree(cloud)
        target = clearance(hand, tree, z[p + "target_T_world_palm"], z[p + "target_theta_pre"])
        terminal = clearance(hand, tree, z[p + "terminal_T_world_palm"], z[p + "terminal_theta_hand"])
        row = {
            "scene": f.stem,
            "cloud_extent_m": np.ptp(cloud, 0).round(3).tolist(),
            "target_clearance_m_p10_50_90": np.percentile(target, [10, 50, 90]).round(4).tolist(),
            "target_overlapping": float((target < 0).mean()),
            "terminal_clearance_m_p10_50_90": np.percentile(terminal, [10, 50, 90]).round(4).tolist(),
            "reached": int(z[p + "reached"].sum()),
            "k": int(len(target)),
        }
        rows.append(row)
        print(json.dumps(row))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()

"""What a two-fingertip pinch of the Allegro can hold, by geometry, for the library's hard families.

    python scripts/pinch_feasibility.py [--samples 200000] [--json FILE]

Prints:

- the hand's widest thumb-index opening: random hand joints within the limits, the largest
  distance along the finger direction (palm ``z``) between the index tip ahead and the thumb tip
  behind at nearly the same palm ``x`` and ``y`` (within 1 and 2 cm), tip centres; an object
  wider than that less a tip's diameter cannot be pinched across;
- per large box of library v4 (train objects, standing on the face it is built on), its
  narrower horizontal side against that opening;
- the friction a tip sphere of radius ``r`` resting on the table needs (mu > cot(alpha), alpha
  the contact normal's angle from the vertical) on a flat piece of thickness t (the contact at its
  top edge, cos(alpha) = 1 - t / r), and on a ring's round tube of radius rt
  (tan(beta), sin(beta) = (r - rt) / (r + rt), beta the normal's angle below the horizontal);
  against the fingertip pad's pair friction at the hold's 0.7x margin (0.42-0.63).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from fpte.grasp import HandKinematics, HeuristicConfig
from fpte.grasp.shape import digits, preshape
from fpte.robot import RobotModel
from fpte.scene.objects import object_library


def widest_opening(hand: HandKinematics, robot: RobotModel, samples: int, seed: int = 0) -> float:
    """The largest index-ahead-of-thumb distance (m, tip centres) over ``samples`` random hands."""
    lo, hi = (lim[robot.n_arm :] for lim in robot.joint_limits)
    thumb, fingers, _ = digits(hand, preshape(robot, HeuristicConfig()), HeuristicConfig())
    th = lo + (hi - lo) * np.random.default_rng(seed).random((samples, robot.n_hand))
    tips, _ = hand.forward(th)
    i, t = tips[:, fingers[0]], tips[:, thumb]
    opposed = (np.abs(i[:, 0] - t[:, 0]) < 0.01) & (np.abs(i[:, 1] - t[:, 1]) < 0.02)
    return float((i[:, 2] - t[:, 2])[opposed].max())


def pinch_share(family: str, max_width: float, max_height: float) -> dict[str, float]:
    """Over the family's train boxes (library v4) at most ``max_height`` tall and uniform yaws: the
    share of placements whose footprint's world-axis bounding box is at most ``max_width`` across
    (the table pinch's old rule) and whose narrowest width is (its rule now)."""
    yaw = np.linspace(0.0, np.pi / 2, 901)
    old, new, n = 0.0, 0.0, 0
    for name, spec in object_library("train", 4).items():
        if name.rsplit("_", 1)[0] != family:
            continue
        ext = np.asarray(spec.extents())
        if ext[2] > max_height:
            continue
        length, width = max(ext[:2]), min(ext[:2])
        c, s = np.abs(np.cos(yaw)), np.abs(np.sin(yaw))
        box = np.maximum(length * c + width * s, length * s + width * c)
        old += float(np.mean(box <= max_width))
        new += float(width <= max_width)
        n += 1
    return {"objects": n, "old_rule": old / max(n, 1), "narrowest_width_rule": new / max(n, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    robot = RobotModel.lbr4_allegro()
    hand = HandKinematics(robot)
    r = hand.tip_radius
    gap = widest_opening(hand, robot, a.samples)
    widest = gap - 2 * r
    print(f"widest thumb-index opening: {100 * gap:.1f} cm (tip centres), {100 * widest:.1f} cm (pads)")
    boxes = {
        n: np.asarray(s.extents())
        for n, s in object_library("train", 4).items()
        if n.rsplit("_", 1)[0] == "large_box"
    }
    narrow = np.array([min(e[0], e[1]) for e in boxes.values()])
    fits = int(np.sum(narrow <= widest))
    print(f"large boxes: {fits} of {len(narrow)} have a horizontal side <= {100 * widest:.1f} cm")
    flat = {
        f"{1000 * t:.0f} mm": float(1 / np.tan(np.arccos(1 - t / r))) for t in (0.003, 0.005, 0.008, 0.011)
    }
    tube = {}
    for rt in (0.002, 0.004, 0.006, 0.008, 0.0125):
        beta = np.arcsin(max(r - rt, 0.0) / (r + rt))
        tube[f"{1000 * rt:.0f} mm"] = float(np.tan(beta))
    print("friction needed, flat piece of thickness t:", {k: round(v, 2) for k, v in flat.items()})
    print("friction needed, ring tube of radius rt:", {k: round(v, 2) for k, v in tube.items()})
    cfg = HeuristicConfig()
    share = {f: pinch_share(f, cfg.pinch_max_width, cfg.pinch_max_height) for f in ("domino", "plate")}
    print("placements the table pinch applies to (old rule, narrowest width):", share)
    doc: dict[str, Any] = {
        "pinch_applies_share": share,
        "command": "python scripts/pinch_feasibility.py" + (f" --samples {a.samples}"),
        "tip_radius_m": r,
        "widest_opening_tip_centres_m": gap,
        "widest_opening_pads_m": widest,
        "large_boxes": {"n": len(narrow), "narrow_side_fits": fits, "narrow_side_m": sorted(narrow.tolist())},
        "mu_needed_flat_piece_by_thickness": flat,
        "mu_needed_ring_by_tube_radius": tube,
        "pad_friction_at_margin": [0.42, 0.63],
    }
    if a.json is not None:
        a.json.write_text(json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()

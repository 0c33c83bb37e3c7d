"""The evaluator's predicted success of a generator's proposals before and after
evaluator-guided refinement (`fpte.pipeline.proposers.refine_grasps`), on stored scenes.

    python benchmarks/refine_scores.py --data /work/data/v2/val --generator mdn --scenes 1 --steps 5,10,20

Prints, per step count, the mean probability before -> after, the largest palm shift and the
share of proposals improved (a measure of the evaluator's own scores, not of physics)."""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True, help="dataset directory (e.g. the val split)")
    ap.add_argument("--generator", default="mdn")
    ap.add_argument("--evaluator", default="evaluator")
    ap.add_argument("--scenes", type=int, default=1)
    ap.add_argument("--k", type=int, default=64)
    ap.add_argument("--steps", default="5,10,20")
    a = ap.parse_args()

    from fpte.data import open_dataset
    from fpte.pipeline.components import load_evaluator, load_model_spec
    from fpte.pipeline.proposers import RefineConfig, refine_grasps
    from fpte.robot import RobotModel

    gen, ev = load_model_spec(a.generator, "generator"), load_evaluator(a.evaluator)
    robot = RobotModel.lbr4_allegro()
    lo, hi = robot.joint_limits
    lim = (lo[robot.n_arm :], hi[robot.n_arm :])
    bps_all = np.asarray(open_dataset(a.data).scenes(["bps"])["bps"], dtype=np.float32)
    for steps in (int(s) for s in a.steps.split(",")):
        before, after, shift, better, secs = [], [], [], [], 0.0
        for i in range(min(a.scenes, len(bps_all))):
            g = gen.propose(bps_all[i], a.k, seed=i, hand_limits=lim)  # type: ignore[attr-defined]
            t0 = time.perf_counter()
            r, x, y = refine_grasps(ev, bps_all[i], g, lim, RefineConfig(steps=steps))
            secs += time.perf_counter() - t0
            before.append(1 / (1 + np.exp(-x)))
            after.append(1 / (1 + np.exp(-y)))
            shift.append(np.linalg.norm(r.Ts_object_hand[:, :3, 3] - g.Ts_object_hand[:, :3, 3], axis=1))
            better.append(y > x)
        b, f = np.concatenate(before), np.concatenate(after)
        print(
            f"steps {steps}: mean p {b.mean():.3f} -> {f.mean():.3f}, max shift "
            f"{np.concatenate(shift).max() * 100:.2f} cm, improved {np.concatenate(better).mean():.2f}, "
            f"{1e3 * secs / max(1, len(before)):.0f} ms per scene"
        )


if __name__ == "__main__":
    main()

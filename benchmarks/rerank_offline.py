"""Other rankings of the same executed candidates (`benchmarks/ranking_headroom.py`): each rule
re-scores a scene's top N collision-free candidates and picks one; its outcome is that
candidate's physics label, already known. No new physics.

    python benchmarks/rerank_offline.py DIR [DIR ...] --perturb 32

Rules: ``raw`` (FPTE's choice), ``smooth-mean`` / ``smooth-q25`` (the evaluator's mean / lower
quartile over grasps perturbed by ``--pos-mm`` / ``--rot-deg`` / ``--joint-rad``), ``cloud-tta``
(the mean over BPS of clouds with ``--jitter-mm`` jitter and 20 % point dropout, where the
run stored its clouds), ``stop-short`` (the score less ``--lam`` per cm of terminal
error) and, for each file of ``--evaluators``, that evaluator's own scores (a candidate
evaluator compared on the same candidates). Prints each rule's successes of the scenes with a
candidate, and McNemar's exact test against ``raw``."""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np


def perturbed_scores(ev: Any, bps: np.ndarray, vec: np.ndarray, n: int, a: Any, rng: Any) -> np.ndarray:
    """[N, n] evaluator scores of n perturbed copies of each grasp vector [N, D]."""
    from scipy.spatial.transform import Rotation

    from fpte.grasp import Grasps

    h = (vec.shape[1] - 9) // 2
    base = Grasps.from_vector(vec.astype(np.float64), h)
    N = len(vec)
    Ts = np.repeat(base.Ts_object_hand, n, axis=0).copy()
    Ts[:, :3, 3] += rng.normal(0, a.pos_mm / 1000, (N * n, 3))
    dR = Rotation.from_rotvec(rng.normal(0, np.deg2rad(a.rot_deg), (N * n, 3))).as_matrix()
    Ts[:, :3, :3] = Ts[:, :3, :3] @ dR
    tp = np.repeat(base.thetas_pre, n, axis=0) + rng.normal(0, a.joint_rad, (N * n, h))
    tg = np.repeat(base.thetas_grasp, n, axis=0) + rng.normal(0, a.joint_rad, (N * n, h))
    return ev.score(bps, Grasps.create(Ts, tp, tg)).reshape(N, n)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dirs", nargs="+")
    ap.add_argument("--top", type=int, default=32, help="candidates a rule may choose among")
    ap.add_argument("--perturb", type=int, default=32)
    ap.add_argument("--pos-mm", type=float, default=3.0)
    ap.add_argument("--rot-deg", type=float, default=3.0)
    ap.add_argument("--joint-rad", type=float, default=0.03)
    ap.add_argument("--jitter-mm", type=float, default=2.0)
    ap.add_argument("--lam", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--evaluators", default="", help="comma-separated evaluator files: each a rule"
    )
    a = ap.parse_args()

    import torch

    from fpte.bps import BasisPointSet, BpsConfig
    from fpte.experiments.evaluate import mcnemar_exact
    from fpte.grasp import Grasps
    from fpte.pipeline.components import load_evaluator

    torch.set_num_threads(2)
    ev = load_evaluator("evaluator")
    others = {f"evaluator:{e}": load_evaluator(e) for e in a.evaluators.split(",") if e}
    basis = BasisPointSet.from_config(BpsConfig())
    rng = np.random.default_rng(a.seed)
    picks: dict[str, list[bool]] = {}
    for d in a.dirs:
        z = np.load(f"{d}/candidates.npz")
        bps_of = {int(s): i for i, s in enumerate(z["bps_scene"])}
        has_points = "points" in z.files
        for s in np.unique(z["scene"]):
            m = np.flatnonzero(z["scene"] == s)[: a.top]
            y, sc = z["success"][m], z["score"][m]
            bps = z["bps"][bps_of[int(s)]]
            vec = z["evaluated"][m]
            rules: dict[str, np.ndarray] = {"raw": sc}
            ps = perturbed_scores(ev, bps, vec, a.perturb, a, rng)
            rules["smooth-mean"] = ps.mean(axis=1)
            rules["smooth-q25"] = np.quantile(ps, 0.25, axis=1)
            rules["raw+smooth"] = 0.5 * (sc + ps.mean(axis=1))
            err_cm = np.where(z["reached"][m], 0.0, z["pos_err"][m] * 100)
            rules["stop-short"] = sc - a.lam * err_cm
            if has_points:
                pts = z["points"][bps_of[int(s)]]
                g = Grasps.from_vector(vec.astype(np.float64), (vec.shape[1] - 9) // 2)
                tta = []
                for _ in range(8):
                    keep = rng.random(len(pts)) > 0.2
                    p = pts[keep] + rng.normal(0, a.jitter_mm / 1000, (int(keep.sum()), 3))
                    tta.append(ev.score(basis.encode(p.astype(np.float32)), g))
                rules["cloud-tta"] = np.mean(tta, axis=0)
            g_eval = Grasps.from_vector(vec.astype(np.float64), (vec.shape[1] - 9) // 2)
            for name, other in others.items():
                rules[name] = other.score(bps, g_eval)
            for name, v in rules.items():
                picks.setdefault(name, []).append(bool(y[int(np.argmax(v))]))
            picks.setdefault("oracle", []).append(bool(y.any()))
    raw = np.array(picks["raw"])
    out = {}
    for name, v in picks.items():
        arr = np.array(v)
        b, c = int((arr & ~raw).sum()), int((~arr & raw).sum())
        out[name] = {"success": int(arr.sum()), "of": len(arr), "gains": b, "losses": c,
                     "p": round(mcnemar_exact(b, c), 3)}  # fmt: skip
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

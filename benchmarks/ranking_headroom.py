"""How much a better ranking of FPTE's candidates could lift: per scene, FPTE's decision as
`fpte eval` makes it (same scenes, cameras, seeds and shipped models), then the N best-scored
collision-free trajectories all executed in physics in one batch.

    python benchmarks/ranking_headroom.py --objects val --scenes 100 --top 32 --workers 2 --out DIR

Prints the success of the rank-1 candidate (FPTE's choice), of the best of the top n (an
oracle: some of the N lifts), and the success by score bucket. ``DIR/candidates.npz`` keeps, per
executed candidate, its scene, rank, score, reached flag, terminal errors, grasp vector and
label, and per scene its BPS, so that other rankings of the same candidates can be measured
offline (a re-ranking that picks among the top N has a known outcome).
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

_RUNNER: Any = None
# per executed candidate, best-scored first (besides its scene, rank and whether FPTE chose it)
CANDIDATE_FIELDS = (
    "score", "reached", "pos_err", "rot_err", "evaluated", "target", "success", "diverged", "room",
    "object_rise", "held", "obstacle_contact", "unintended", "fingers",
)  # fmt: skip


def _make_runner(cfg: Any, user_objects: Any, names: list[str], top: int) -> Any:
    from fpte.experiments.evaluate import SceneRunner
    from fpte.pipeline.fpte_strategy import FpteStrategy

    class Keep(FpteStrategy):
        """FPTE that keeps its last plan and proposals."""

        name = "fpte"

        def _choose(self, none: Any, eligible: np.ndarray, plan: Any, grasps: Any, prefer: Any = None) -> Any:
            self.last = (plan, grasps)
            return super()._choose(none, eligible, plan, grasps, prefer)

    r = SceneRunner(cfg, user_objects, names)
    st = r.strategies[0]
    st.__class__ = Keep
    st.config = replace(st.config, check_paths="all")
    r.top = top
    return r


def _init(cfg: Any, user_objects: Any, names: list[str], top: int) -> None:
    global _RUNNER
    _RUNNER = _make_runner(cfg, user_objects, names, top)


def _scene(i: int) -> dict[str, Any] | None:
    from fpte.data.generate import scene_seed
    from fpte.errors import FpteError, StartStateError
    from fpte.experiments.evaluate import episode_camera
    from fpte.pipeline.observation import observe_world
    from fpte.scene.scene import build_scene
    from fpte.sim.execution import ExecutionConfig, GraspExecutor

    r = _RUNNER
    st = r.strategies[0]
    name = r.names[i % len(r.names)]
    rng = np.random.default_rng(scene_seed(r.cfg.seed, i))
    seed = int(rng.integers(2**31))
    try:
        for redraw in range(5):
            scene = build_scene(
                r.cfg.environment.scene_config(r.names, name, seed),
                robot=r.robot,
                user_objects=r.user_objects,
            )
            try:
                obs, world = observe_world(
                    scene, scene.new_data(), r.basis, n_points=r.cfg.n_cloud_points,
                    rng=np.random.default_rng(seed), noise=episode_camera(seed, r.cfg.camera),
                )  # fmt: skip
                d = st.decide(obs, world, scene.start, scene.T_world_base, seed=seed)
                break
            except StartStateError:
                if redraw == 4:
                    raise
                seed = int(rng.integers(2**31))
    except FpteError as exc:
        return {"scene": i, "object": name, "error": f"{type(exc).__name__}: {exc}"}
    plan, grasps = st.last
    scores = np.nan_to_num(d.scores, nan=-np.inf)
    free = np.flatnonzero(plan.collision_free)
    order = free[np.argsort(-scores[free], kind="stable")][: r.top]
    out: dict[str, Any] = {
        "scene": i, "object": name, "bps": obs.bps.astype(np.float32), "n_free": len(free),
        "points": obs.cloud_object.astype(np.float32),
    }  # fmt: skip
    if len(order) == 0:
        return out
    ex = GraspExecutor(scene, ExecutionConfig(nthread=1))
    res = ex.execute(plan.trajectories[order], plan.dt, grasps.thetas_grasp[order])
    room = np.full(len(order), np.inf)
    if len(scene.obstacle_geoms):  # the lift's room under the boards, from what the decision knows
        from fpte.robot.kinematics import BatchKinematics
        from fpte.robot.numba_kinematics import PackedTree
        from fpte.sim.overhead import lift_room, world_boxes

        e = ExecutionConfig()
        q = plan.q_terminal[order].copy()
        q[:, r.robot.n_arm :] = grasps.thetas_grasp[order]
        pts = obs.points_world
        room = lift_room(
            r.robot, q, world_boxes(scene, np.asarray(scene.obstacle_geoms)), (pts.min(0), pts.max(0)),
            e.lift_height, int(round(e.lift_time / e.control_dt)), e.lift_damping, e.lift_clearance,
            PackedTree.from_robot(r.robot, scene.T_world_base).palm_jacobian,
            BatchKinematics(r.robot, scene.T_world_base),
        )  # fmt: skip
    out.update(
        index=order,
        score=scores[order],
        reached=plan.reached[order],
        pos_err=plan.position_error[order],
        rot_err=plan.rotation_error_deg[order].max(axis=1),
        evaluated=d.evaluated.to_vector()[order].astype(np.float32),
        target=grasps.to_vector()[order].astype(np.float32),
        success=res.success,
        diverged=res.diverged,
        room=room,
        object_rise=np.nan_to_num(res.object_rise, nan=0.0),
        held=res.held_before_disturbance,
        obstacle_contact=res.robot_obstacle_contact,
        unintended=res.unintended_contact,
        fingers=res.finger_contacts.sum(axis=1),
        chosen=d.index,
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", default="val")
    ap.add_argument("--scenes", type=int, default=100)
    ap.add_argument("--top", type=int, default=32)
    ap.add_argument("--k", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--environment", default="table", help="e.g. table:0.9, shelf:0.32x0.38, clutter:4")
    ap.add_argument("--evaluator", default="evaluator", help="shipped name or .safetensors")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()

    from fpte.experiments.evaluate import EvalConfig, resolve_objects, target_order
    from fpte.experiments.machine import machine_line

    kw: dict[str, Any] = {} if a.k is None else {"k": a.k}
    from fpte.scene.environment import Environment

    kw["environment"] = Environment.parse(a.environment)
    cfg = EvalConfig(
        objects=a.objects, n_scenes=a.scenes, strategies=("fpte",), seed=a.seed, evaluator=a.evaluator, **kw
    )
    names, user = resolve_objects(a.objects)
    if user is not None:
        names = target_order(names, a.seed)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.workers, initializer=_init, initargs=(cfg, user, names, a.top)) as pool:
        rows = [x for x in pool.map(_scene, range(a.scenes)) if x is not None]
    wall = time.perf_counter() - t0
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cat: dict[str, list[Any]] = {k: [] for k in ("scene", "rank", "chosen", *CANDIDATE_FIELDS)}
    for r in rows:
        if "success" not in r:
            continue
        n = len(r["index"])
        cat["scene"].append(np.full(n, r["scene"]))
        cat["rank"].append(np.arange(n))
        cat["chosen"].append(r["index"] == r["chosen"])
        for k in CANDIDATE_FIELDS:
            cat[k].append(r[k])
    arrays = {k: np.concatenate(v) for k, v in cat.items() if v}
    bps_scenes = [r["scene"] for r in rows if "bps" in r]
    np.savez_compressed(
        out / "candidates.npz",
        **arrays,
        bps_scene=np.array(bps_scenes),
        bps=np.stack([r["bps"] for r in rows if "bps" in r]),
        points=np.stack([r["points"] for r in rows if "bps" in r]),
        objects=np.array([r["object"] for r in rows if "bps" in r]),
    )
    n_scenes = a.scenes
    by_scene = {r["scene"]: r for r in rows}
    executed = [r for r in rows if "success" in r]
    top1 = sum(bool(r.get("success", [False])[0]) for r in rows if "success" in r)
    summary: dict[str, Any] = {
        "machine": machine_line(), "objects": a.objects, "scenes": n_scenes, "top": a.top, "k": cfg.k,
        "environment": a.environment, "evaluator": a.evaluator,
        "wall_s": round(wall, 1), "errors": [r["error"] for r in rows if "error" in r],
        "rank1_success": top1,
        # FPTE's own choice (under a board it may prefer a lower rank with room to lift)
        "chosen_success": sum(bool(np.any(r["success"][r["index"] == r["chosen"]])) for r in executed),
    }  # fmt: skip
    for n in (1, 2, 4, 8, 16, 32, 64):
        if n > a.top:
            break
        summary[f"oracle@{n}"] = sum(
            bool(np.any(r["success"][:n])) for r in by_scene.values() if "success" in r
        )
    if arrays:
        s, y = arrays["score"], arrays["success"]
        buckets = {}
        for lo, hi in ((0, 0.5), (0.5, 0.9), (0.9, 0.99), (0.99, 1.01)):
            m = (s >= lo) & (s < hi)
            buckets[f"{lo}-{min(hi, 1.0)}"] = [
                int(m.sum()),
                round(float(y[m].mean()), 3) if m.any() else None,
            ]
        summary["success_by_score"] = buckets
        summary["candidate_success_rate"] = round(float(y.mean()), 3)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()

"""Where one fabrics step's time goes, on `fpte bench decision`'s problem (a seeded train object,
the default generator's K proposals as targets): the plan's copy steps and when copies come to
rest; one thread's time per state of the whole step (`_accel`) and of its world-distance part
with and without the object, over the states the rollout visited; and the rollout's time per copy
step with the brake leaf's range cut (another behaviour: shown for the cost of the leaves only).

    python benchmarks/fabrics_step_profile.py [--seed 0] [--k 128] [--object NAME] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numba
import numpy as np
import torch
from numba import njit

from fpte._defaults import DEFAULT_GENERATOR
from fpte.bps import BasisPointSet, BpsConfig
from fpte.models.pretrained import load_pretrained
from fpte.pipeline import FpteStrategy, GeneratorProposer, StrategyConfig
from fpte.pipeline.observation import observation_from_cloud
from fpte.planning.collision import SelfPairs
from fpte.planning.collision.cpu import PackedWorld, body_centers, body_near_world, sphere_world
from fpte.planning.fabrics import FabricsPlanner
from fpte.planning.fabrics import cpu as ff
from fpte.planning.world_model import WorldModel
from fpte.robot.numba_kinematics import body_frames, sphere_centers
from fpte.scene.camera import DepthCamera
from fpte.scene.objects import list_objects
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig


@njit
def _loop_accel(qs, qds, kidx, tps, tRs, ths, args):  # type: ignore[no-untyped-def]
    J = qs.shape[1]
    nb, S, nbox = args[1].shape[0], args[13].shape[0], args[16].shape[0]
    R, p, x = np.empty((nb, 3, 3)), np.empty((nb, 3)), np.empty((S, 3))
    ax_w, p_w, a_x_p = np.zeros((J, 3)), np.zeros((J, 3)), np.empty((J, 3))
    M, f, row, cols = np.empty((J, J)), np.empty(J), np.zeros(J), np.empty(J, dtype=np.int64)
    L, qdd, palm = np.zeros((J, J)), np.empty(J), np.zeros((4, 4))
    box_ok, cb = np.zeros(max(nbox, 1), dtype=np.bool_), np.zeros((nb, 3))
    Rerr, att, Jp, dws = np.empty((3, 3)), np.empty(6), np.empty((6, J)), np.empty(S)
    clr = np.empty(4)
    acc = 0.0
    for i in range(qs.shape[0]):
        k = kidx[i]
        acc += ff._accel(
            qs[i], qds[i], tps[k], tRs[k], ths[k], *args,
            R, p, x, ax_w, p_w, a_x_p, M, f, row, cols, L, qdd, palm, box_ok, cb, Rerr, att, Jp, dws, clr,
        )  # fmt: skip
    return acc


@njit
def _loop_world(qs, tree, world, reach, margin, use_obj):  # type: ignore[no-untyped-def]
    parent, R_local, p_local, joint_col, q0, axis, anchor = tree[:7]
    sphere_body, sphere_local, sphere_radius = tree[12], tree[13], tree[14]
    box_c, box_R, box_h, obj_c, obj_r, obj_bc, obj_br, obj_checked, obj_equal, grid_f, grid_i = world[:11]
    body_center, body_radius, body_sph_start, body_sph = world[11:15]
    nb, S, nbox = parent.shape[0], sphere_body.shape[0], box_c.shape[0]
    R, p, x = np.empty((nb, 3, 3)), np.empty((nb, 3)), np.empty((S, 3))
    box_ok, cb = np.zeros(max(nbox, 1), dtype=np.bool_), np.zeros((nb, 3))
    acc = 0.0
    for i in range(qs.shape[0]):
        body_frames(qs[i], parent, R_local, p_local, joint_col, q0, axis, anchor, R, p)
        sphere_centers(R, p, sphere_body, sphere_local, x)
        body_centers(R, p, body_center, body_radius, cb)
        for b in range(nb):
            if body_radius[b] < 0:
                continue
            near_box, near_obj = body_near_world(
                cb[b, 0], cb[b, 1], cb[b, 2], body_radius[b], box_c, box_R, box_h, obj_bc, obj_br,
                obj_c.shape[0], reach + margin, box_ok, grid_f, grid_i,
            )  # fmt: skip
            if not (near_box or near_obj):
                continue
            for kk in range(body_sph_start[b], body_sph_start[b + 1]):
                s = body_sph[kk]
                d, _, _, _ = sphere_world(
                    x[s, 0], x[s, 1], x[s, 2], sphere_radius[s], obj_checked[s], box_c, box_R, box_h, box_ok,
                    obj_c, obj_r, obj_bc, obj_br, near_obj and use_obj, reach, obj_equal, grid_f, grid_i,
                )  # fmt: skip
                acc += d
    return acc


def _per_state(fn, n: int, repeat: int = 3) -> float:  # type: ignore[no-untyped-def]
    fn()
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return 1e6 * best / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--k", type=int, default=128)
    ap.add_argument("--object", default=None)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    rng = np.random.default_rng(a.seed)
    names = list_objects("train")
    name = a.object or names[int(rng.integers(len(names)))]
    scene = build_scene(SceneConfig(objects=(ObjectPlacement(name),), seed=a.seed))
    robot = scene.robot
    cloud = DepthCamera(scene).observe(scene.new_data(), n_points=1024, rng=np.random.default_rng(a.seed))
    obs = observation_from_cloud(
        cloud.points_world, BasisPointSet.from_config(BpsConfig()), float(scene.table_top_z)
    )
    world = WorldModel.from_scene(scene, include_objects=False).with_object_cloud(obs.points_world)
    prop = GeneratorProposer(load_pretrained(DEFAULT_GENERATOR), robot)  # type: ignore[arg-type]
    st = FpteStrategy(
        prop, load_pretrained("evaluator"), robot, StrategyConfig(k=a.k, planner="fabrics", seed=a.seed)
    )  # type: ignore[arg-type]
    targets = st.targets(obs, prop.propose(obs, a.k, a.seed))
    pl = st.planner_for(scene.T_world_base)
    assert isinstance(pl, FabricsPlanner) and pl.backend == "cpu"
    seen: dict[str, object] = {}
    import fpte.planning.fabrics.planner as fp

    rollout = fp.rollout_cpu

    def spy(core, c, q, t, checker, vias=None):  # type: ignore[no-untyped-def]
        seen["checker"] = checker
        out = rollout(core, c, q, t, checker, vias)
        seen["states"] = out[0]
        return out

    fp.rollout_cpu = spy  # type: ignore[assignment]
    res = pl.plan(robot.q_home, targets, world)
    fp.rollout_cpu = rollout  # type: ignore[assignment]
    traj = seen["states"]
    assert isinstance(traj, np.ndarray)
    moved = np.abs(np.diff(traj, axis=1)).max(axis=2) > 0
    ends = np.array([int(np.flatnonzero(m).max()) + 1 if m.any() else 0 for m in moved])
    c, checker = pl.config, seen["checker"]
    tree = pl.core.packed
    pw = PackedWorld.from_checker(
        checker, tree, SelfPairs.from_checker(checker, torch.float64, torch.device("cpu"))
    )
    cfg = ff.config_vector(c, reach=c.distance_reach, margin=checker.margin)  # type: ignore[attr-defined]
    K, T1, J = traj.shape
    qs = traj[:, 1:-1].reshape(-1, J)
    qds = ((traj[:, 2:] - traj[:, :-2]) / (2 * c.dt)).reshape(-1, J)
    keep = np.abs(qds).max(1) > 1e-9
    qs, qds = np.ascontiguousarray(qs[keep]), np.ascontiguousarray(qds[keep])
    kidx = np.repeat(np.arange(K), T1 - 2)[keep]
    A = robot.n_arm
    lo, hi = robot.joint_limits
    T = targets.Ts_world_palm
    tps, tRs = np.ascontiguousarray(T[:, :3, 3]), np.ascontiguousarray(T[:, :3, :3])
    ths = np.ascontiguousarray(np.clip(targets.thetas_pre, lo[A:], hi[A:]))
    reg = np.where(np.arange(J) < A, c.posture_metric, 1.0)
    task_w = np.array([1.0, 1.0, 1.0] + [c.rotation_weight] * 3)
    args = (
        robot.q_home.astype(np.float64), *tree.kernel_args, *pw.kernel_args,
        lo.astype(float), hi.astype(float), robot.velocity_limits * c.velocity_scale, reg, task_w, A, cfg,
    )  # fmt: skip
    numba.set_num_threads(1)
    n = len(qs)
    step_us = _per_state(lambda: _loop_accel(qs, qds, kidx, tps, tRs, ths, args), n)
    world_args = (tree.kernel_args, pw.kernel_args, cfg[ff.C_REACH], cfg[ff.C_MARGIN])
    world_us = _per_state(lambda: _loop_world(qs, *world_args, True), n)
    boxes_us = _per_state(lambda: _loop_world(qs, *world_args, False), n)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    variants = {}
    for label, over in (("default", {}), ("brake_range 0.02", {"brake_range": 0.02})):
        p2 = FabricsPlanner(robot, pl.T_world_base, pl.threshold, replace(c, **over), pl.world_margin)
        p2.plan(robot.q_home, targets, world)
        t = min(
            (p2.plan(robot.q_home, targets, world).timings for _ in range(3)), key=lambda t: t["rollout_s"]
        )
        variants[label] = {
            "rollout_s": t["rollout_s"],
            "copy_steps": t["copy_steps"],
            "us_per_copy_step": 1e6 * t["rollout_s"] / t["copy_steps"],
        }
    out = {
        "object": name,
        "k": a.k,
        "object_spheres": world.n_object_spheres,
        "copy_steps": int(res.timings["copy_steps"]),
        "end_step_quartiles": [float(v) for v in np.percentile(ends, [25, 50, 75])],
        "max_steps": int(T1 - 1),
        "one_thread_us_per_state": {
            "step": step_us,
            "world_distances": world_us,
            "world_distances_without_object": boxes_us,
        },
        "rollout_variants": variants,
    }
    print(json.dumps(out, indent=1))
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

"""`fpte bench datagen`: attempts/s per core beside the MuJoCo-step bound, 1 and 2 workers."""

from __future__ import annotations

import argparse
import tempfile
import time
from typing import Any

import numpy as np

from fpte.cli._common import write_json
from fpte.experiments.machine import with_machine


def add_parser(bsub: argparse._SubParsersAction) -> None:
    p = bsub.add_parser("datagen", help="data-generation throughput vs the mj_step bound")
    p.add_argument("--scenes", type=int, default=6, help="scenes per worker in each run")
    p.add_argument("--grasps-per-scene", type=int, default=32)
    p.add_argument("--planner", default="fabrics")
    p.add_argument("--workers", default="1,2", help="worker counts to compare")
    p.add_argument(
        "--steady-scenes",
        type=int,
        default=6,
        help="scenes each worker runs in the steady-state comparison (0 skips it)",
    )
    p.add_argument(
        "--steady-rounds",
        type=int,
        default=3,
        help="alternating rounds of the steady-state comparison (its ratio is their median)",
    )
    p.add_argument("--json", default=None)
    p.set_defaults(func=run)


def _steady_worker(cfg: Any, scene_ids: list[int], barrier: Any, queue: Any) -> None:
    """One worker of the steady-state run: build, warm up on a scene of its own, wait for the
    others, then time the given scenes."""
    from fpte.data.generate import SceneGenerator

    gen = SceneGenerator(cfg)
    gen.run(cfg.n_scenes - 1)  # warm-up, not timed, not one of the timed scenes
    barrier.wait()
    t = time.perf_counter()
    attempts = 0
    physics_s = 0.0
    for i in scene_ids:
        _, att, tm = gen.run(i)
        attempts += len(att)
        physics_s += tm.get("physics_s", 0.0)
    queue.put((time.perf_counter() - t, attempts, physics_s))


def _steady_rate(cfg: Any, workers: int, n_scenes: int) -> dict[str, Any]:
    """Attempts/s of ``workers`` processes side by side, each past its start-up and warm-up and
    each running the same ``n_scenes`` scenes, so that the 1 -> 2 ratio measures only what
    running together costs (a data job of hours pays the start-up once; this bench's short job
    rows pay it on every run)."""
    import multiprocessing as mp

    ctx = mp.get_context("forkserver")
    barrier = ctx.Barrier(workers)
    queue = ctx.Queue()
    ids = list(range(n_scenes))
    procs = [ctx.Process(target=_steady_worker, args=(cfg, ids, barrier, queue)) for _ in range(workers)]
    for pr in procs:
        pr.start()
    results = [queue.get(timeout=1800) for _ in procs]
    for pr in procs:
        pr.join()
    wall = max(r[0] for r in results)
    attempts = sum(r[1] for r in results)
    return {
        "workers": workers,
        "scenes_per_worker": n_scenes,
        "attempts": attempts,
        "wall_s": wall,
        "attempts_per_s": attempts / wall,
        "attempts_per_s_per_core": attempts / wall / workers,
        "physics_s_per_worker": [r[2] for r in results],
        "wall_s_per_worker": [r[0] for r in results],
    }


def _mj_step_us(n: int = 3000) -> float:
    import mujoco

    from fpte.scene.scene import build_scene
    from fpte.scene.scene_config import SceneConfig

    scene = build_scene(SceneConfig())
    d = scene.new_data()
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(scene.model, d)
        best = min(best, (time.perf_counter() - t) / n)
    return float(best * 1e6)


def run(args: argparse.Namespace) -> int:
    from fpte.data.generate import GenerationConfig, run_job

    step_us = _mj_step_us()
    rows: list[dict[str, Any]] = []
    print(
        f"fpte bench datagen: planner {args.planner}, {args.scenes} scenes per worker, "
        f"{args.grasps_per_scene} grasps each"
    )
    print(f"  mj_step (full scene, one core): {step_us:.1f} us")
    counts = [int(x) for x in args.workers.split(",")]
    for w in counts:
        cfg = GenerationConfig(
            n_scenes=args.scenes * w,
            grasps_per_scene=args.grasps_per_scene,
            planner=args.planner,
            seed=123,
        )
        with tempfile.TemporaryDirectory() as tmp:
            rep = run_job(cfg, tmp, workers=w, progress=False)
        steps = rep.timings.get("sim_steps", 0.0)
        steps_per_attempt = steps / max(rep.attempts, 1)
        bound_per_core = 1e6 / (step_us * steps_per_attempt) if steps_per_attempt else float("nan")
        per_core = rep.attempts_per_s / w
        # what the attempts' own steps cost (contacts make them dearer than the idle scene's)
        physics_s = rep.timings.get("physics_s", 0.0)
        step_us_attempts = 1e6 * physics_s / steps if steps else float("nan")
        busy_s = sum(v for k, v in rep.timings.items() if k.endswith("_s") and k != "physics_s")
        row: dict[str, Any] = {
            "workers": w,
            "attempts": rep.attempts,
            "wall_s": rep.wall_s,
            "attempts_per_s": rep.attempts_per_s,
            "attempts_per_s_per_core": per_core,
            "steps_per_attempt": steps_per_attempt,
            "mj_step_us": step_us,
            "mj_step_bound_attempts_per_s_per_core": bound_per_core,
            "fraction_of_bound": per_core / bound_per_core,
            "mj_step_us_in_attempts": step_us_attempts,
            "fraction_of_bound_at_attempt_step_cost": per_core * steps_per_attempt * step_us_attempts / 1e6,
            "physics_share_of_scene_time": physics_s / busy_s if busy_s else float("nan"),
            "positive_rate": rep.positive_rate,
            "time_split_s": {k: v for k, v in rep.timings.items() if k.endswith("_s")},
        }
        rows.append(row)
        print(
            f"  workers={w}: {rep.attempts_per_s:.2f} attempts/s ({per_core:.2f} per core); bound "
            f"{bound_per_core:.2f} per core ({steps_per_attempt:.0f} steps/attempt) -> "
            f"{100 * row['fraction_of_bound']:.0f}% of the bound; positives {100 * rep.positive_rate:.1f}%"
        )
        print(
            f"    the attempts' own steps cost {step_us_attempts:.1f} us each: "
            f"{100 * row['fraction_of_bound_at_attempt_step_cost']:.0f}% of that bound; physics is "
            f"{100 * row['physics_share_of_scene_time']:.0f}% of the scenes' time"
        )
        split = ", ".join(f"{k[:-2]} {v:.1f}" for k, v in row["time_split_s"].items())
        print(f"    time per stage (s, all scenes; physics is part of execute): {split}")
    if len(rows) >= 2:
        print(
            f"  scaling {rows[0]['workers']} -> {rows[-1]['workers']} workers: "
            f"{rows[-1]['attempts_per_s'] / rows[0]['attempts_per_s']:.2f}x"
        )
    steady: list[dict[str, Any]] = []
    ratios: list[float] = []
    if args.steady_scenes > 0:
        cfg = GenerationConfig(
            n_scenes=args.steady_scenes + 1,
            grasps_per_scene=args.grasps_per_scene,
            planner=args.planner,
            seed=123,
        )
        for rnd in range(max(args.steady_rounds, 1)):  # alternating, as this VM's speed drifts
            this = [_steady_rate(cfg, w, args.steady_scenes) | {"round": rnd} for w in counts]
            steady += this
            if len(this) >= 2:
                ratios.append(this[-1]["attempts_per_s"] / this[0]["attempts_per_s"])
        print(
            f"  steady state (each worker past its start-up and a warm-up scene, all running the same "
            f"{args.steady_scenes} scenes side by side; {max(args.steady_rounds, 1)} alternating rounds):"
        )
        for w in counts:
            rates = [r["attempts_per_s"] for r in steady if r["workers"] == w]
            print(
                f"    workers={w}: {float(np.median(rates)):.2f} attempts/s median "
                f"({float(np.median(rates)) / w:.2f} per core; "
                f"rounds: {', '.join(f'{x:.2f}' for x in rates)})"
            )
        if ratios:
            print(
                f"    scaling {counts[0]} -> {counts[-1]} workers: {float(np.median(ratios)):.2f}x median "
                f"(rounds: {', '.join(f'{x:.2f}' for x in ratios)})"
            )
    write_json(
        args.json,
        with_machine(
            {
                "rows": rows,
                "steady": steady,
                "steady_scaling_median": float(np.median(ratios)) if ratios else None,
            }
        ),
    )
    return 0

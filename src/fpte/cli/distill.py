"""`fpte models distill`: a diffusion generator distilled into a few-step sampler.

Observations (no labels): ``--observations`` seeded scenes of ``--objects`` (a built-in set,
default ``train``, or a directory of meshes) on the evaluation's table, one depth-camera cloud
each, BPS-encoded. The student (`fpte.models.distill`) is written as a model file whose card
keeps the teacher's and adds how it was distilled.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np


def add_distill_parser(msub: argparse._SubParsersAction) -> None:
    d = msub.add_parser("distill", help="distil a diffusion generator into a few-step sampler")
    d.add_argument("teacher", help="diffusion model file, or the name of a shipped model")
    d.add_argument("--out", required=True, help="student model file (.safetensors)")
    d.add_argument("--objects", default="train", help="object set or mesh directory to observe")
    d.add_argument("--observations", type=int, default=512, help="scenes observed")
    d.add_argument(
        "--environments",
        default="",
        metavar="LIST",
        help="comma-separated environments the scenes cycle through (table, table:H, shelf:NAME; "
        "default: the plain table), as `fpte datagen --environments`",
    )
    d.add_argument("--student-steps", type=int, default=8)
    d.add_argument("--passes", type=int, default=8, help="rounds of fresh teacher chains")
    d.add_argument("--steps-per-pass", type=int, default=500, help="optimizer steps per round")
    d.add_argument("--lr", type=float, default=1e-4)
    d.add_argument("--seed", type=int, default=0)
    d.set_defaults(func=run_distill)


def observe_objects(
    objects: str, n: int, seed: int, workers: int = 1, environments: tuple[str, ...] = ()
) -> np.ndarray:
    """[n, P] float32 BPS of n seeded scenes cycling over ``objects`` (set or mesh directory),
    scene i in ``environments[i % len]`` (`fpte.scene.environment.Environment` names; empty: the
    plain table); with ``workers`` > 1 the scenes are split into contiguous ranges, one process
    each (the same rows as one process)."""
    if workers <= 1 or n < 2 * workers:
        return _observe_range(objects, 0, n, seed, environments)
    from concurrent.futures import ProcessPoolExecutor

    bounds = np.linspace(0, n, workers + 1).astype(int)
    with ProcessPoolExecutor(workers) as pool:
        w = workers
        lo, hi = bounds[:-1], bounds[1:]
        parts = pool.map(_observe_range, [objects] * w, lo, hi, [seed] * w, [environments] * w)
        return np.concatenate(list(parts))


def _observe_range(
    objects: str, start: int, stop: int, seed: int, environments: tuple[str, ...] = ()
) -> np.ndarray:
    """Rows ``start:stop`` of `observe_objects`."""
    from fpte.bps import BasisPointSet, BpsConfig
    from fpte.data.generate import scene_seed
    from fpte.errors import SceneError
    from fpte.experiments.evaluate import resolve_objects
    from fpte.pipeline.observation import observe_scene
    from fpte.robot import RobotModel
    from fpte.scene.environment import Environment
    from fpte.scene.scene import build_scene

    names, user = resolve_objects(objects)
    robot = RobotModel.lbr4_allegro()
    basis = BasisPointSet.from_config(BpsConfig())
    envs = [Environment.parse(e) for e in environments] or [Environment()]
    out = []
    for i in range(int(start), int(stop)):
        env = envs[i % len(envs)]
        rng = np.random.default_rng(scene_seed(seed, i))
        for attempt in range(_SCENE_DRAWS):
            # an object that does not come to rest where placed (a large box that rolls) is
            # placed again from the same generator, as the data engine does: a function of i
            s = int(rng.integers(2**31))
            try:
                scene = build_scene(
                    env.scene_config(names, names[i % len(names)], s), robot=robot, user_objects=user
                )
                break
            except SceneError:
                if attempt == _SCENE_DRAWS - 1:
                    raise
        out.append(observe_scene(scene, scene.new_data(), basis, rng=rng).bps)
    return np.stack(out).astype(np.float32)


_SCENE_DRAWS = 8  # placements tried per observation before its SceneError is raised


def student_card(teacher_info: dict[str, Any], steps: int) -> dict[str, Any]:
    """The student's card from its teacher's: the teacher's training record kept, its status
    saying what the file is, and the teacher's test metrics moved to ``teacher_test`` (the
    student's own come from ``fpte models test FILE --write-card``)."""
    info = dict(teacher_info)
    info["status"] = f"distilled to {steps} DDIM steps from: {info.get('status', 'a diffusion generator')}"
    if "distilled" in info:  # a student of a student: its teacher's record goes one level down
        earlier = {"distilled": info.pop("distilled")}
        if "teacher_test" in info:
            earlier["teacher_test"] = info.pop("teacher_test")
        info["distilled_from"] = earlier
    if "test" in info:
        info["teacher_test"] = info.pop("test")
    return info


def run_distill(args: argparse.Namespace) -> int:
    import time
    from pathlib import Path

    import torch

    from fpte.errors import ModelError
    from fpte.models.diffusion import DiffusionGenerator
    from fpte.models.distill import DistillConfig, distill
    from fpte.models.pretrained import available_pretrained, pretrained_path
    from fpte.models.weights import load_model, model_info, save_model

    src = pretrained_path(args.teacher) if args.teacher in available_pretrained() else Path(args.teacher)
    teacher = load_model(src, kind="generator")
    if not isinstance(teacher, DiffusionGenerator):
        raise ModelError(f"{src}: holds a {teacher.name!r} generator; only diffusion is distilled")
    # a student teaches on its own grid, with the first-order steps it was made for
    # (progressive distillation); a full diffusion generator on the default 32-step grid
    teacher_steps = teacher.config.distilled_steps or DistillConfig.teacher_steps
    if args.student_steps >= teacher_steps:
        raise ModelError(
            f"{src}: samples in {teacher_steps} steps; a student must take fewer, got --student-steps "
            f"{args.student_steps}"
        )
    cfg = DistillConfig(
        student_steps=args.student_steps, teacher_steps=teacher_steps, passes=args.passes,
        steps_per_pass=args.steps_per_pass, lr=args.lr, seed=args.seed,
    )  # fmt: skip
    t0 = time.perf_counter()
    envs = tuple(e.strip() for e in args.environments.split(",") if e.strip())
    bps = observe_objects(args.objects, args.observations, args.seed, environments=envs)
    print(
        f"fpte models distill: {len(bps)} observations of {args.objects!r} "
        f"in {time.perf_counter() - t0:.0f} s"
    )
    student, stats = distill(teacher, torch.as_tensor(bps), cfg, log=lambda m: print(m, flush=True))
    info = student_card(dict(model_info(src)["info"]), cfg.student_steps)
    info["distilled"] = {
        "teacher": str(args.teacher), "objects": args.objects, "observations": len(bps),
        "environments": list(envs),
        "student_steps": cfg.student_steps, "teacher_steps": cfg.teacher_steps, "passes": cfg.passes,
        "steps_per_pass": cfg.steps_per_pass, "lr": cfg.lr, "seed": cfg.seed,
        **{k: round(v, 5) for k, v in stats.items()},
        "command": (
            f"fpte models distill {args.teacher} --out OUT --objects {args.objects} --observations "
            f"{args.observations} --student-steps {args.student_steps} --passes {args.passes} "
            f"--steps-per-pass {args.steps_per_pass} --lr {args.lr} --seed {args.seed}"
            + (f" --environments {','.join(envs)}" if envs else "")
        ),
    }  # fmt: skip
    out = save_model(student, args.out, info=info, half=True)
    print(f"wrote {out}: {cfg.student_steps}-step student, loss {stats['loss_first_pass']:.3f} -> "
          f"{stats['loss_last_pass']:.3f} in {stats['seconds']:.0f} s")  # fmt: skip
    return 0

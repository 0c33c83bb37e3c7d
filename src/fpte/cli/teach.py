"""`fpte models teach`: a generator trained on a teacher generator's samples, filtered by the
evaluator (`fpte.models.teach`); no physics data needed.

Observations (no labels) are rendered as for `fpte models distill`: ``--observations`` seeded
scenes of ``--objects`` (default ``train``), and ``--val-observations`` of ``--val-objects``
(default ``val``) on which the best epoch is chosen by the student's own loss on the teacher's
filtered grasps of those objects. The student warm-starts from its file (a shipped name or a
model file) unless ``--scratch``.
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path
from typing import Any


def add_teach_parser(msub: argparse._SubParsersAction) -> None:
    t = msub.add_parser(
        "teach", help="train a generator on a teacher generator's samples that the evaluator scores best"
    )
    t.add_argument("student", help="generator to train: a shipped model name or a model file (warm start)")
    t.add_argument("--teacher", default="diffusion_d8", help="teacher generator (name or file)")
    t.add_argument("--evaluator", default="evaluator", help="evaluator that filters (name or file)")
    t.add_argument("--out", required=True, help="student model file to write (.safetensors)")
    t.add_argument("--objects", default="train", help="object set or mesh directory to observe")
    t.add_argument("--observations", type=int, default=2000, help="training scenes observed")
    t.add_argument("--val-objects", default="val", help="object set or mesh directory for the best epoch")
    t.add_argument("--val-observations", type=int, default=200)
    t.add_argument("--samples", type=int, default=256, help="teacher samples per observation")
    t.add_argument("--keep", type=int, default=32, help="best-scored samples kept per observation")
    t.add_argument("--min-score", type=float, default=0.5, help="and only those scored at least this")
    t.add_argument("--epochs", type=int, default=10)
    t.add_argument("--lr", type=float, default=3e-4)
    t.add_argument("--batch-size", type=int, default=512)
    t.add_argument("--scratch", action="store_true", help="a fresh model of the student's kind and config")
    t.add_argument("--workers", type=int, default=1, help="processes that render the observations")
    t.add_argument(
        "--observations-cache",
        default=None,
        metavar="DIR",
        help="keep the rendered observations here and reuse them (keyed by objects, count and seed)",
    )
    t.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    t.add_argument("--status", default="", help="a line for the model card")
    t.add_argument("--seed", type=int, default=0)
    t.set_defaults(func=run_teach)


def _model_path(spec: str) -> Path:
    """The file a model name or path names (`model_spec_file`); the heuristic has none."""
    from fpte.errors import ModelError
    from fpte.pipeline.components import model_spec_file

    path = model_spec_file(spec)
    if path is None:
        raise ModelError(f"{spec!r} has no weights: teach a generator file or a shipped model")
    return path


def _observations(objects: str, n: int, seed: int, workers: int, cache: str | None) -> Any:
    """`observe_objects`, through an ``.npy`` file in ``cache`` when given (a file that does not
    hold n rows is rendered again)."""
    import hashlib

    import numpy as np

    from fpte.cli.distill import observe_objects

    if cache is None:
        return observe_objects(objects, n, seed, workers=workers)
    key = hashlib.sha256(f"{Path(objects).expanduser().resolve() if Path(objects).is_dir() else objects}"
                         f"|{n}|{seed}".encode()).hexdigest()[:16]  # fmt: skip
    path = Path(cache) / f"observations_{key}.npy"
    if path.is_file():
        try:
            arr = np.load(path)
            if arr.ndim == 2 and len(arr) == n and np.isfinite(arr).all():
                return arr
        except (OSError, ValueError):
            pass
    arr = observe_objects(objects, n, seed, workers=workers)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npy")
    np.save(tmp, arr)
    tmp.replace(path)
    return arr


def run_teach(args: argparse.Namespace) -> int:
    import time

    import torch

    from fpte._jsonsafe import finite_json
    from fpte.errors import ConfigError
    from fpte.models import GraspEvaluator, GraspGenerator
    from fpte.models.base import make_model
    from fpte.models.model_card import data_fingerprint
    from fpte.models.teach import TeachConfig, teacher_grasps
    from fpte.models.train import TrainConfig, train_model
    from fpte.models.weights import load_model, model_info, save_model
    from fpte.robot import RobotModel

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.observations < 1 or args.val_observations < 1:
        raise ConfigError("--observations and --val-observations must be >= 1")
    cfg = TeachConfig(samples=args.samples, keep=args.keep, min_score=args.min_score, seed=args.seed)
    tcfg = TrainConfig(
        epochs=args.epochs, lr=args.lr, batch_size=args.batch_size, seed=args.seed,
        fit_normalizers=args.scratch,
    )  # fmt: skip
    student_path = _model_path(args.student)
    student = load_model(student_path, kind="generator")
    teacher = load_model(_model_path(args.teacher), kind="generator")
    evaluator = load_model(_model_path(args.evaluator), kind="evaluator")
    assert isinstance(student, GraspGenerator) and isinstance(teacher, GraspGenerator)
    assert isinstance(evaluator, GraspEvaluator)
    if args.scratch:
        student = make_model(student.name, student.config)
        assert isinstance(student, GraspGenerator)
    robot = RobotModel.lbr4_allegro()
    lo, hi = robot.joint_limits
    limits = (lo[robot.n_arm :], hi[robot.n_arm :])

    t0 = time.perf_counter()
    bps = _observations(args.objects, args.observations, args.seed, args.workers, args.observations_cache)
    vbps = _observations(
        args.val_objects, args.val_observations, args.seed + 1, args.workers, args.observations_cache
    )
    t_obs = time.perf_counter() - t0
    print(f"fpte models teach: {len(bps)} + {len(vbps)} observations in {t_obs:.0f} s", flush=True)
    t0 = time.perf_counter()
    train, stats = teacher_grasps(teacher, evaluator, torch.as_tensor(bps), cfg, limits)
    val, vstats = teacher_grasps(teacher, evaluator, torch.as_tensor(vbps), cfg, limits)
    t_teach = time.perf_counter() - t0
    for split, s in (("train", stats), ("val", vstats)):
        print(
            f"  {split}: kept {s.kept} grasps of {s.observations} x {cfg.samples} teacher samples "
            f"(mean score {s.mean_score_all:.3f} -> {s.mean_score_kept:.3f}; "
            f"{s.observations_without} observations kept none) in {t_teach:.0f} s",
            flush=True,
        )

    def show(e: Any) -> None:
        print(f"  epoch {e.epoch}: train {e.train_loss:.4f}, val {e.val_loss:.4f} ({e.seconds:.0f} s)")

    report = train_model(student, train, val, tcfg, on_epoch=show)
    card = dict(model_info(student_path)["info"])
    prior = {"file": str(student_path), "status": card.get("status", "")}
    # the student's own start, nested: a student taught twice keeps its physics-trained ancestor
    prior |= {"train_data": card.get("train_data"), "init": card.get("init")}
    info: dict[str, Any] = {
        "status": args.status or f"taught by {args.teacher} through {args.evaluator}",
        "command": "fpte " + shlex.join(getattr(args, "argv", [])),
        "train_data": data_fingerprint(train),
        "val_data": data_fingerprint(val),
        "epochs": args.epochs,
        "init": None if args.scratch else prior,
        "taught": {
            "teacher": args.teacher,
            "evaluator": args.evaluator,
            "objects": args.objects,
            "observations": len(bps),
            "val_objects": args.val_objects,
            "val_observations": len(vbps),
            "samples": cfg.samples,
            "keep": cfg.keep,
            "min_score": cfg.min_score,
            "seed": cfg.seed,
            "train": stats.to_dict(),
            "val": vstats.to_dict(),
        },  # fmt: skip
        "best_epoch": report.best_epoch,
        "best_val_loss": report.best_val_loss,
        "train_attempts": report.train_attempts,
        "train_scenes": report.train_scenes,
        "seconds": round(report.seconds + t_obs + t_teach, 1),
    }
    out = save_model(student, args.out, info=finite_json(info), half=True)
    print(
        f"wrote {out}: {student.name} on {report.train_attempts} taught grasps of {report.train_scenes} "
        f"observations, best val loss {report.best_val_loss:.4f} (epoch {report.best_epoch}) in "
        f"{report.seconds:.0f} s"
    )
    return 0

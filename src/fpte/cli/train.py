"""`fpte train MODEL` (train a generator or the evaluator on a dataset) and `fpte models`
(list the registered models, describe a model file)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shlex
from typing import Any

from fpte._jsonsafe import finite_json
from fpte.cli._common import write_json
from fpte.errors import ConfigError


def add_parser(sub: argparse._SubParsersAction) -> None:
    t = sub.add_parser("train", help="train a grasp generator or the evaluator on a dataset")
    t.add_argument("model", help="registered model: cvae, diffusion, mdn or evaluator (fpte models list)")
    t.add_argument(
        "--data",
        required=True,
        action="append",
        help="training dataset directory; repeat it to train on several (e.g. two jobs' splits)",
    )
    t.add_argument("--val", default=None, help="validation dataset directory (best epoch kept)")
    t.add_argument(
        "--val-objects",
        type=float,
        default=None,
        metavar="FRACTION",
        help="instead of --val: hold out this fraction of --data's objects (seeded) for validation",
    )
    t.add_argument("--out", required=True, help="model file to write (.safetensors)")
    t.add_argument(
        "--grasp",
        choices=("result", "target"),
        default="result",
        help="learn the grasp at the trajectory's end (result) or the planner's target",
    )
    t.add_argument("--epochs", type=int, default=30)
    t.add_argument("--batch-size", type=int, default=512)
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument("--weight-decay", type=float, default=1e-4)
    t.add_argument("--max-steps-per-epoch", type=int, default=None)
    t.add_argument("--width", type=int, default=None, help="hidden width (model default if unset)")
    t.add_argument("--blocks", type=int, default=None, help="residual blocks (model default if unset)")
    t.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a field of the model's config, e.g. --set dropout=0.1 --set components=8 (fpte models list)",
    )
    t.add_argument(
        "--augment",
        type=int,
        default=0,
        metavar="V",
        help="perturbed-cloud BPS variants per scene (jitter + point dropout)",
    )
    t.add_argument(
        "--no-calibrate",
        action="store_true",
        help="evaluator: skip temperature scaling on --val (done by default when --val is given)",
    )
    t.add_argument(
        "--init",
        default=None,
        metavar="FILE|NAME",
        help="warm start: begin from this model file's (or shipped model's) weights and input "
        "statistics; the architecture is the file's (no --width/--blocks/--set)",
    )
    t.add_argument("--half", action="store_true", help="store the weight matrices as float16 (shipped files)")
    t.add_argument("--status", default="", help="a line for the model card (e.g. 'interim: v1 data')")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--device", default="cpu")
    t.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    t.add_argument("--no-progress", action="store_true")
    t.add_argument("--json", default=None, help="write the training report here")
    t.set_defaults(func=run_train)

    m = sub.add_parser("models", help="registered models and model files")
    msub = m.add_subparsers(dest="models_command", required=True)
    ls = msub.add_parser("list", help="registered model names and their default configs")
    ls.set_defaults(func=run_list)
    q = msub.add_parser("quality", help="a generator's samples against the successes stored in a dataset")
    q.add_argument("file", help="generator model file")
    q.add_argument("--data", required=True, help="dataset directory (e.g. the validation split)")
    q.add_argument("--evaluator", default=None, help="evaluator model file: also report its mean score")
    q.add_argument("--k", type=int, default=64, help="samples per scene")
    q.add_argument("--scenes", type=int, default=200, help="scenes drawn (all if fewer)")
    q.add_argument("--max-distance", type=float, default=0.02, help="m, palm position tolerance")
    q.add_argument("--max-angle", type=float, default=20.0, help="degrees, palm rotation tolerance")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument(
        "--diffusion-steps",
        type=int,
        default=None,
        help="diffusion: DDIM steps to sample with (default: the model's)",
    )
    q.add_argument("--json", default=None)
    q.set_defaults(func=run_quality)
    i = msub.add_parser("info", help="what a model file holds (model, config, training summary)")
    i.add_argument("file")
    i.add_argument("--json", default=None)
    i.set_defaults(func=run_info)
    te = msub.add_parser(
        "test", help="metrics of a model file on a held-out split (AP, ECE, ...; precision, coverage)"
    )
    te.add_argument("file", help="model file, or the name of a shipped model")
    te.add_argument("--data", required=True, help="dataset directory of the held-out split")
    te.add_argument("--split-name", default="test", help="key of the metrics in the card")
    te.add_argument("--grasp", choices=("result", "target"), default="result")
    te.add_argument("--k", type=int, default=64, help="generator: samples per scene")
    te.add_argument("--scenes", type=int, default=200, help="generator: scenes drawn")
    te.add_argument("--reliability", default=None, metavar="PNG", help="evaluator: reliability diagram")
    te.add_argument("--write-card", action="store_true", help="store the metrics in the file's card")
    te.add_argument("--json", default=None)
    te.set_defaults(func=run_test)
    add_choice_parser(msub)
    from fpte.cli.distill import add_distill_parser

    add_distill_parser(msub)
    from fpte.cli.teach import add_teach_parser

    add_teach_parser(msub)


def add_choice_parser(msub: argparse._SubParsersAction) -> None:
    ct = msub.add_parser(
        "choice-temperature",
        help="fit the evaluator's choice temperature on the executed grasps of an `fpte eval` JSON (val)",
    )
    ct.add_argument("file", help="evaluator model file")
    ct.add_argument("--eval-json", required=True, help="`fpte eval --json` output on the validation objects")
    ct.add_argument("--strategy", default="fpte")
    ct.add_argument("--write", action="store_true", help="store the temperature in the file (and its card)")
    ct.set_defaults(func=run_choice_temperature)


def run_choice_temperature(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    import numpy as np

    from fpte.errors import DataError
    from fpte.models.calibration import fit_choice_temperature
    from fpte.models.evaluator import GraspEvaluator
    from fpte.models.weights import load_model, model_info, save_model

    try:
        doc = json.loads(Path(args.eval_json).read_text())
        rows = [r for r in doc["rows"] if r["strategy"] == args.strategy and r["executed"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise DataError(f"{args.eval_json}: not an `fpte eval --json` file ({exc})") from exc
    objects = (doc.get("config") or {}).get("objects")
    if objects == "test":
        raise DataError(f"{args.eval_json}: evaluated on the test objects; fit on the validation objects")
    model = load_model(args.file, kind="evaluator")
    assert isinstance(model, GraspEvaluator)
    if float(model.choice_temperature) != 1.0:
        raise DataError(f"{args.file}: already has a choice temperature; fit from the file without one")
    p = np.array([r["score"] for r in rows], dtype=float)
    y = np.array([bool(r["success"]) for r in rows])
    t = fit_choice_temperature(p, y)
    z = np.log(np.clip(p, 1e-12, 1)) - np.log(np.clip(1 - p, 1e-12, 1))
    q = 1 / (1 + np.exp(-z / t))
    src = f"{args.eval_json} (objects {objects})"
    print(f"{len(rows)} executed {args.strategy} grasps from {src}: choice temperature {t:.4f}")
    for th in (0.5, 0.8, 0.9, 0.95):
        for name, v in (("before", p), ("after", q)):
            m = v >= th
            rate = f"{y[m].mean():.3f}" if m.any() else "-"
            print(f"  score >= {th:.2f} {name:6s}: coverage {m.mean():.2f}, success {rate}")
    if args.write:
        model.set_choice_temperature(t)
        info = model_info(args.file)
        card = dict(info["info"]) | {
            "choice_calibration": {
                "temperature": t,
                "eval_json": str(args.eval_json),
                "executed": len(rows),
                "objects": objects,
                "strategy": args.strategy,
            }  # fmt: skip
        }
        from fpte.models.model_card import _storage

        save_model(model, args.file, info=card, half=_storage(args.file) == "float16-matrices")
        print(f"wrote choice temperature {t:.4f} into {args.file}")
    return 0


def run_train(args: argparse.Namespace) -> int:
    import torch

    from fpte.models import (
        AugmentConfig,
        EpochStats,
        TrainConfig,
        TrainingData,
        make_model,
        model_class,
        save_model,
        train_model,
    )

    if args.threads:
        torch.set_num_threads(args.threads)
    from fpte._validate import config_overrides

    user_config = config_overrides(model_class(args.model).config_cls, args.set)  # before any loading
    aug = AugmentConfig(variants=args.augment, seed=args.seed)
    val_objects: list[str] | None = None
    val: TrainingData | None
    if args.val_objects is not None:
        from fpte.data import open_dataset
        from fpte.errors import ConfigError

        if args.val:
            raise ConfigError("give --val or --val-objects, not both")
        if len(args.data) > 1:
            raise ConfigError("--val-objects holds objects out of one --data; give --val with several")
        reader = open_dataset(args.data[0])
        train_ids, val_ids = reader.split_scene_ids(args.val_objects, seed=args.seed, by="object")
        if not train_ids or not val_ids:
            raise ConfigError(f"--val-objects {args.val_objects} leaves an empty train or validation part")
        sc = reader.scenes(["scene_id", "object_id"])
        val_objects = sorted(
            {
                reader.object_names[int(o)]
                for s, o in zip(sc["scene_id"], sc["object_id"], strict=True)
                if int(s) in val_ids
            }
        )
        train = TrainingData.from_dataset(args.data[0], grasp=args.grasp, augment=aug, scene_ids=train_ids)
        val = TrainingData.from_dataset(args.data[0], grasp=args.grasp, scene_ids=val_ids)
        print(f"validation objects held out of {args.data[0]}: {', '.join(val_objects)}")
    else:
        train = TrainingData.concat(
            [TrainingData.from_dataset(d, grasp=args.grasp, augment=aug) for d in args.data]
        )
        val = TrainingData.from_dataset(args.val, grasp=args.grasp) if args.val else None
    # the model's input sizes come from the data
    overrides: dict[str, Any] = {
        "n_bps": int(train.bps.shape[-1]),
        "n_hand": (int(train.grasps.shape[-1]) - 9) // 2,
    }
    overrides |= {k: v for k, v in (("width", args.width), ("blocks", args.blocks)) if v is not None}
    overrides |= user_config
    init_info: dict[str, Any] | None = None
    if args.init:
        model, init_info = warm_start_model(args, overrides)
    else:
        model = make_model(args.model, None, **overrides)
    cfg = TrainConfig(
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        weight_decay=args.weight_decay,
        max_steps_per_epoch=args.max_steps_per_epoch,
        seed=args.seed,
        device=args.device,
        progress=not args.no_progress,
        fit_normalizers=init_info is None,
    )

    def show(e: EpochStats) -> None:
        vals = "".join(f" {k} {v:.3f}" for k, v in e.val.items() if k in ("ap", "auc", "accuracy"))
        line = f"epoch {e.epoch}: train {e.train_loss:.4f}, val {e.val_loss:.4f}{vals} ({e.seconds:.1f} s)"
        print(line, flush=True)

    report = train_model(model, train, val, cfg, on_epoch=show)
    from fpte.models import GraspEvaluator
    from fpte.models.model_card import data_fingerprint

    calibration = None
    if isinstance(model, GraspEvaluator) and val is not None and not args.no_calibrate:
        from fpte.models.calibration import fit_temperature

        calibration = fit_temperature(model, val)
        print(
            f"calibration on --val: temperature {calibration.temperature:.3f}, ECE "
            f"{calibration.ece_before:.3f} -> {calibration.ece_after:.3f}, NLL "
            f"{calibration.nll_before:.4f} -> {calibration.nll_after:.4f}"
        )
    info = {
        "status": args.status,
        "command": "fpte " + shlex.join(getattr(args, "argv", [])),
        "train_data": data_fingerprint(train),
        "val_data": data_fingerprint(val) if val is not None else None,
        "epochs": args.epochs,
        "init": init_info,
        "calibration": calibration.to_dict() if calibration is not None else None,
        "data": args.data[0] if len(args.data) == 1 else list(args.data),
        "val": args.val,
        "val_objects": val_objects,
        "grasp": args.grasp,
        "augment": dataclasses.asdict(aug),
        "best_epoch": report.best_epoch,
        "best_val_loss": report.best_val_loss,
        "best_val": report.best_val,
        "train_attempts": report.train_attempts,
        "train_scenes": report.train_scenes,
        "seconds": report.seconds,
    }
    out = save_model(model, args.out, info=finite_json(info), half=args.half)
    last = report.history[-1]
    extra = "".join(f", val {k} {v:.3f}" for k, v in report.best_val.items() if k in ("ap", "auc"))
    vl = (
        ""
        if not math.isfinite(report.best_val_loss)
        else f", best val loss {report.best_val_loss:.4f} (epoch {report.best_epoch})"
    )
    print(
        f"train {args.model}: {report.train_attempts} rows from {report.train_scenes} scenes, "
        f"{len(report.history)} epochs in {report.seconds:.1f} s, "
        f"last train loss {last.train_loss:.4f}{vl}{extra} -> {out}"
    )
    if args.json:
        write_json(args.json, json.loads(report.to_json()))
    return 0


def warm_start_model(args: argparse.Namespace, overrides: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """The model of ``--init`` (a file or a shipped name), checked against ``args.model`` and the
    data's sizes, with its calibration reset; and what the card records of it."""
    from pathlib import Path

    from fpte.errors import ModelError
    from fpte.models import GraspEvaluator
    from fpte.models.pretrained import pretrained_path
    from fpte.models.weights import load_model, model_info

    if args.width is not None or args.blocks is not None or args.set:
        raise ConfigError("--init takes the architecture of its file: drop --width, --blocks and --set")
    path = Path(args.init) if Path(args.init).is_file() else pretrained_path(args.init)
    head = model_info(path)
    if head["model"] != args.model:
        raise ModelError(f"--init {args.init}: holds a {head['model']!r} model, not {args.model!r}")
    model = load_model(path)
    for key in ("n_bps", "n_hand"):
        have, want = getattr(model.config, key), overrides[key]
        if have != want:
            raise ModelError(f"--init {args.init}: the model has {key} = {have}, the data {want}")
    if isinstance(model, GraspEvaluator):  # refitted after this training
        model.set_temperature(1.0)
        model.set_choice_temperature(1.0)
    card = head.get("info", {})
    return model, {
        "file": str(path),
        "status": card.get("status", ""),
        "train_data": card.get("train_data"),
        "epochs": card.get("epochs"),
    }


def run_list(args: argparse.Namespace) -> int:
    from fpte.models import available_models, available_pretrained, model_class, model_info, pretrained_path

    print("registered models (name, kind, default config):")
    for name in available_models():
        cls = model_class(name)
        print(f"  {name:10s} {cls.kind:9s} {json.dumps(cls.config_cls().to_dict())}")
    shipped = available_pretrained()
    print(f"shipped weights ({pretrained_path.__module__.replace('.', '/')}: src/fpte/assets/models/):")
    for name in shipped:
        path = pretrained_path(name)
        card = model_info(path)["info"]
        test = card.get("test") or {}
        keys = ("ap", "ece") if "ap" in test else ("precision", "coverage")
        metrics = ", ".join(f"{k} {test[k]:.3f}" for k in keys if isinstance(test.get(k), float))
        status = card.get("status", "")
        rows = (card.get("train_data") or {}).get("attempts", "?")
        what = f"taught on {rows} teacher grasps" if "taught" in card else f"trained on {rows} attempts"
        print(f"  {name:12s} {path.stat().st_size / 1e6:5.1f} MB  {status}  {what}; test: {metrics or 'n/a'}")
    if not shipped:
        print("  none")
    return 0


def run_test(args: argparse.Namespace) -> int:
    from pathlib import Path

    from fpte.models import TrainingData, pretrained_path
    from fpte.models.model_card import heldout_metrics, update_card

    path = Path(args.file) if Path(args.file).suffix == ".safetensors" else pretrained_path(args.file)
    data = TrainingData.from_dataset(args.data, grasp=args.grasp)
    m = heldout_metrics(path, data, k=args.k, scenes=args.scenes)
    m["data"] = str(args.data)
    shown = ("ap", "auc", "accuracy", "brier", "ece", "precision", "coverage", "loss")
    print(
        f"{path.name} on {args.data}: "
        + ", ".join(f"{k} {m[k]:.4f}" for k in shown if isinstance(m.get(k), float))
    )
    if "choice" in m:
        c = m["choice"]
        print(
            f"  at the choice (best attempt of each of {c['scenes']:.0f} scenes): mean score "
            f"{c['top_mean_score']:.3f}, success {c['top_success_rate']:.3f}; score >= "
            f"{c['threshold']:.2f}: coverage {c['coverage']:.3f}, precision {c['precision']:.3f}"
        )
    if args.reliability and "reliability" in m:
        import numpy as np

        from fpte.models.calibration import ReliabilityBins, plot_reliability

        r = m["reliability"]
        bins = ReliabilityBins(
            np.asarray(r["edges"]),
            np.asarray(r["counts"]),
            np.asarray(r["mean_probability"], dtype=float),
            np.asarray(r["success_rate"], dtype=float),
        )
        plot_reliability({args.split_name: bins}, args.reliability, title=f"{path.stem} on {args.split_name}")
        print(f"reliability diagram -> {args.reliability}")
    if args.write_card:
        update_card(path, {args.split_name: m})
        print(f"card of {path} updated ({args.split_name})")
    write_json(args.json, m)
    return 0


def run_info(args: argparse.Namespace) -> int:
    from fpte.models import model_info

    head = model_info(args.file)
    print(json.dumps(head, indent=2))
    write_json(args.json, head)
    return 0


def run_quality(args: argparse.Namespace) -> int:
    from fpte.models import GraspEvaluator, GraspGenerator, TrainingData, load_model, sample_quality

    gen = load_model(args.file, kind="generator")
    ev = load_model(args.evaluator, kind="evaluator") if args.evaluator else None
    assert isinstance(gen, GraspGenerator) and (ev is None or isinstance(ev, GraspEvaluator))
    sampling = None
    if args.diffusion_steps is not None:
        from fpte.models.diffusion import DiffusionGenerator, DiffusionSampling

        if not isinstance(gen, DiffusionGenerator):
            raise ConfigError(f"--diffusion-steps applies to a diffusion model, not {gen.name}")
        gen.sampling = sampling = DiffusionSampling(steps=args.diffusion_steps)
    data = TrainingData.from_dataset(args.data)
    q = sample_quality(gen, data, args.k, args.scenes, ev, args.max_distance, args.max_angle, args.seed)
    ev_txt = f", evaluator mean {q.evaluator_mean:.3f}" if ev is not None else ""
    print(
        f"quality {gen.name}: {q.scenes} scenes x {q.samples_per_scene} samples, "
        f"precision {q.precision:.3f}, coverage {q.coverage:.3f} "
        f"(within {q.max_distance * 100:.1f} cm / {q.max_angle_deg:.0f} deg){ev_txt}"
    )
    extra = {"sampling": dataclasses.asdict(sampling)} if sampling is not None else {}
    write_json(
        args.json, {"model": gen.name, "file": args.file, "data": args.data, **extra, **dataclasses.asdict(q)}
    )
    return 0

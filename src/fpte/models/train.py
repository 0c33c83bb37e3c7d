"""Training any registered model on `TrainingData`: AdamW, cosine learning rate, gradient
clipping, validation each epoch, the best epoch's weights kept.

Generators train on the positives only (the paper: "trained exclusively on positive grasps");
the evaluator on everything, with hard negatives added in its loss. The model's input
statistics are fitted on the training data first.
"""

from __future__ import annotations

import copy
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from fpte._jsonsafe import finite_json
from fpte.errors import ConfigError, DataError
from fpte.models.base import GraspModel
from fpte.models.evaluator import GraspEvaluator
from fpte.models.metrics import classification_report
from fpte.models.training_data import TrainingData


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 30
    batch_size: int = 512
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 100
    grad_clip: float = 1.0
    seed: int = 0
    device: str = "cpu"
    max_steps_per_epoch: int | None = None  # cap for quick runs
    eval_batch_size: int = 4096
    progress: bool = False
    # False for a warm start (`fpte train --init`): the model keeps the input statistics it
    # was trained with, which its weights assume
    fit_normalizers: bool = True

    def __post_init__(self) -> None:
        for f in ("epochs", "batch_size", "eval_batch_size"):
            if int(getattr(self, f)) < 1:
                raise ConfigError(f"TrainConfig.{f} must be >= 1, got {getattr(self, f)}")
        if not (self.lr > 0 and self.weight_decay >= 0 and self.grad_clip > 0 and self.warmup_steps >= 0):
            raise ConfigError("TrainConfig: lr and grad_clip must be > 0, weight_decay and warmup_steps >= 0")
        if self.max_steps_per_epoch is not None and self.max_steps_per_epoch < 1:
            raise ConfigError("TrainConfig.max_steps_per_epoch must be None or >= 1")


@dataclass(frozen=True)
class EpochStats:
    epoch: int
    train_loss: float
    val_loss: float
    val: dict[str, float]
    seconds: float


@dataclass
class TrainReport:
    model: str
    kind: str
    train_attempts: int
    train_scenes: int
    val_attempts: int
    best_epoch: int
    best_val_loss: float
    best_val: dict[str, float]
    seconds: float
    parameters: int
    config: dict[str, Any]
    train_config: dict[str, Any]
    history: list[EpochStats] = field(default_factory=list)

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(finite_json(asdict(self)), indent=indent)


def _lr_factor(step: int, total: int, warmup: int) -> float:
    if warmup and step < warmup:
        return (step + 1) / warmup
    frac = (step - warmup) / max(1, total - warmup)
    return 0.5 * (1 + math.cos(math.pi * min(1.0, frac)))


@torch.no_grad()
def evaluate(
    model: GraspModel, data: TrainingData, batch_size: int = 4096, seed: int = 0
) -> tuple[float, dict[str, float]]:
    """(mean loss, metrics) on ``data``, in eval mode with a fixed seed for the loss's noise.
    A generator is scored on the positives; the evaluator on all rows, without hard negatives,
    plus AP / AUC / accuracy / Brier."""
    is_eval = isinstance(model, GraspEvaluator)
    rows = data if is_eval else data.positives()
    if not len(rows):
        return float("nan"), {}
    was = model.training
    model.eval()
    dev = model.device
    gen_state = torch.random.get_rng_state()
    torch.manual_seed(seed)
    try:
        total, probs = 0.0, []
        for a in range(0, len(rows), batch_size):
            idx = torch.arange(a, min(a + batch_size, len(rows)))
            bps, g, y = (t.to(dev) for t in rows.batch(idx))
            if isinstance(model, GraspEvaluator):
                logit = model.logits(bps, g)
                total += float(
                    torch.nn.functional.binary_cross_entropy_with_logits(logit, y, reduction="sum")
                )
                probs.append(torch.sigmoid(logit).cpu().numpy())
            else:
                total += float(model.loss(bps, g, y)["loss"]) * len(idx)
    finally:
        torch.random.set_rng_state(gen_state)
        model.train(was)
    metrics = classification_report(np.concatenate(probs), rows.labels.numpy()) if is_eval else {}
    return total / len(rows), metrics


def train_model(
    model: GraspModel,
    train: TrainingData,
    val: TrainingData | None = None,
    cfg: TrainConfig | None = None,
    on_epoch: Callable[[EpochStats], None] | None = None,
) -> TrainReport:
    """Train ``model`` in place (it ends with its best-validation-epoch weights; the last
    epoch's without ``val``) and return the report. ``on_epoch`` sees each epoch's numbers."""
    cfg = cfg or TrainConfig()
    is_eval = isinstance(model, GraspEvaluator)
    rows = train if is_eval else train.positives()
    if len(rows) == 0:
        raise DataError("no training rows" + ("" if is_eval else " (a generator needs successful attempts)"))
    if is_eval and (rows.labels.min() == rows.labels.max()):
        raise DataError("the evaluator needs both successes and failures in its training data")
    P, D = rows.bps.shape[-1], rows.grasps.shape[-1]
    if P != model.config.n_bps or D != model.config.grasp_dim:
        raise DataError(
            f"data has P = {P}, D = {D}; the model expects P = {model.config.n_bps}, "
            f"D = {model.config.grasp_dim}"
        )
    torch.manual_seed(cfg.seed)
    dev = torch.device(cfg.device)
    model.to(dev)
    used = torch.unique(rows.scene_row)
    if cfg.fit_normalizers:
        model.fit_normalizers(rows.bps[used, 0].to(dev), rows.grasps.to(dev))
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = math.ceil(len(rows) / cfg.batch_size)
    if cfg.max_steps_per_epoch:
        steps_per_epoch = min(steps_per_epoch, cfg.max_steps_per_epoch)
    total = steps_per_epoch * cfg.epochs
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: _lr_factor(s, total, cfg.warmup_steps))
    gen = torch.Generator().manual_seed(cfg.seed)
    V = rows.bps.shape[1]
    report = TrainReport(
        model=model.name,
        kind=model.kind,
        train_attempts=len(rows),
        train_scenes=len(used),
        val_attempts=0 if val is None else len(val if is_eval else val.positives()),
        best_epoch=-1,
        best_val_loss=float("inf"),
        best_val={},
        seconds=0.0,
        parameters=sum(p.numel() for p in model.parameters()),
        config=model.config.to_dict(),
        train_config=asdict(cfg),
    )
    best_state: dict[str, torch.Tensor] | None = None
    t_start = time.perf_counter()
    bar = tqdm(total=total, desc=f"train {model.name}", disable=not cfg.progress, unit="step")
    for epoch in range(cfg.epochs):
        t0 = time.perf_counter()
        model.train()
        perm = torch.randperm(len(rows), generator=gen)
        losses = []
        for s in range(steps_per_epoch):
            idx = perm[s * cfg.batch_size : (s + 1) * cfg.batch_size]
            variant = torch.randint(V, (len(idx),), generator=gen) if V > 1 else None
            bps, g, y = (t.to(dev) for t in rows.batch(idx, variant))
            loss = model.loss(bps, g, y)["loss"]
            if not torch.isfinite(loss):
                raise DataError(f"training diverged: loss {float(loss)} at epoch {epoch}, step {s}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            sched.step()
            losses.append(float(loss.detach()))
            bar.update(1)
            bar.set_postfix(epoch=epoch, loss=f"{np.mean(losses[-50:]):.4f}")
        val_loss, val_metrics = (
            evaluate(model, val, cfg.eval_batch_size, cfg.seed) if val is not None else (float("nan"), {})
        )
        stats = EpochStats(epoch, float(np.mean(losses)), val_loss, val_metrics, time.perf_counter() - t0)
        report.history.append(stats)
        if on_epoch is not None:
            on_epoch(stats)
        better = val is None or (math.isfinite(val_loss) and val_loss < report.best_val_loss)
        if better:
            report.best_epoch, report.best_val_loss, report.best_val = epoch, val_loss, val_metrics
            best_state = copy.deepcopy(model.state_dict())
    bar.close()
    if best_state is not None:
        model.load_state_dict(best_state)
    model.eval()
    report.seconds = time.perf_counter() - t_start
    return report

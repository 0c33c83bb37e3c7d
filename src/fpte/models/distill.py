"""Distil a diffusion generator into a few-step sampler: a student that takes in one plain DDIM
step what the teacher's sampler takes in several.

The teacher samples as it ships (a full generator: DPM-Solver++(2M), ``teacher_steps`` steps on
its quadratic grid; a student, which can teach in turn as in progressive distillation: its own
first-order steps on its own grid) from fresh noise, conditioned on the BPS features of observed
objects; the states along each chain at every ``teacher_steps / student_steps``-th grid time are
the targets. The student (initialised as a copy of the teacher, its BPS encoder frozen) is
trained so that one first-order DDIM step from a recorded state lands on the teacher's next
recorded state; the loss is the squared error of the step's implied x_0 (the state error divided
by the step's x_0 coefficient), so every segment weighs alike. At t = T the student's output is
read as x_0 itself (the teacher's eps -> x_0 divides by sqrt(alpha_bar_T) ~ 5e-4, so a single
step from there cannot be steered through eps). The student's grid is the teacher's, thinned:
every time of ``ddim_timesteps(T, student_steps)`` is one of ``ddim_timesteps(T,
teacher_steps)`` (checked), and the student file records ``distilled_steps`` so it samples on
that grid by default.

This is trajectory distillation on the teacher's own chains (no data grasps needed: only
observations of objects), in the spirit of Luhman & Luhman (2021) and of progressive
distillation (Salimans & Ho, 2022) done in one round (or, a student teaching, in several).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, replace

import torch

from fpte.errors import ConfigError
from fpte.models.diffusion import DiffusionGenerator, DiffusionSampling, ddim_timesteps


@dataclass(frozen=True)
class DistillConfig:
    student_steps: int = 8
    teacher_steps: int = 32
    chains: int = 64  # teacher chains per observation and pass
    passes: int = 4  # rounds of fresh teacher chains
    steps_per_pass: int = 400  # optimizer steps on each round's chains
    batch: int = 1024  # (chain, segment) rows per optimizer step
    lr: float = 1e-4
    seed: int = 0

    def __post_init__(self) -> None:
        if not 1 <= self.student_steps < self.teacher_steps:
            raise ConfigError(
                f"DistillConfig: student_steps must be in [1, teacher_steps={self.teacher_steps}), "
                f"got {self.student_steps}"
            )
        for name in ("chains", "passes", "steps_per_pass", "batch"):
            if getattr(self, name) < 1:
                raise ConfigError(f"DistillConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ConfigError(f"DistillConfig.lr must be > 0, got {self.lr}")


def student_grid(teacher: DiffusionGenerator, cfg: DistillConfig) -> tuple[list[int], list[int]]:
    """(student grid, the index of each of its times in the teacher's grid): every time of the
    student's grid must be one of the teacher's (rounding merges a few of the teacher's)."""
    T = teacher.config.steps
    tg = ddim_timesteps(T, cfg.teacher_steps)
    sg = ddim_timesteps(T, cfg.student_steps)
    missing = [t for t in sg if t not in tg]
    if missing:
        raise ConfigError(
            f"the {cfg.student_steps}-step grid {sg} has times {missing} not in the teacher's {tg}"
        )
    return sg, [tg.index(t) for t in sg]


@torch.no_grad()
def teacher_chains(
    teacher: DiffusionGenerator, features: torch.Tensor, cfg: DistillConfig, generator: torch.Generator
) -> torch.Tensor:
    """[N K, student_steps + 1, D]: the teacher's states at the student's grid times, for K
    chains per observation (features [N, W]), rows grouped by observation."""
    _, idx = student_grid(teacher, cfg)
    out = []
    for i in range(0, len(features), 8):  # 8 observations x K chains per teacher call
        trace: list[torch.Tensor] = []
        teacher._sample_ddim(
            features[i : i + 8], cfg.chains, generator, cfg.teacher_steps, teacher.sampling.order, trace
        )
        out.append(torch.stack([trace[j] for j in idx], 1))
    return torch.cat(out)


def _step_coefficients(ab: list[float], t: int, t_next: int) -> tuple[float, float, float, float, float]:
    """(a, s, state coefficient of x, of x_0, and the implied-x_0 divisor) of one DDIM step."""
    a, s = math.sqrt(ab[t]), math.sqrt(1 - ab[t])
    if t_next == 0:
        return a, s, 0.0, 1.0, 1.0
    a_n, s_n = math.sqrt(ab[t_next]), math.sqrt(1 - ab[t_next])
    c_x0 = a_n - s_n * a / s
    return a, s, s_n / s, c_x0, c_x0


def distill(
    teacher: DiffusionGenerator, bps: torch.Tensor, cfg: DistillConfig | None = None, log: object = print
) -> tuple[DiffusionGenerator, dict[str, float]]:
    """The student of ``teacher`` on observations ``bps [N, P]`` (see module doc) and a log
    (the loss of the first and last pass, seconds)."""
    cfg = cfg or DistillConfig()
    sg, _ = student_grid(teacher, cfg)
    teacher = teacher.eval()
    g = torch.Generator().manual_seed(cfg.seed)
    with torch.no_grad():
        features = teacher.encode_bps(teacher.check_bps(bps))
    c = teacher.config
    student = copy.deepcopy(teacher)
    student.config = replace(c, distilled_steps=cfg.student_steps)
    student.sampling = DiffusionSampling(
        steps=cfg.student_steps, order=1, precision=teacher.sampling.precision
    )
    params = list(student.denoiser.parameters())
    for p in student.parameters():
        p.requires_grad_(False)
    for p in params:
        p.requires_grad_(True)
    opt = torch.optim.Adam(params, lr=cfg.lr)
    ab = teacher.alpha_bar.double().tolist()
    S = cfg.student_steps
    coef = torch.tensor([_step_coefficients(ab, sg[i], sg[i + 1]) for i in range(S)], dtype=torch.float32)
    t0 = time.perf_counter()
    stats: dict[str, float] = {}
    for pass_ in range(cfg.passes):
        chains = teacher_chains(teacher, features, cfg, g)  # [N K, S + 1, D]
        n_rows = chains.shape[0]
        obs = torch.arange(n_rows) // cfg.chains
        student.train()
        losses = []
        for _ in range(cfg.steps_per_pass):
            row = torch.randint(n_rows, (cfg.batch,), generator=g)
            seg = torch.randint(S, (cfg.batch,), generator=g)
            x, target = chains[row, seg], chains[row, seg + 1]
            a, s, cx, c0, div = coef[seg].unbind(1)
            t = torch.tensor(sg, dtype=torch.long)[seg]
            eps = student._eps(features[obs[row]], x, t)
            first = (t == c.steps)[:, None]  # the student's x_0 at t = T is its output itself
            x0 = torch.where(first, eps, (x - s[:, None] * eps) / a[:, None]).clamp(-c.clip_x0, c.clip_x0)
            x_next = cx[:, None] * x + c0[:, None] * x0
            loss = ((x_next - target) / div[:, None]).square().sum(-1).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        mean = sum(losses[-50:]) / len(losses[-50:])
        stats.setdefault("loss_first_pass", sum(losses[:50]) / len(losses[:50]))
        stats["loss_last_pass"] = mean
        if callable(log):
            log(f"distill pass {pass_ + 1}/{cfg.passes}: loss {mean:.4f} ({time.perf_counter() - t0:.0f} s)")
    student.eval()
    for p in student.parameters():
        p.requires_grad_(False)
    stats["seconds"] = time.perf_counter() - t0
    return student, stats

"""Diffusion generator (DDPM, in the manner of DexDiffuser): a noise-prediction network
eps(x_t, t, BPS) trained on standardized grasp vectors.

Two samplers (`DiffusionSampling`, an attribute of the model, not part of its config, so the
weights file format is unchanged):

* ``"ddim"`` (default, ``steps=32``): deterministic (DDIM's eta = 0) steps on a subsequence of
  the trained steps spaced quadratically (denser near t = 0, where a step changes the sample
  most), each predicted x_0 clipped as below. ``order=2`` (default) corrects each step after
  the first with the previous x_0 prediction, the second-order multistep update of
  DPM-Solver++(2M) in log-SNR; ``order=1`` is plain DDIM. Only the starting noise is random.
  With an exact noise predictor for Gaussian data, 8 steps give the data's standard deviation
  within ~1 % at order 2 and ~16 % too small at order 1 (see the tests). On a small trained
  two-mode model (tests/models/test_learning.py) 8 steps lost most samples between the modes
  (near-mode shares 0.07 each, DDPM 0.17-0.24), 16 steps were borderline (0.12-0.17) and 32
  steps kept them (0.15-0.22): hence 32 by default, 8 for speed where the model allows it.
* Per step only ``x`` goes through the stem's matrix: the features' and the time embedding's
  parts of it are computed once (`_step_context`). ``precision="auto"`` (default) runs the
  denoiser's products in bfloat16 on a CPU with native bf16 units (AVX512-BF16 / AMX), float32
  elsewhere and on CUDA; the sums, norms and activations stay float32 (`MixedTrunk`). On the
  shipped model (validation split, 147 scenes x 64 samples) bf16 (under autocast) gave
  precision 0.339 / coverage 0.794 against float32's 0.341 / 0.795. Fewer steps are not free on
  the trained model: precision 0.025 / 0.119 / 0.218 / 0.341 / 0.392 at 8 / 12 / 16 / 32 / 100
  steps (``fpte models quality --diffusion-steps N``, docs/planning.md).
* ``"ddpm"``: the original ancestral reverse chain over all ``DiffusionConfig.steps`` steps from
  N(0, I) with the posterior variance, predicted x_0 clipped to a plausible range.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import torch

from fpte.errors import ConfigError
from fpte.models.base import ModelConfig, register_model
from fpte.models.generator import GraspGenerator, randn
from fpte.models.layers import MixedTrunk, ResMLP, timestep_embedding


@dataclass(frozen=True)
class DiffusionConfig(ModelConfig):
    steps: int = 100  # T, diffusion steps (cosine schedule)
    time_dim: int = 64  # sinusoidal embedding of t
    clip_x0: float = 5.0  # predicted x_0 clipped to +- this many standard deviations
    # > 0: a student distilled to sample in this many plain DDIM steps (fpte.models.distill);
    # its default sampling is then DiffusionSampling(steps=distilled_steps, order=1), and its
    # output at t = T is x_0 itself (at T, x_0 = (x - s eps) / a divides by a ~ 5e-4)
    distilled_steps: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.steps < 2:
            raise ConfigError(f"DiffusionConfig.steps must be >= 2, got {self.steps}")
        if self.time_dim < 2:
            raise ConfigError(f"DiffusionConfig.time_dim must be >= 2, got {self.time_dim}")
        if not self.clip_x0 > 0:
            raise ConfigError(f"DiffusionConfig.clip_x0 must be > 0, got {self.clip_x0}")
        if self.distilled_steps < 0:
            raise ConfigError(f"DiffusionConfig.distilled_steps must be >= 0, got {self.distilled_steps}")


@dataclass(frozen=True)
class DiffusionSampling:
    """How `DiffusionGenerator` samples: ``method`` ddim (``steps`` denoiser calls) or ddpm
    (every trained step; ``steps`` is ignored)."""

    method: Literal["ddim", "ddpm"] = "ddim"
    steps: int = 32
    order: int = 2  # ddim only: 1 plain DDIM, 2 with the multistep correction
    # the denoiser's matrix products: "bfloat16" (CPU autocast), "float32", or "auto":
    # bfloat16 on a CPU with native bf16 matrix units (AVX512-BF16 / AMX), float32 elsewhere
    precision: Literal["auto", "float32", "bfloat16"] = "auto"

    def __post_init__(self) -> None:
        if self.precision not in ("auto", "float32", "bfloat16"):
            raise ConfigError(
                f"DiffusionSampling.precision must be auto, float32 or bfloat16, got {self.precision!r}"
            )
        if self.method not in ("ddim", "ddpm"):
            raise ConfigError(f"DiffusionSampling.method must be 'ddim' or 'ddpm', got {self.method!r}")
        if self.steps < 1:
            raise ConfigError(f"DiffusionSampling.steps must be >= 1, got {self.steps}")
        if self.order not in (1, 2):
            raise ConfigError(f"DiffusionSampling.order must be 1 or 2, got {self.order}")


@functools.cache
def cpu_has_native_bf16() -> bool:
    """Whether this CPU multiplies bfloat16 matrices in hardware (oneDNN's own test)."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def sampling_in_bfloat16(sampling: DiffusionSampling, device: torch.device) -> bool:
    """Whether the denoiser's products run in bfloat16 (CPU only; CUDA samples in float32)."""
    if device.type != "cpu":
        return False
    return sampling.precision == "bfloat16" or (sampling.precision == "auto" and cpu_has_native_bf16())


@dataclass
class StepContext:
    """What `DiffusionGenerator._step_context` prepares once per sampling call."""

    f_part: torch.Tensor  # [B K, width] the features' part of the stem, with its bias
    w_x: torch.Tensor  # [grasp_dim, width] the stem's x block
    w_t: torch.Tensor  # [time_dim, width] the stem's time block
    trunk: Callable[[torch.Tensor], torch.Tensor]  # the denoiser after its stem
    time_part: dict[int, torch.Tensor]  # step -> [width], filled as steps are first met


def ddim_timesteps(trained_steps: int, steps: int) -> list[int]:
    """A strictly decreasing subsequence of [T, ..., 0] from T to 0, quadratically spaced (dense
    near 0), with at most ``steps`` + 1 entries (fewer where rounding merges steps)."""
    n = min(steps, trained_steps)
    ts = [round(trained_steps * ((n - i) / n) ** 2) for i in range(n + 1)]
    return list(dict.fromkeys(ts))


def cosine_alpha_bar(steps: int, s: float = 0.008) -> torch.Tensor:
    """[T + 1] cumulative signal fractions, alpha_bar(0) = 1 (Nichol & Dhariwal's schedule,
    betas capped at 0.999)."""
    t = torch.arange(steps + 1, dtype=torch.float64) / steps
    f = torch.cos((t + s) / (1 + s) * math.pi / 2) ** 2
    ab = f / f[0]
    betas = (1 - ab[1:] / ab[:-1]).clamp(max=0.999)
    return torch.cat([torch.ones(1, dtype=torch.float64), torch.cumprod(1 - betas, 0)])


@register_model("diffusion")
class DiffusionGenerator(GraspGenerator):
    config_cls = DiffusionConfig
    config: DiffusionConfig

    def __init__(
        self, config: DiffusionConfig | None = None, sampling: DiffusionSampling | None = None
    ) -> None:
        super().__init__(config)
        c = self.config
        if sampling is None:  # a distilled student samples on its own grid, first order
            sampling = (
                DiffusionSampling(steps=c.distilled_steps, order=1)
                if c.distilled_steps
                else DiffusionSampling()
            )
        self.sampling = sampling
        self.denoiser = ResMLP(c.width + c.grasp_dim + c.time_dim, c.grasp_dim, c.width, c.blocks, c.dropout)
        ab = cosine_alpha_bar(c.steps)
        self.register_buffer("alpha_bar", ab.to(torch.float32), persistent=False)

    alpha_bar: torch.Tensor

    def _eps(self, features: torch.Tensor, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return self.denoiser(torch.cat([features, x, timestep_embedding(t, self.config.time_dim)], -1))

    def _step_context(self, features: torch.Tensor, k: int) -> StepContext:
        """What every sampling step shares, for features [B, W] and K samples each: the
        denoiser's stem on ``[features, x, emb(t)]`` taken apart by input block, i.e. the
        features' part with the bias [B K, width], the x block's weight [grasp_dim, width] and
        the time block's weight [time_dim, width]. Features and t do not change within a step
        (t is the same for the whole batch), so per step only ``x`` meets a matrix. The rest of
        the denoiser runs as `MixedTrunk` where sampling is in bfloat16."""
        c = self.config
        W, D, B = c.width, c.grasp_dim, features.shape[0]
        w = self.denoiser.stem.weight  # [width, W + D + time_dim]
        f_part = torch.addmm(self.denoiser.stem.bias, features, w[:, :W].t())
        f_part = f_part[:, None].expand(B, k, c.width).reshape(B * k, c.width)
        bf16 = sampling_in_bfloat16(self.sampling, features.device) and MixedTrunk.applies(self.denoiser)
        trunk = self.denoiser.mixed_trunk(torch.bfloat16) if bf16 else self.denoiser.trunk
        return StepContext(f_part, w[:, W : W + D].t(), w[:, W + D :].t(), trunk, {})

    def _time_parts(self, ctx: StepContext, ts: list[int]) -> None:
        """Fill ``ctx.time_part`` for the steps ts in one product."""
        emb = timestep_embedding(torch.tensor(ts, device=ctx.f_part.device), self.config.time_dim)
        for t, row in zip(ts, emb @ ctx.w_t, strict=True):
            ctx.time_part[t] = row

    def _step_eps(self, ctx: StepContext, x: torch.Tensor, t: int) -> torch.Tensor:
        """`_eps` at step t for the whole batch x [B K, D] (equal to it up to float rounding)."""
        if t not in ctx.time_part:
            self._time_parts(ctx, [t])
        h = torch.addmm(ctx.f_part + ctx.time_part[t], x, ctx.w_x)
        return ctx.trunk(h).float()

    def loss(
        self, bps: torch.Tensor, grasps: torch.Tensor, labels: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        bps = self.check_bps(bps)
        x0 = self.grasp_norm(self.check_grasps(grasps, len(bps)))
        B = len(x0)
        t = torch.randint(1, self.config.steps + 1, (B,), device=x0.device)
        ab = self.alpha_bar[t][:, None]
        eps = torch.randn_like(x0)
        xt = ab.sqrt() * x0 + (1 - ab).sqrt() * eps
        mse = (self._eps(self.encode_bps(bps), xt, t) - eps).square().sum(-1).mean()
        return {"loss": mse, "eps_mse": mse}

    def _sample_normalized(
        self, features: torch.Tensor, k: int, generator: torch.Generator | None
    ) -> torch.Tensor:
        if self.sampling.method == "ddim":
            x = self._sample_ddim(features, k, generator, self.sampling.steps, self.sampling.order)
        else:
            x = self._sample_ddpm(features, k, generator)
        return x.float()

    def _sample_ddim(
        self,
        features: torch.Tensor,
        k: int,
        generator: torch.Generator | None,
        steps: int,
        order: int,
        trace: list[torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """DDIM / DPM-Solver++(2M) from noise; ``trace`` (if given) receives the state [B K, D]
        at every grid time, the noise first and the sample last (for distillation)."""
        c = self.config
        B = features.shape[0]
        ctx = self._step_context(features, k)
        x = randn((B * k, c.grasp_dim), generator, features.device)
        ab = self.alpha_bar.double().tolist()  # the step coefficients as Python floats
        ts = ddim_timesteps(c.steps, steps)
        self._time_parts(ctx, ts[:-1])
        x0_prev, h_prev = None, 0.0
        for t, t_next in zip(ts[:-1], ts[1:], strict=True):
            if trace is not None:
                trace.append(x.clone())
            eps = self._step_eps(ctx, x, t)
            a, s = math.sqrt(ab[t]), math.sqrt(1 - ab[t])
            if c.distilled_steps and t == c.steps:  # a student reads its first output as x_0
                x0 = eps.clamp(-c.clip_x0, c.clip_x0)
            else:
                x0 = (x - s * eps).div_(a).clamp_(-c.clip_x0, c.clip_x0)
            if t_next == 0:
                x = x0
                break
            a_n, s_n = math.sqrt(ab[t_next]), math.sqrt(1 - ab[t_next])
            h = math.log(a_n / s_n) - math.log(a / s)  # log-SNR step (> 0)
            d = x0
            if order == 2 and x0_prev is not None:
                w = h_prev / h
                d = ((1 + 0.5 / w) * x0 - (0.5 / w) * x0_prev).clamp_(-c.clip_x0, c.clip_x0)
            # x_next = a_n x0 + s_n eps(x0): the DDIM update, written in x_0 and log-SNR
            x = (s_n / s) * x + (a_n * (1 - math.exp(-h))) * d
            x0_prev, h_prev = x0, h
        if trace is not None:
            trace.append(x.clone())
        return x.reshape(B, k, c.grasp_dim)

    def _sample_ddpm(self, features: torch.Tensor, k: int, generator: torch.Generator | None) -> torch.Tensor:
        c = self.config
        B = features.shape[0]
        ctx = self._step_context(features, k)
        x = randn((B * k, c.grasp_dim), generator, features.device)
        ab = self.alpha_bar
        for t in range(c.steps, 0, -1):
            eps = self._step_eps(ctx, x, t)
            x0 = ((x - (1 - ab[t]).sqrt() * eps) / ab[t].sqrt()).clamp(-c.clip_x0, c.clip_x0)
            if t == 1:
                x = x0
                break
            beta = 1 - ab[t] / ab[t - 1]
            # posterior q(x_{t-1} | x_t, x_0): mean from the clipped x_0, variance beta_tilde
            mean = (ab[t - 1].sqrt() * beta / (1 - ab[t])) * x0 + (
                (1 - beta).sqrt() * (1 - ab[t - 1]) / (1 - ab[t])
            ) * x
            var = beta * (1 - ab[t - 1]) / (1 - ab[t])
            x = mean + var.sqrt() * randn(tuple(x.shape), generator, x.device)
        return x.reshape(B, k, c.grasp_dim)

"""Diffusion generator (DDPM, in the manner of DexDiffuser): a noise-prediction network
eps(x_t, t, BPS) trained on standardized grasp vectors; sampling runs the reverse chain from
N(0, I) with the posterior variance, predicted x_0 clipped to a plausible range."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from fpte.errors import ConfigError
from fpte.models.base import ModelConfig, register_model
from fpte.models.generator import GraspGenerator, randn
from fpte.models.layers import ResMLP, timestep_embedding


@dataclass(frozen=True)
class DiffusionConfig(ModelConfig):
    steps: int = 100  # T, diffusion steps (cosine schedule)
    time_dim: int = 64  # sinusoidal embedding of t
    clip_x0: float = 5.0  # predicted x_0 clipped to +- this many standard deviations

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.steps < 2:
            raise ConfigError(f"DiffusionConfig.steps must be >= 2, got {self.steps}")
        if self.time_dim < 2:
            raise ConfigError(f"DiffusionConfig.time_dim must be >= 2, got {self.time_dim}")
        if not self.clip_x0 > 0:
            raise ConfigError(f"DiffusionConfig.clip_x0 must be > 0, got {self.clip_x0}")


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

    def __init__(self, config: DiffusionConfig | None = None) -> None:
        super().__init__(config)
        c = self.config
        self.denoiser = ResMLP(c.width + c.grasp_dim + c.time_dim, c.grasp_dim, c.width, c.blocks, c.dropout)
        ab = cosine_alpha_bar(c.steps)
        self.register_buffer("alpha_bar", ab.to(torch.float32), persistent=False)

    alpha_bar: torch.Tensor

    def _eps(self, features: torch.Tensor, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return self.denoiser(torch.cat([features, x, timestep_embedding(t, self.config.time_dim)], -1))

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
        c = self.config
        B, W = features.shape
        f = features[:, None].expand(B, k, W).reshape(B * k, W)
        x = randn((B * k, c.grasp_dim), generator, features.device)
        ab = self.alpha_bar
        for t in range(c.steps, 0, -1):
            tt = torch.full((B * k,), t, device=x.device, dtype=torch.long)
            eps = self._eps(f, x, tt)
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

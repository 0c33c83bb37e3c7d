"""Mixture density network generator: BPS -> a mixture of M diagonal Gaussians over the
standardized grasp vector, trained by negative log-likelihood; sampling picks a component by
its weight and draws from it (``temperature`` scales the spread)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from fpte.errors import ConfigError
from fpte.models.base import ModelConfig, register_model
from fpte.models.generator import GraspGenerator, randn
from fpte.models.layers import ResMLP


@dataclass(frozen=True)
class MdnConfig(ModelConfig):
    components: int = 16  # M
    min_log_std: float = -5.0  # per-dimension log-std bounds (standardized units)
    max_log_std: float = 1.0
    temperature: float = 1.0  # sampling spread: 1 samples the fitted mixture

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.components < 1:
            raise ConfigError(f"MdnConfig.components must be >= 1, got {self.components}")
        if not self.min_log_std < self.max_log_std:
            raise ConfigError("MdnConfig: min_log_std must be < max_log_std")
        if not self.temperature >= 0:
            raise ConfigError(f"MdnConfig.temperature must be >= 0, got {self.temperature}")


@register_model("mdn")
class MdnGenerator(GraspGenerator):
    config_cls = MdnConfig
    config: MdnConfig

    def __init__(self, config: MdnConfig | None = None) -> None:
        super().__init__(config)
        c = self.config
        self.head = ResMLP(c.width, c.components * (1 + 2 * c.grasp_dim), c.width, c.blocks, c.dropout)

    def mixture(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """features [B, W] -> (log weights [B, M], means [B, M, D], log stds [B, M, D])."""
        c = self.config
        M, D = c.components, c.grasp_dim
        out = self.head(features)
        logits, rest = out[:, :M], out[:, M:].reshape(-1, M, 2, D)
        log_std = rest[:, :, 1].clamp(c.min_log_std, c.max_log_std)  # starts near 0: the data's spread
        return torch.log_softmax(logits, -1), rest[:, :, 0], log_std

    def loss(
        self, bps: torch.Tensor, grasps: torch.Tensor, labels: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        bps = self.check_bps(bps)
        g = self.grasp_norm(self.check_grasps(grasps, len(bps)))
        log_w, mu, log_std = self.mixture(self.encode_bps(bps))
        z = (g[:, None] - mu) / log_std.exp()
        log_n = -0.5 * z.square().sum(-1) - log_std.sum(-1) - 0.5 * g.shape[-1] * math.log(2 * math.pi)
        nll = -torch.logsumexp(log_w + log_n, -1).mean()
        return {"loss": nll, "nll": nll}

    def _sample_normalized(
        self, features: torch.Tensor, k: int, generator: torch.Generator | None
    ) -> torch.Tensor:
        log_w, mu, log_std = self.mixture(features)
        B, M, D = mu.shape
        comp = torch.multinomial(log_w.exp(), k, replacement=True, generator=generator)  # [B, K]
        idx = comp[..., None].expand(B, k, D)
        m, s = mu.gather(1, idx), log_std.gather(1, idx).exp()
        return m + self.config.temperature * s * randn((B, k, D), generator, features.device)

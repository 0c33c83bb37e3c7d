"""Conditional VAE generator (in the manner of FFHNet): encoder q(z | BPS, G), decoder
p(G | BPS, z), prior N(0, I). Sampling decodes prior draws."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from fpte.errors import ConfigError
from fpte.models.base import ModelConfig, register_model
from fpte.models.generator import GraspGenerator, randn
from fpte.models.layers import ResMLP


@dataclass(frozen=True)
class CvaeConfig(ModelConfig):
    latent: int = 8
    kl_weight: float = 0.01  # beta: weight of KL(q(z | BPS, G) || N(0, I)) against reconstruction

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.latent < 1:
            raise ConfigError(f"CvaeConfig.latent must be >= 1, got {self.latent}")
        if not self.kl_weight >= 0:
            raise ConfigError(f"CvaeConfig.kl_weight must be >= 0, got {self.kl_weight}")


@register_model("cvae")
class CvaeGenerator(GraspGenerator):
    config_cls = CvaeConfig
    config: CvaeConfig

    def __init__(self, config: CvaeConfig | None = None) -> None:
        super().__init__(config)
        c = self.config
        self.encoder = ResMLP(c.width + c.grasp_dim, 2 * c.latent, c.width, c.blocks, c.dropout)
        self.decoder = ResMLP(c.width + c.latent, c.grasp_dim, c.width, c.blocks, c.dropout)

    def loss(
        self, bps: torch.Tensor, grasps: torch.Tensor, labels: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        bps = self.check_bps(bps)
        g = self.grasp_norm(self.check_grasps(grasps, len(bps)))
        f = self.encode_bps(bps)
        mu, logvar = self.encoder(torch.cat([f, g], -1)).chunk(2, dim=-1)
        logvar = logvar.clamp(-10.0, 10.0)
        z = mu + torch.randn_like(mu) * (0.5 * logvar).exp()
        g_hat = self.decoder(torch.cat([f, z], -1))
        recon = (g_hat - g).square().sum(-1).mean()
        kl = 0.5 * (mu.square() + logvar.exp() - 1.0 - logvar).sum(-1).mean()
        return {"loss": recon + self.config.kl_weight * kl, "recon": recon, "kl": kl}

    def _sample_normalized(
        self, features: torch.Tensor, k: int, generator: torch.Generator | None
    ) -> torch.Tensor:
        B = features.shape[0]
        z = randn((B, k, self.config.latent), generator, features.device)
        f = features[:, None].expand(B, k, features.shape[-1])
        return self.decoder(torch.cat([f, z], -1))

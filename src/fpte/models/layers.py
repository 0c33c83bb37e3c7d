"""Building blocks shared by the generators and the evaluator.

FFHNet-style residual MLPs: the BPS vector (P = 4096 distances) is projected to ``width`` and
refined by residual blocks; each model then concatenates what it conditions on.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class ResBlock(nn.Module):
    """``x + MLP(x)`` with one hidden layer, pre-activation LayerNorm (stable at any depth)."""

    def __init__(self, width: int, dropout: float = 0.0) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.LayerNorm(width),
            nn.Linear(width, width),
            nn.SiLU(),
            nn.Dropout(dropout),
            nn.Linear(width, width),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.net(x)


class ResMLP(nn.Module):
    """``[..., n_in] -> [..., n_out]``: a linear stem, ``blocks`` residual blocks, a linear head."""

    def __init__(self, n_in: int, n_out: int, width: int, blocks: int, dropout: float = 0.0) -> None:
        super().__init__()
        self.stem = nn.Linear(n_in, width)
        self.blocks = nn.Sequential(*[ResBlock(width, dropout) for _ in range(blocks)])
        self.norm = nn.LayerNorm(width)
        self.head = nn.Linear(width, n_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(torch.nn.functional.silu(self.norm(self.blocks(self.stem(x)))))


class Standardizer(nn.Module):
    """Per-feature ``(x - mean) / std`` with the statistics kept as buffers, so they travel with
    the weights. Fitted once on training data (:meth:`fit`); identity until then."""

    def __init__(self, n: int, min_std: float = 1e-4) -> None:
        super().__init__()
        self.min_std = float(min_std)
        self.register_buffer("mean", torch.zeros(n))
        self.register_buffer("std", torch.ones(n))

    mean: torch.Tensor
    std: torch.Tensor

    @torch.no_grad()
    def fit(self, x: torch.Tensor) -> None:
        """x [A, n] -> statistics over A (float64 accumulation)."""
        x64 = x.detach().to(torch.float64).reshape(-1, self.mean.shape[0])
        self.mean.copy_(x64.mean(0).to(self.mean.dtype))
        self.std.copy_(x64.std(0, correction=0).clamp(min=self.min_std).to(self.std.dtype))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    def inverse(self, z: torch.Tensor) -> torch.Tensor:
        return z * self.std + self.mean


def timestep_embedding(t: torch.Tensor, dim: int, max_period: float = 10_000.0) -> torch.Tensor:
    """t [B] (integer or real diffusion steps) -> [B, dim] sinusoidal features."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    ang = t.to(torch.float32)[:, None] * freqs[None]
    emb = torch.cat([torch.cos(ang), torch.sin(ang)], dim=-1)
    if dim % 2:
        emb = torch.cat([emb, torch.zeros_like(emb[:, :1])], dim=-1)
    return emb

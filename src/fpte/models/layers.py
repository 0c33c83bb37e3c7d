"""Building blocks shared by the generators and the evaluator.

FFHNet-style residual MLPs: the BPS vector (P = 4096 distances) is projected to ``width`` and
refined by residual blocks; each model then concatenates what it conditions on.
"""

from __future__ import annotations

import math
from typing import cast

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
        return self.trunk(self.stem(x))

    def trunk(self, h: torch.Tensor) -> torch.Tensor:
        """Everything after the stem: ``[..., width] -> [..., n_out]``."""
        return self.head(torch.nn.functional.silu(self.norm(self.blocks(h))))

    def mixed_trunk(self, dtype: torch.dtype) -> MixedTrunk:
        """`trunk` for inference with its matrix products in ``dtype`` (e.g. bfloat16 on a CPU
        with bf16 matrix units) and the rest in float32 (see `MixedTrunk`)."""
        return MixedTrunk(self, dtype)


def _parts(block: nn.Module) -> tuple[nn.LayerNorm, nn.Linear, nn.Dropout, nn.Linear]:
    """A `ResBlock`'s layers: norm, first linear, dropout, second linear."""
    net = cast(ResBlock, block).net
    return (
        cast(nn.LayerNorm, net[0]), cast(nn.Linear, net[1]), cast(nn.Dropout, net[3]), cast(nn.Linear, net[4])
    )  # fmt: skip


class MixedTrunk:
    """`ResMLP.trunk` for inference, its weights cast once: the products in ``dtype`` from
    pre-transposed copies, the LayerNorms, activations, biases and residual sums in float32.

    Why not ``torch.autocast``: autocast re-casts every weight on every call and runs each
    layer as a separate bf16 op with a bf16 bias; on the shipped denoiser (width 256, 512 rows)
    a sampling step took 1.30 ms under autocast and 1.16 ms this way, and the float32 one 1.91
    ms (``python benchmarks/bench_diffusion_step.py``). It is also closer to float32 (max
    deviation 0.025 vs autocast's 0.034 there), the sums being exact in float32. Dropout is
    left out: inference only, so the module must be in eval mode or have no dropout."""

    @staticmethod
    def applies(mlp: ResMLP) -> bool:
        """Whether ``mlp`` computes what this does: in eval mode, or with no dropout."""
        return not mlp.training or all(_parts(b)[2].p == 0 for b in mlp.blocks)

    def __init__(self, mlp: ResMLP, dtype: torch.dtype) -> None:
        if not self.applies(mlp):
            raise ValueError("MixedTrunk is for inference: put the model in eval mode first")
        self.dtype = dtype
        self.blocks = []
        for b in mlp.blocks:
            ln, l1, _, l2 = _parts(b)
            w1, w2 = (lin.weight.detach().t().to(dtype).contiguous() for lin in (l1, l2))
            self.blocks.append((ln, w1, l1.bias.detach().float(), w2, l2.bias.detach().float()))
        self.norm = mlp.norm
        self.w_head = mlp.head.weight.detach().t().to(dtype).contiguous()
        self.b_head = mlp.head.bias.detach().float()

    def __call__(self, h: torch.Tensor) -> torch.Tensor:
        """h [N, width] float32 -> [N, n_out] float32."""
        F, dt = torch.nn.functional, self.dtype
        for ln, w1, b1, w2, b2 in self.blocks:
            y = F.layer_norm(h, ln.normalized_shape, ln.weight, ln.bias, ln.eps).to(dt)
            y = torch.mm(y, w1).float().add_(b1)
            F.silu(y, inplace=True)
            h = torch.mm(y.to(dt), w2).float().add_(b2).add_(h)
        y = F.silu(self.norm(h)).to(dt)
        return torch.mm(y, self.w_head).float().add_(self.b_head)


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

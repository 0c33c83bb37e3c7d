"""Hard negatives for the evaluator: successful grasps moved a little, labelled failures.

The paper perturbs positives by up to +-5 cm and +-60 degrees per axis. Here the position moves
by a uniform offset per object-frame axis, and the hand turns about its own x, y, z axes by
uniform angles (R' = R Rx(a) Ry(b) Rz(c)); the joints are kept.
"""

from __future__ import annotations

import torch


def gram_schmidt(r6: torch.Tensor) -> torch.Tensor:
    """[..., 6] (two columns, stacked) -> [..., 3, 3] rotation matrices."""
    a, b = r6[..., :3], r6[..., 3:6]
    x = torch.nn.functional.normalize(a, dim=-1)
    y = torch.nn.functional.normalize(b - (x * b).sum(-1, keepdim=True) * x, dim=-1)
    return torch.stack([x, y, torch.cross(x, y, dim=-1)], dim=-1)


def _axis_rotations(angles: torch.Tensor) -> torch.Tensor:
    """angles [B, 3] -> Rx(a) Ry(b) Rz(c) [B, 3, 3]."""
    c, s = angles.cos(), angles.sin()
    one, zero = torch.ones_like(c[:, 0]), torch.zeros_like(c[:, 0])
    rx = torch.stack([one, zero, zero, zero, c[:, 0], -s[:, 0], zero, s[:, 0], c[:, 0]], -1).view(-1, 3, 3)
    ry = torch.stack([c[:, 1], zero, s[:, 1], zero, one, zero, -s[:, 1], zero, c[:, 1]], -1).view(-1, 3, 3)
    rz = torch.stack([c[:, 2], -s[:, 2], zero, s[:, 2], c[:, 2], zero, zero, zero, one], -1).view(-1, 3, 3)
    return rx @ ry @ rz


def perturb_grasps(
    grasps: torch.Tensor,
    max_shift: float = 0.05,
    max_angle_deg: float = 60.0,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """grasps [B, D] raw grasp vectors -> [B, D] perturbed copies (orthonormal 6D part)."""
    B = grasps.shape[0]
    dev = grasps.device
    u = torch.rand((B, 6), generator=generator, device=dev) * 2 - 1
    R = gram_schmidt(grasps[:, 3:9]) @ _axis_rotations(u[:, 3:] * (max_angle_deg * torch.pi / 180))
    out = grasps.clone()
    out[:, :3] = grasps[:, :3] + u[:, :3] * max_shift
    out[:, 3:6], out[:, 6:9] = R[..., 0], R[..., 1]
    return out

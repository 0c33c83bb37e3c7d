"""Hard negatives stay within the paper's ranges, keep the joints and give proper rotations."""

from __future__ import annotations

import numpy as np
import torch

from fpte.grasp.frames import matrix_from_rotation_6d
from fpte.models import perturb_grasps
from fpte.models.hard_negatives import gram_schmidt


def _grasps(n: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    v = torch.randn(n, 41, generator=g)
    R = gram_schmidt(v[:, 3:9])
    v[:, 3:6], v[:, 6:9] = R[..., 0], R[..., 1]
    return v


def test_gram_schmidt_matches_numpy_frames() -> None:
    r6 = torch.randn(50, 6, dtype=torch.float64)
    np.testing.assert_allclose(gram_schmidt(r6).numpy(), matrix_from_rotation_6d(r6.numpy()), atol=1e-12)


def test_perturbation_ranges() -> None:
    g = _grasps(4000)
    out = perturb_grasps(g, 0.05, 60.0, torch.Generator().manual_seed(1))
    shift = (out[:, :3] - g[:, :3]).abs()
    assert float(shift.max()) <= 0.05 + 1e-6 and float(shift.max()) > 0.045  # fills the range
    assert torch.equal(out[:, 9:], g[:, 9:])
    R0, R1 = gram_schmidt(g[:, 3:9]), gram_schmidt(out[:, 3:9])
    np.testing.assert_allclose(out[:, 3:6].numpy(), R1[..., 0].numpy(), atol=1e-6)  # orthonormal already
    rel = (R0.transpose(1, 2) @ R1).double()  # = Rx(a) Ry(b) Rz(c) in the hand frame
    b = torch.asin(rel[:, 0, 2].clamp(-1, 1))
    a = torch.atan2(-rel[:, 1, 2], rel[:, 2, 2])
    c = torch.atan2(-rel[:, 0, 1], rel[:, 0, 0])
    ang = torch.stack([a, b, c], -1).abs() * 180 / torch.pi
    assert float(ang.max()) <= 60.0 + 1e-3 and float(ang.max()) > 58.0
    assert float(ang.mean()) > 25.0  # uniform in +-60 has mean |angle| 30

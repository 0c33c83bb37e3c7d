"""The two-mode synthetic grasp problem that the learning, distillation and teaching tests share:
two object kinds (a BPS pattern and its mirror), each grasped at two palm positions."""

from __future__ import annotations

import numpy as np
import torch

from fpte.models import TrainingData

P, H = 16, 2
D = 9 + 2 * H
SMALL = {"n_bps": P, "n_hand": H, "width": 64, "blocks": 2, "bps_blocks": 1}
# measured near-mode shares (sum over both modes): cvae 0.63-0.67 at 80 epochs, diffusion
# 0.40-0.41 at 150, mdn 0.97-0.99 at 60; the diffusion model needs the most steps
EPOCHS = {"cvae": 60, "diffusion": 150, "mdn": 60}
MODES = np.array([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])  # two palm positions per object kind


def two_mode_problem(n_scenes: int, per_scene: int, seed: int) -> TrainingData:
    """Two object kinds (BPS pattern +/-); kind +1 is grasped at MODES, kind -1 at -MODES.
    Rotation, joints: fixed plus noise. Labels: all positive."""
    rng = np.random.default_rng(seed)
    kind = np.where(np.arange(n_scenes) % 2 == 0, 1.0, -1.0)
    pattern = np.where(np.arange(P) < P // 2, 0.15, 0.05)
    bps = np.where(kind[:, None] > 0, pattern, pattern[::-1]) + rng.normal(0, 0.005, (n_scenes, P))
    rows = np.repeat(np.arange(n_scenes), per_scene)
    mode = rng.integers(2, size=len(rows))
    g = np.zeros((len(rows), D))
    g[:, :3] = kind[rows, None] * MODES[mode] + rng.normal(0, 0.005, (len(rows), 3))
    g[:, 3:9] = [1, 0, 0, 0, 1, 0]
    g[:, 3:9] += rng.normal(0, 0.02, (len(rows), 6))
    g[:, 9:] = 0.5 + rng.normal(0, 0.05, (len(rows), 2 * H))
    return TrainingData(
        torch.tensor(bps, dtype=torch.float32)[:, None],
        torch.from_numpy(rows),
        torch.tensor(g, dtype=torch.float32),
        torch.ones(len(rows)),
    )


def mode_shares(model: object, bps: torch.Tensor, sign: float) -> tuple[float, float, float]:
    """Shares of 400 samples near mode 0, near mode 1 (within 3 cm), and on the wrong object."""
    x = model.sample(bps[None], 400, torch.Generator().manual_seed(0))[0, :, :3].numpy()  # type: ignore[attr-defined]
    d = np.linalg.norm(x[:, None] - sign * MODES[None], axis=-1)
    wrong = np.linalg.norm(x[:, None] + sign * MODES[None], axis=-1).min(1) < 0.03
    return float((d[:, 0] < 0.03).mean()), float((d[:, 1] < 0.03).mean()), float(wrong.mean())

"""The generator interface: BPS of one observed cloud in, K grasps in the object frame out."""

from __future__ import annotations

from abc import abstractmethod
from typing import ClassVar

import numpy as np
import numpy.typing as npt
import torch

from fpte.errors import ConfigError, ShapeError
from fpte.grasp import Grasps
from fpte.models.base import GraspModel, ModelKind


class GraspGenerator(GraspModel):
    """A conditional generative model of successful grasps ``p(G | BPS)``."""

    kind: ClassVar[ModelKind] = "generator"

    @abstractmethod
    def _sample_normalized(
        self, features: torch.Tensor, k: int, generator: torch.Generator | None
    ) -> torch.Tensor:
        """features [B, width] -> [B, K, D] grasp vectors in standardized units."""

    @torch.no_grad()
    def sample(self, bps: torch.Tensor, k: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """bps [B, P] -> [B, K, D] raw grasp vectors (object frame; the 6D rotation part is not
        orthonormal yet: `Grasps.from_vector` makes it so). Runs in eval mode."""
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
            raise ConfigError(f"k (grasps per scene) must be an int >= 1, got {k!r}")
        bps = self.check_bps(bps).to(self.device)
        was_training = self.training
        self.eval()
        try:
            z = self._sample_normalized(self.encode_bps(bps), int(k), generator)
        finally:
            self.train(was_training)
        return self.grasp_norm.inverse(z)

    def propose(
        self,
        bps: npt.ArrayLike,
        k: int,
        seed: int | None = None,
        hand_limits: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> Grasps:
        """One scene's K proposals: bps [P] -> `Grasps` (object frame). ``hand_limits`` (lo, hi)
        [H] clips theta_p and theta_g into the hand's joint limits."""
        arr = np.asarray(bps, dtype=np.float32)
        if arr.ndim != 1:
            raise ShapeError(
                f"bps: expected one scene's vector of shape ({self.config.n_bps},), got {arr.shape}"
            )
        gen = None
        if seed is not None:
            gen = torch.Generator(device=self.device)
            gen.manual_seed(int(seed))
        v = self.sample(torch.from_numpy(arr)[None], k, gen)[0].cpu().numpy().astype(np.float64)
        return Grasps.from_vector(clip_hand_joints(v, self.config.n_hand, hand_limits), self.config.n_hand)


def clip_hand_joints(
    v_KD: np.ndarray, n_hand: int, hand_limits: tuple[np.ndarray, np.ndarray] | None
) -> np.ndarray:
    """Grasp vectors [K, 9 + 2H] with theta_p and theta_g clipped into ``hand_limits`` (lo, hi)
    [H], in place (unchanged without limits)."""
    if hand_limits is None:
        return v_KD
    lo, hi = (np.asarray(a, dtype=float) for a in hand_limits)
    if lo.shape != (n_hand,) or hi.shape != (n_hand,):
        raise ShapeError(f"hand_limits: expected two arrays of shape ({n_hand},), got {lo.shape}, {hi.shape}")
    v_KD[:, 9 : 9 + n_hand] = np.clip(v_KD[:, 9 : 9 + n_hand], lo, hi)
    v_KD[:, 9 + n_hand :] = np.clip(v_KD[:, 9 + n_hand :], lo, hi)
    return v_KD


def randn(shape: tuple[int, ...], generator: torch.Generator | None, device: torch.device) -> torch.Tensor:
    """Standard normal noise from ``generator`` (the global RNG when None) on ``device``."""
    return torch.randn(shape, generator=generator, device=device)

"""The evaluator: p(success | BPS, G), trained with cross-entropy on successes, failures and
hard negatives (`hard_negatives.py`). FPTE applies it to the grasp at each trajectory's
terminal configuration.

Its probabilities are calibrated after training by temperature scaling (`calibration.py`): the
logit is divided by ``temperature``, a buffer fitted on held-out data and stored with the
weights (1 until fitted)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import numpy.typing as npt
import torch

from fpte.errors import ConfigError, ShapeError
from fpte.grasp import Grasps
from fpte.models.base import GraspModel, ModelConfig, ModelKind, register_model
from fpte.models.hard_negatives import perturb_grasps
from fpte.models.layers import ResMLP


@dataclass(frozen=True)
class EvaluatorConfig(ModelConfig):
    hard_negatives: float = 0.5  # hard negatives per positive of a batch (0: none)
    hard_negative_shift: float = 0.05  # m, per axis
    hard_negative_angle_deg: float = 60.0  # per axis

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.hard_negatives >= 0:
            raise ConfigError(f"EvaluatorConfig.hard_negatives must be >= 0, got {self.hard_negatives}")
        if not (self.hard_negative_shift >= 0 and self.hard_negative_angle_deg >= 0):
            raise ConfigError("EvaluatorConfig: hard-negative ranges must be >= 0")


@register_model("evaluator")
class GraspEvaluator(GraspModel):
    kind: ClassVar[ModelKind] = "evaluator"
    config_cls = EvaluatorConfig
    config: EvaluatorConfig

    def __init__(self, config: EvaluatorConfig | None = None) -> None:
        super().__init__(config)
        c = self.config
        self.head = ResMLP(c.width + c.grasp_dim, 1, c.width, c.blocks, c.dropout)
        self.register_buffer("temperature", torch.ones(1))
        # the decision's confidence: `score` divides the calibrated logit by this too, fitted
        # on the val scenes' *chosen* grasps (`fit_choice_temperature`); 1 until fitted
        self.register_buffer("choice_temperature", torch.ones(1))

    temperature: torch.Tensor
    choice_temperature: torch.Tensor

    def set_choice_temperature(self, value: float) -> None:
        if not (np.isfinite(value) and value > 0):
            raise ConfigError(f"evaluator choice temperature must be a positive number, got {value}")
        self.choice_temperature.fill_(float(value))

    def set_temperature(self, value: float) -> None:
        if not (np.isfinite(value) and value > 0):
            raise ConfigError(f"evaluator temperature must be a positive number, got {value}")
        self.temperature.fill_(float(value))

    def logits(self, bps: torch.Tensor, grasps: torch.Tensor) -> torch.Tensor:
        """bps [B, P] and grasps [B, D] -> [B] logits of success (calibrated: divided by the
        fitted temperature)."""
        return self.raw_logits(bps, grasps) / self.temperature

    def raw_logits(self, bps: torch.Tensor, grasps: torch.Tensor) -> torch.Tensor:
        """The network's logits before temperature scaling."""
        bps = self.check_bps(bps)
        g = self.grasp_norm(self.check_grasps(grasps, len(bps)))
        return self.head(torch.cat([self.encode_bps(bps), g], -1))[:, 0]

    def scene_logits(self, bps: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
        """One scene's scorer: bps [P] is encoded once; the returned function maps grasps
        [B, D] to [B] calibrated logits, differentiable in the grasps (evaluator-guided
        refinement). Use it in eval mode."""
        with torch.no_grad():
            enc = self.encode_bps(self.check_bps(bps.reshape(1, -1)))

        def logits(grasps: torch.Tensor) -> torch.Tensor:
            g = self.grasp_norm(self.check_grasps(grasps, len(grasps)))
            return self.head(torch.cat([enc.expand(len(g), -1), g], -1))[:, 0] / self.temperature

        return logits

    def loss(
        self, bps: torch.Tensor, grasps: torch.Tensor, labels: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        if labels is None:
            raise ConfigError("the evaluator's loss needs labels")
        c = self.config
        y = labels.to(torch.float32).reshape(-1)
        if y.shape[0] != grasps.shape[0]:
            raise ShapeError(f"labels: {y.shape[0]} for {grasps.shape[0]} grasps")
        pos = torch.nonzero(y > 0.5).flatten()
        n_hard = int(round(c.hard_negatives * len(pos)))
        if n_hard:
            pick = pos[torch.randint(len(pos), (n_hard,), device=pos.device)]
            hard = perturb_grasps(grasps[pick], c.hard_negative_shift, c.hard_negative_angle_deg)
            bps = torch.cat([bps, bps[pick]])
            grasps = torch.cat([grasps, hard])
            y = torch.cat([y, torch.zeros(n_hard, device=y.device)])
        logit = self.logits(bps, grasps)
        bce = torch.nn.functional.binary_cross_entropy_with_logits(logit, y)
        return {"loss": bce, "bce": bce}

    @torch.no_grad()
    def predict(self, bps: torch.Tensor, grasps: torch.Tensor) -> torch.Tensor:
        """bps [B, P] (or [P], shared by all rows) and grasps [B, D] -> [B] success
        probabilities, in eval mode."""
        if bps.ndim == 1:
            bps = bps[None].expand(grasps.shape[0], -1)
        was_training = self.training
        self.eval()
        try:
            return torch.sigmoid(self.logits(bps.to(self.device), grasps.to(self.device)))
        finally:
            self.train(was_training)

    def score(self, bps: npt.ArrayLike, grasps: Grasps) -> np.ndarray:
        """One scene: bps [P] and K `Grasps` (object frame) -> [K] success probabilities, as
        the pipelines rank, report and abstain by them: `predict`'s calibrated logit further
        divided by ``choice_temperature`` (a monotone map, so no ranking changes; it makes the
        chosen grasp's score mean what it says, where selecting the best of many shifts it)."""
        arr = np.asarray(bps, dtype=np.float32)
        if arr.ndim != 1:
            raise ShapeError(
                f"bps: expected one scene's vector of shape ({self.config.n_bps},), got {arr.shape}"
            )
        if not isinstance(grasps, Grasps):
            raise ShapeError(f"grasps: expected a fpte.grasp.Grasps, got {type(grasps).__name__}")
        v = torch.from_numpy(grasps.to_vector().astype(np.float32))
        p = self.predict(torch.from_numpy(arr), v).cpu().numpy().astype(np.float64)
        tc = float(self.choice_temperature)
        if tc == 1.0:
            return p
        z = np.log(np.clip(p, 1e-12, 1.0)) - np.log(np.clip(1.0 - p, 1e-12, 1.0))
        return np.asarray(1.0 / (1.0 + np.exp(-z / tc)))

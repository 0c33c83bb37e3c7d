"""The learned models' common ground: configs, input checks, the registry.

Dimension names (as everywhere in fpte): B scenes (or attempts in a training batch), K grasps
per scene, P basis points, D = 9 + 2H grasp-vector length (`fpte.grasp.Grasps.to_vector`:
position 3, 6D rotation 6, theta_p H, theta_g H; object frame).

Every model standardizes its inputs with statistics fitted on training data
(:meth:`GraspModel.fit_normalizers`) and kept as buffers, so a weights file is self-contained.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, TypeVar

import numpy as np
import torch
from torch import nn

from fpte._registry import Registry
from fpte.errors import ConfigError, NonFiniteError, ShapeError
from fpte.models.layers import ResMLP, Standardizer

ModelKind = Literal["generator", "evaluator"]


@dataclass(frozen=True)
class ModelConfig:
    """Sizes shared by every model; subclasses add their own fields."""

    n_bps: int = 4096  # P, the basis point count of the BPS encoding
    n_hand: int = 16  # H, hand joints (Allegro)
    width: int = 256  # hidden width of every residual MLP
    bps_blocks: int = 2  # residual blocks of the BPS encoder
    blocks: int = 3  # residual blocks of the model's own MLP(s)
    dropout: float = 0.0

    def __post_init__(self) -> None:
        for f in ("n_bps", "width"):
            if int(getattr(self, f)) < 1:
                raise ConfigError(f"{type(self).__name__}.{f} must be >= 1, got {getattr(self, f)}")
        for f in ("n_hand", "bps_blocks", "blocks"):
            if int(getattr(self, f)) < 0:
                raise ConfigError(f"{type(self).__name__}.{f} must be >= 0, got {getattr(self, f)}")
        if not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"{type(self).__name__}.dropout must be in [0, 1), got {self.dropout}")

    @property
    def grasp_dim(self) -> int:
        return 9 + 2 * self.n_hand

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls: type[_C], d: dict[str, Any]) -> _C:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f"{cls.__name__}: unknown fields {unknown}; known: {sorted(names)}")
        return cls(**d)


_C = TypeVar("_C", bound=ModelConfig)


class GraspModel(nn.Module, ABC):
    """A BPS-conditioned model of grasps. Subclasses set ``config_cls`` and ``kind`` and are
    registered by name with :func:`register_model`."""

    name: ClassVar[str] = ""
    kind: ClassVar[ModelKind]
    config_cls: ClassVar[type[ModelConfig]] = ModelConfig

    def __init__(self, config: ModelConfig | None = None) -> None:
        super().__init__()
        cfg = config if config is not None else self.config_cls()
        if not isinstance(cfg, self.config_cls):
            raise ConfigError(
                f"{type(self).__name__} needs a {self.config_cls.__name__}, got {type(cfg).__name__}"
            )
        self.config = cfg
        self.bps_norm = Standardizer(cfg.n_bps)
        self.grasp_norm = Standardizer(cfg.grasp_dim)
        self.bps_encoder = ResMLP(cfg.n_bps, cfg.width, cfg.width, cfg.bps_blocks, cfg.dropout)

    # ------------------------------------------------------------------ inputs
    def fit_normalizers(self, bps: torch.Tensor, grasps: torch.Tensor) -> None:
        """Fit the input statistics: bps [S, P] (one row per scene), grasps [A, D]."""
        self.check_bps(bps)
        self.check_grasps(grasps)
        self.bps_norm.fit(bps)
        self.grasp_norm.fit(grasps)

    def check_bps(self, bps: torch.Tensor) -> torch.Tensor:
        """bps [B, P] -> itself (float32); a clear error for anything else."""
        P = self.config.n_bps
        if not isinstance(bps, torch.Tensor) or bps.ndim != 2 or bps.shape[1] != P:
            got = tuple(bps.shape) if isinstance(bps, torch.Tensor | np.ndarray) else type(bps).__name__
            raise ShapeError(f"bps: expected a tensor of shape (B, {P}), got {got}")
        if not bool(torch.isfinite(bps).all()):
            raise NonFiniteError("bps: holds NaN or infinite values")
        return bps.to(torch.float32)

    def check_grasps(self, grasps: torch.Tensor, batch: int | None = None) -> torch.Tensor:
        """grasps [B, D] -> itself (float32); with ``batch``, B must equal it."""
        D = self.config.grasp_dim
        if not isinstance(grasps, torch.Tensor) or grasps.ndim != 2 or grasps.shape[1] != D:
            got = (
                tuple(grasps.shape)
                if isinstance(grasps, torch.Tensor | np.ndarray)
                else type(grasps).__name__
            )
            raise ShapeError(
                f"grasps: expected a tensor of shape (B, {D}) (9 + 2H, H = {self.config.n_hand}), got {got}"
            )
        if batch is not None and grasps.shape[0] != batch:
            raise ShapeError(f"grasps: {grasps.shape[0]} rows for {batch} BPS rows")
        if not bool(torch.isfinite(grasps).all()):
            raise NonFiniteError("grasps: holds NaN or infinite values")
        return grasps.to(torch.float32)

    def encode_bps(self, bps: torch.Tensor) -> torch.Tensor:
        """bps [B, P] (raw distances) -> features [B, width]."""
        return self.bps_encoder(self.bps_norm(bps))

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    # ------------------------------------------------------------------ training
    @abstractmethod
    def loss(
        self, bps: torch.Tensor, grasps: torch.Tensor, labels: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """One training objective on a batch: bps [B, P], grasps [B, D], labels [B] (1 = success;
        generators see positives only and ignore it). Returns named terms; ``"loss"`` is the one
        to minimise."""


_REGISTRY: Registry[type[GraspModel]] = Registry("model")
_M = TypeVar("_M", bound=type[GraspModel])


def register_model(name: str) -> Callable[[_M], _M]:
    return _REGISTRY.register(name)  # type: ignore[return-value]


def available_models(kind: ModelKind | None = None) -> list[str]:
    """Registered model names (optionally of one kind), sorted."""
    import fpte.models  # noqa: F401  (registers the built-in models)

    return [n for n, c in _REGISTRY.items() if kind is None or c.kind == kind]


def model_class(name: str) -> type[GraspModel]:
    available_models()
    return _REGISTRY.get(name)


def make_model(name: str, config: ModelConfig | None = None, **overrides: Any) -> GraspModel:
    """A fresh (untrained) model by name; ``overrides`` replace fields of its default config."""
    cls = model_class(name)
    if config is not None and overrides:
        config = dataclasses.replace(config, **overrides)
    elif overrides:
        config = cls.config_cls(**overrides)
    return cls(config)

"""The weights shipped with fpte, trained here on fpte's own data (see docs/models.md)."""

from __future__ import annotations

from pathlib import Path

import torch

from fpte.errors import ModelError
from fpte.models.base import GraspModel, ModelKind
from fpte.models.weights import load_model

PRETRAINED_DIR = Path(__file__).resolve().parents[1] / "assets" / "models"


def available_pretrained() -> list[str]:
    """Names of the shipped model files (``cvae``, ``evaluator``, ...)."""
    return sorted(p.stem for p in PRETRAINED_DIR.glob("*.safetensors"))


def pretrained_path(name: str) -> Path:
    p = PRETRAINED_DIR / f"{name}.safetensors"
    if not p.is_file():
        have = ", ".join(available_pretrained()) or "none"
        raise ModelError(
            f"no shipped weights for {name!r} (shipped: {have}); train one with `fpte train {name}`"
        )
    return p


def load_pretrained(
    name: str, kind: ModelKind | None = None, device: str | torch.device = "cpu"
) -> GraspModel:
    """The shipped model ``name``, in eval mode."""
    return load_model(pretrained_path(name), kind=kind, device=device)

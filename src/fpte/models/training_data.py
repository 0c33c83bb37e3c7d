"""Training tensors from a dataset directory, with optional point-cloud augmentation.

BPS rows are kept once per scene (``bps [S, V, P]``; variant 0 is the stored encoding, variants
1..V-1 re-encode the stored cloud after jitter and point dropout, the paper's "point-cloud
perturbations"), and every attempt points at its scene (``scene_row [A]``).
"""

from __future__ import annotations

import os
from collections.abc import Collection
from dataclasses import dataclass

import numpy as np
import torch

from fpte.bps import BasisPointSet
from fpte.data.dataset import GraspChoice, GraspDataset
from fpte.errors import ConfigError, DataError


@dataclass(frozen=True)
class AugmentConfig:
    variants: int = 0  # perturbed encodings per scene, beside the stored one
    noise_std: float = 0.002  # m, Gaussian jitter of every cloud point
    dropout: float = 0.2  # fraction of cloud points removed
    seed: int = 0

    def __post_init__(self) -> None:
        if self.variants < 0:
            raise ConfigError(f"AugmentConfig.variants must be >= 0, got {self.variants}")
        if not self.noise_std >= 0:
            raise ConfigError(f"AugmentConfig.noise_std must be >= 0, got {self.noise_std}")
        if not 0 <= self.dropout < 1:
            raise ConfigError(f"AugmentConfig.dropout must be in [0, 1), got {self.dropout}")


@dataclass
class TrainingData:
    """In-memory training tensors (float32)."""

    bps: torch.Tensor  # [S, V, P]
    scene_row: torch.Tensor  # [A] int64 into bps
    grasps: torch.Tensor  # [A, D]
    labels: torch.Tensor  # [A] 1.0 = success

    def __post_init__(self) -> None:
        A = len(self.labels)
        if (
            self.bps.ndim != 3
            or self.grasps.ndim != 2
            or self.scene_row.shape != (A,)
            or len(self.grasps) != A
        ):
            raise DataError(
                f"TrainingData: inconsistent shapes bps {tuple(self.bps.shape)}, scene_row "
                f"{tuple(self.scene_row.shape)}, grasps {tuple(self.grasps.shape)}, "
                f"labels {tuple(self.labels.shape)}"
            )
        if A and (int(self.scene_row.min()) < 0 or int(self.scene_row.max()) >= len(self.bps)):
            raise DataError("TrainingData: scene_row points outside bps")

    def __len__(self) -> int:
        return int(len(self.labels))

    @property
    def n_scenes(self) -> int:
        return int(self.bps.shape[0])

    @property
    def positive_rate(self) -> float:
        return float(self.labels.mean()) if len(self) else float("nan")

    def positives(self) -> TrainingData:
        """Only the successful attempts (what a generator learns from)."""
        keep = self.labels > 0.5
        return TrainingData(self.bps, self.scene_row[keep], self.grasps[keep], self.labels[keep])

    def batch(
        self, idx: torch.Tensor, variant: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Rows idx [B] -> (bps [B, P], grasps [B, D], labels [B]); ``variant`` [B] picks the
        BPS variant of each row (default: the stored one)."""
        v = torch.zeros_like(idx) if variant is None else variant
        return self.bps[self.scene_row[idx], v], self.grasps[idx], self.labels[idx]

    @classmethod
    def concat(cls, parts: Collection[TrainingData]) -> TrainingData:
        """One data set of several (e.g. two jobs' directories): scenes and attempts appended
        in order; every part must have the same BPS size, variant count and grasp width."""
        parts = list(parts)
        if not parts:
            raise DataError("TrainingData.concat: no parts")
        shape = (parts[0].bps.shape[1:], parts[0].grasps.shape[1])
        for p in parts[1:]:
            if (p.bps.shape[1:], p.grasps.shape[1]) != shape:
                raise DataError(
                    f"TrainingData.concat: parts differ: bps {tuple(p.bps.shape[1:])} and grasps "
                    f"{p.grasps.shape[1]} vs bps {tuple(shape[0])} and grasps {shape[1]}"
                )
        offsets = np.cumsum([0] + [p.n_scenes for p in parts[:-1]])
        return cls(
            torch.cat([p.bps for p in parts]).contiguous(),
            torch.cat([p.scene_row + int(o) for p, o in zip(parts, offsets, strict=True)]),
            torch.cat([p.grasps for p in parts]),
            torch.cat([p.labels for p in parts]),
        )

    @classmethod
    def from_dataset(
        cls,
        path: str | os.PathLike[str],
        grasp: GraspChoice = "result",
        augment: AugmentConfig | None = None,
        objects: Collection[str] | None = None,
        scene_ids: Collection[int] | None = None,
    ) -> TrainingData:
        """Load a dataset directory (see `fpte.data.GraspDataset` for ``grasp``, ``objects``,
        ``scene_ids``); with ``augment``, add its perturbed encodings."""
        ds = GraspDataset(path, grasp=grasp, objects=objects, scene_ids=scene_ids)
        bps = ds.bps[:, None]
        aug = augment or AugmentConfig()
        if aug.variants:
            clouds = _kept_clouds(ds)
            basis = BasisPointSet.from_config(ds.reader.meta.bps)
            extra = augment_bps(basis, clouds, aug)
            bps = torch.cat([bps, torch.from_numpy(extra)], 1)
        return cls(bps.contiguous(), ds.scene_row.clone(), ds.grasps, ds.labels)


def _kept_clouds(ds: GraspDataset) -> np.ndarray:
    """[S_used, N, 3] object-frame clouds of the dataset's kept scenes, in ``ds.bps`` order."""
    cloud = ds.reader.scenes(["cloud"])["cloud"]
    return np.asarray(cloud[ds.kept_scene_rows.numpy()], dtype=np.float64)


def augment_bps(basis: BasisPointSet, clouds: np.ndarray, cfg: AugmentConfig) -> np.ndarray:
    """clouds [S, N, 3] -> [S, V, P] encodings of V jittered, thinned copies of each cloud."""
    rng = np.random.default_rng(cfg.seed)
    S, N, _ = clouds.shape
    keep_n = max(1, int(round(N * (1 - cfg.dropout))))
    out = np.empty((S, cfg.variants, basis.n_points), dtype=np.float32)
    for v in range(cfg.variants):
        pts = []
        for s in range(S):
            sel = rng.choice(N, keep_n, replace=False) if keep_n < N else np.arange(N)
            pts.append(clouds[s, sel] + rng.normal(0.0, cfg.noise_std, (keep_n, 3)))
        out[:, v] = basis.encode_batch(pts, workers=1)
    return out

"""How close a generator's samples come to grasps known to succeed, per scene.

For each validation scene with stored successes, K samples are drawn from the scene's BPS.
A sample *matches* a stored success when its palm is within ``max_distance`` and its palm
rotation within ``max_angle_deg`` of it. Reported: precision (share of samples that match some
success of their scene), coverage (share of stored successes matched by some sample) and, with
an evaluator, its mean predicted success of the samples. Stored successes are a sparse sample
of the good grasps (the heuristic's proposals that worked), so precision is a lower bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from fpte.errors import DataError
from fpte.models.evaluator import GraspEvaluator
from fpte.models.generator import GraspGenerator
from fpte.models.hard_negatives import gram_schmidt
from fpte.models.training_data import TrainingData


@dataclass(frozen=True)
class SampleQuality:
    scenes: int
    samples_per_scene: int
    precision: float
    coverage: float
    evaluator_mean: float  # NaN without an evaluator
    max_distance: float
    max_angle_deg: float


def _matches(a: torch.Tensor, b: torch.Tensor, max_d: float, max_ang: float) -> torch.Tensor:
    """a [K, D], b [M, D] raw grasp vectors -> [K, M] bool palm pose within both tolerances."""
    d = torch.cdist(a[:, :3], b[:, :3])
    Ra, Rb = gram_schmidt(a[:, 3:9]), gram_schmidt(b[:, 3:9])
    cos = ((torch.einsum("kij,mij->km", Ra, Rb) - 1) / 2).clamp(-1, 1)
    return (d <= max_d) & (torch.rad2deg(torch.arccos(cos)) <= max_ang)


@torch.no_grad()
def sample_quality(
    generator: GraspGenerator,
    data: TrainingData,
    k: int = 64,
    max_scenes: int | None = 200,
    evaluator: GraspEvaluator | None = None,
    max_distance: float = 0.02,
    max_angle_deg: float = 20.0,
    seed: int = 0,
) -> SampleQuality:
    """Precision / coverage of ``generator`` against the successes stored in ``data``."""
    pos = data.positives()
    scenes = torch.unique(pos.scene_row)
    if not len(scenes):
        raise DataError("sample_quality needs scenes with successful attempts")
    if max_scenes is not None:
        scenes = scenes[
            torch.randperm(len(scenes), generator=torch.Generator().manual_seed(seed))[:max_scenes]
        ]
    gen = torch.Generator(device=generator.device).manual_seed(seed)
    matched_samples = matched_pos = n_samples = n_pos = 0
    ev_sum = 0.0
    for s in scenes.tolist():
        bps = data.bps[s, 0][None]
        samples = generator.sample(bps, k, gen)[0].cpu()
        stored = pos.grasps[pos.scene_row == s]
        m = _matches(samples, stored, max_distance, max_angle_deg)
        matched_samples += int(m.any(1).sum())
        matched_pos += int(m.any(0).sum())
        n_samples += k
        n_pos += len(stored)
        if evaluator is not None:
            ev_sum += float(evaluator.predict(bps[0], samples).sum())
    return SampleQuality(
        scenes=len(scenes),
        samples_per_scene=k,
        precision=matched_samples / n_samples,
        coverage=matched_pos / n_pos,
        evaluator_mean=ev_sum / n_samples if evaluator is not None else float("nan"),
        max_distance=max_distance,
        max_angle_deg=max_angle_deg,
    )

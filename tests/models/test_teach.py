"""Evaluator-filtered distillation (`fpte.models.teach`): on the two-mode problem of
test_learning, an evaluator that prefers one mode makes the taught data, and a student trained
on it, keep that mode and drop the other, where the teacher samples both."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from model_helpers import MODES, SMALL, H, mode_shares, two_mode_problem

from fpte.errors import ConfigError, DataError, ShapeError
from fpte.models import GraspEvaluator, GraspGenerator, TrainConfig, make_model, train_model
from fpte.models.teach import TeachConfig, canonical_vectors, teacher_grasps


@pytest.fixture(scope="module")
def models() -> tuple[GraspGenerator, GraspEvaluator, torch.Tensor]:
    torch.manual_seed(0)
    data = two_mode_problem(40, 25, seed=0)
    teacher = make_model("mdn", **SMALL)
    assert isinstance(teacher, GraspGenerator)
    train_model(teacher, data, None, TrainConfig(epochs=60, batch_size=128, lr=2e-3, warmup_steps=20, seed=0))
    # the evaluator's rule: a grasp at the object's mode 0 succeeds, one at mode 1 fails
    kind = torch.where(torch.arange(40) % 2 == 0, 1.0, -1.0)[data.scene_row]
    pos = data.grasps[:, :3].numpy()
    d0 = np.linalg.norm(pos - kind[:, None].numpy() * MODES[0], axis=1)
    d1 = np.linalg.norm(pos - kind[:, None].numpy() * MODES[1], axis=1)
    y = torch.from_numpy((d0 < d1).astype(np.float32))
    labelled = type(data)(data.bps, data.scene_row, data.grasps, y)
    evaluator = make_model("evaluator", **SMALL, hard_negatives=0.0)
    assert isinstance(evaluator, GraspEvaluator)
    cfg = TrainConfig(epochs=40, batch_size=128, lr=2e-3, warmup_steps=20, seed=0)
    train_model(evaluator, labelled, None, cfg)
    return teacher.eval(), evaluator.eval(), data.bps[:, 0]


def test_the_taught_grasps_are_the_best_scored_and_a_student_keeps_only_their_mode(
    models: tuple[GraspGenerator, GraspEvaluator, torch.Tensor],
) -> None:
    teacher, evaluator, bps = models
    t0, t1, _ = mode_shares(teacher, bps[0], +1.0)
    assert t0 > 0.25 and t1 > 0.25  # the teacher samples both modes
    cfg = TeachConfig(samples=64, keep=16, min_score=0.5, batch=8, seed=0)
    data, stats = teacher_grasps(teacher, evaluator, bps, cfg)
    assert stats.observations == len(bps) and stats.kept == len(data) <= 16 * len(bps)
    assert stats.mean_score_kept > stats.mean_score_all
    p = evaluator.predict(data.bps[data.scene_row, 0], data.grasps)
    assert bool((p >= 0.5).all())
    # at most keep rows per observation, each observation's rows its best-scored ones
    counts = torch.bincount(data.scene_row, minlength=len(bps))
    assert int(counts.max()) <= 16
    # the rotations are orthonormal as a planner gets them
    r = data.grasps[:, 3:9].reshape(-1, 2, 3)
    assert torch.allclose(r.norm(dim=-1), torch.ones(len(r), 2), atol=1e-5)
    assert float((r[:, 0] * r[:, 1]).sum(-1).abs().max()) < 1e-5
    student = make_model("cvae", **SMALL)
    assert isinstance(student, GraspGenerator)
    train_model(student, data, None, TrainConfig(epochs=80, batch_size=128, lr=2e-3, warmup_steps=20, seed=0))
    for scene, sign in ((0, +1.0), (1, -1.0)):
        m0, m1, wrong = mode_shares(student, bps[scene], sign)
        assert m0 > 0.4 and m1 < 0.1 and wrong < 0.05, (scene, m0, m1, wrong)


def test_hand_joints_are_clipped_and_bad_input_refused(
    models: tuple[GraspGenerator, GraspEvaluator, torch.Tensor],
) -> None:
    teacher, evaluator, bps = models
    raw = torch.zeros(1, 3, 9 + 2 * H)
    raw[..., 3:9] = torch.tensor([2.0, 0.1, 0, 0.3, 3.0, 0])  # not orthonormal
    raw[..., 9:] = torch.tensor([-5.0, 5.0] * 2)
    v = canonical_vectors(raw, H, (np.array([-1.0, -1.0]), np.array([1.0, 1.0])))
    assert v.shape == raw.shape and bool((v[..., 9:].abs() <= 1.0).all())
    with pytest.raises(ConfigError):
        TeachConfig(samples=8, keep=16)
    with pytest.raises(ConfigError):
        TeachConfig(min_score=1.0)
    with pytest.raises(ShapeError):
        teacher_grasps(teacher, evaluator, bps[:, :-1])
    with pytest.raises(DataError, match="NaN"):
        teacher_grasps(teacher, evaluator, torch.full_like(bps, float("nan")))
    with pytest.raises(DataError, match="scored"):
        teacher_grasps(teacher, evaluator, bps, TeachConfig(samples=8, keep=4, min_score=0.999999))

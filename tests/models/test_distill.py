"""Distillation of a diffusion generator into a few-step sampler (`fpte.models.distill`): on the
two-mode problem of test_learning, the distilled student keeps the modes in 4 steps where the
teacher's own 4-step sampler loses them; its file records how it samples."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch
from model_helpers import SMALL, mode_shares, two_mode_problem

from fpte.errors import ConfigError
from fpte.models import TrainConfig, make_model, train_model
from fpte.models.diffusion import DiffusionGenerator, DiffusionSampling
from fpte.models.distill import DistillConfig, distill, student_grid
from fpte.models.weights import load_model, model_info, save_model


@pytest.fixture(scope="module")
def teacher() -> tuple[DiffusionGenerator, torch.Tensor]:
    torch.manual_seed(0)
    data = two_mode_problem(40, 25, seed=0)
    model = make_model("diffusion", **SMALL)
    assert isinstance(model, DiffusionGenerator)
    train_model(model, data, None, TrainConfig(epochs=150, batch_size=128, lr=2e-3, warmup_steps=20, seed=0))
    return model.eval(), data.bps[:, 0]


def _shares(model: DiffusionGenerator, bps: torch.Tensor) -> float:
    """Near-mode share summed over both modes and both object kinds (halved), 0 on a miss of
    either kind's modes."""
    out = []
    for scene, sign in ((0, +1.0), (1, -1.0)):
        m0, m1, wrong = mode_shares(model, bps[scene], sign)
        out.append(m0 + m1 - wrong)
    return 0.5 * sum(out)


def test_a_four_step_student_keeps_what_the_teachers_four_steps_lose(
    teacher: tuple[DiffusionGenerator, torch.Tensor],
) -> None:
    model, bps = teacher
    full = _shares(model, bps)
    four = dataclasses.replace(model.sampling, steps=4)
    short = copy_with_sampling(model, four)
    short_first = copy_with_sampling(model, dataclasses.replace(four, order=1))
    cfg = DistillConfig(student_steps=4, chains=64, passes=2, steps_per_pass=150, batch=512, lr=1e-3)
    student, stats = distill(model, bps, cfg, log=None)
    assert student.config.distilled_steps == 4
    assert student.sampling.steps == 4 and student.sampling.order == 1
    assert stats["loss_last_pass"] < stats["loss_first_pass"]
    got = _shares(student, bps)
    print(f"near-mode share: teacher {full:.2f}, its 4 steps {_shares(short, bps):.2f} / "
          f"{_shares(short_first, bps):.2f}, student {got:.2f}")  # fmt: skip
    assert got > max(_shares(short, bps), _shares(short_first, bps)) + 0.05
    assert got > 0.6 * full
    # the teacher is untouched
    assert model.config.distilled_steps == 0 and model.sampling.steps == 32


def copy_with_sampling(model: DiffusionGenerator, sampling: DiffusionSampling) -> DiffusionGenerator:
    other = DiffusionGenerator(model.config, sampling)
    other.load_state_dict(model.state_dict())
    return other.eval()


def _untrained() -> tuple[DiffusionGenerator, torch.Tensor]:
    torch.manual_seed(1)
    model = make_model("diffusion", **SMALL)
    assert isinstance(model, DiffusionGenerator)
    return model.eval(), two_mode_problem(4, 2, seed=1).bps[:, 0]


def test_a_student_file_samples_as_its_student(tmp_path: Path) -> None:
    model, bps = _untrained()
    cfg = DistillConfig(student_steps=4, chains=16, passes=1, steps_per_pass=5, batch=64)
    student, _ = distill(model, bps[:4], cfg, log=None)
    path = save_model(student, tmp_path / "student.safetensors", info={"distilled": {"student_steps": 4}})
    assert model_info(path)["config"]["distilled_steps"] == 4
    loaded = load_model(path, kind="generator")
    assert isinstance(loaded, DiffusionGenerator)
    assert loaded.sampling.steps == 4 and loaded.sampling.order == 1
    g = lambda: torch.Generator().manual_seed(3)  # noqa: E731
    torch.testing.assert_close(loaded.sample(bps[:2], 8, g()), student.sample(bps[:2], 8, g()))
    # an old file (no distilled_steps in its header) reads as a teacher
    assert (
        DiffusionGenerator.config_cls.from_dict(
            {k: v for k, v in model_info(path)["config"].items() if k != "distilled_steps"}
        ).distilled_steps
        == 0
    )


def test_distill_config_is_validated() -> None:
    with pytest.raises(ConfigError, match="student_steps"):
        DistillConfig(student_steps=32, teacher_steps=32)
    with pytest.raises(ConfigError, match="lr"):
        DistillConfig(lr=0.0)
    model, _ = _untrained()
    sg, idx = student_grid(model, DistillConfig(student_steps=8))
    assert sg[0] == model.config.steps and sg[-1] == 0 and len(idx) == len(sg)
    assert idx == sorted(idx) and len(set(idx)) == len(idx)

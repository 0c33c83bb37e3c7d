"""The models learn what they are meant to, on small synthetic problems that an untrained or
wrongly wired model fails: generators must follow the condition and keep both modes of a
two-mode grasp distribution; the evaluator must learn a rule that needs both BPS and grasp."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from model_helpers import EPOCHS, SMALL, mode_shares, two_mode_problem

from fpte.models import (
    GraspEvaluator,
    TrainConfig,
    TrainingData,
    available_models,
    make_model,
    sample_quality,
    train_model,
)


@pytest.mark.parametrize("name", available_models("generator"))
def test_generator_follows_condition_and_keeps_both_modes(name: str) -> None:
    torch.manual_seed(0)
    data = two_mode_problem(40, 25, seed=0)
    model = make_model(name, **SMALL)
    before = mode_shares(model, data.bps[0, 0], +1.0)
    cfg = TrainConfig(epochs=EPOCHS[name], batch_size=128, lr=2e-3, warmup_steps=20, seed=0)
    train_model(model, data, None, cfg)
    for scene, sign in ((0, +1.0), (1, -1.0)):
        m0, m1, wrong = mode_shares(model, data.bps[scene, 0], sign)
        # a regressor to the mean (between the modes, 7 cm from each) would score 0 and 0
        assert m0 > 0.12 and m1 > 0.12, f"{name}: mode shares {m0:.2f} / {m1:.2f} (object {sign:+})"
        assert m0 + m1 > 0.33 and wrong < 0.05, (
            f"{name}: {m0 + m1:.2f} near the modes, {wrong:.2f} on the other object"
        )
    assert before[0] + before[1] < 0.3  # untrained, it does not do this
    q = sample_quality(model, data, k=64, max_scenes=6, max_distance=0.03, max_angle_deg=30.0)
    assert q.scenes == 6 and q.precision > 0.3 and q.coverage > 0.5, q


def test_evaluator_learns_a_rule_of_object_and_grasp() -> None:
    torch.manual_seed(0)
    rng = np.random.default_rng(1)
    data = two_mode_problem(60, 30, seed=1)
    # success iff the palm is on the side of the object's kind; half the grasps are mirrored
    flip = torch.from_numpy(rng.random(len(data)) < 0.5)
    g = data.grasps.clone()
    g[flip, :3] *= -1
    labels = (~flip).float()
    train = TrainingData(data.bps, data.scene_row, g, labels)
    val_raw = two_mode_problem(20, 30, seed=2)
    vflip = torch.from_numpy(np.random.default_rng(3).random(len(val_raw)) < 0.5)
    vg = val_raw.grasps.clone()
    vg[vflip, :3] *= -1
    val = TrainingData(val_raw.bps, val_raw.scene_row, vg, (~vflip).float())
    model = make_model("evaluator", **SMALL, hard_negatives=0.0)
    assert isinstance(model, GraspEvaluator)
    report = train_model(model, train, val, TrainConfig(epochs=15, batch_size=128, lr=2e-3, warmup_steps=20))
    assert report.best_val["ap"] > 0.97 and report.best_val["auc"] > 0.97, report.best_val
    assert report.history[-1].val_loss < report.history[0].val_loss

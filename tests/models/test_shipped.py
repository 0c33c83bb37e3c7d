"""The weights shipped in the package: every file loads, carries its model card, and turns a real
camera observation into grasps (generators) or calibrated probabilities (the evaluator)."""

from __future__ import annotations

import numpy as np
import pytest

from fpte.models import (
    GraspEvaluator,
    GraspGenerator,
    available_pretrained,
    load_pretrained,
    model_info,
    pretrained_path,
)

SHIPPED = available_pretrained()


def test_all_models_ship_within_the_size_budget() -> None:
    assert set(SHIPPED) == {"cvae", "diffusion", "diffusion_d4", "diffusion_d8", "mdn", "evaluator"}
    total = sum(pretrained_path(n).stat().st_size for n in SHIPPED)
    assert total <= 30e6, f"shipped weights take {total / 1e6:.1f} MB (budget 30 MB)"


@pytest.fixture(scope="module")
def observation():  # type: ignore[no-untyped-def]
    from fpte.bps import BasisPointSet, BpsConfig
    from fpte.pipeline import observe_scene
    from fpte.scene.scene import build_scene

    scene = build_scene()
    return observe_scene(scene, scene.new_data(), BasisPointSet.from_config(BpsConfig()))


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_file_has_a_model_card(name: str) -> None:
    card = model_info(pretrained_path(name))["info"]
    assert card["status"], "a shipped file says what it is (interim or final)"
    if "taught" in card:  # evaluator-filtered distillation, warm-started from physics-trained weights
        assert card["command"].startswith("fpte models teach ")
        assert card["taught"]["teacher"] in SHIPPED and card["taught"]["evaluator"] in SHIPPED
        init = card["init"]
        while init.get("init"):
            init = init["init"]
        assert init["train_data"]["attempts"] > 1000 and "attempts" in init["train_data"]
    else:
        assert card["command"].startswith("fpte train ")
    assert card["train_data"]["attempts"] > 1000 and len(card["train_data"]["sha256"]) == 16
    assert card["val_data"]["attempts"] > 0
    assert card["test"]["fingerprint"]["sha256"] != card["train_data"]["sha256"]
    cfg = model_info(pretrained_path(name))["config"]
    if cfg.get("distilled_steps"):  # a distilled student says from what and how
        assert card["distilled"]["student_steps"] == cfg["distilled_steps"]
        assert card["distilled"]["command"].startswith("fpte models distill ")
        model = load_pretrained(name)
        assert model.sampling.steps == cfg["distilled_steps"] and model.sampling.order == 1  # type: ignore[attr-defined]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_model_scores_a_real_observation(name: str, observation) -> None:  # type: ignore[no-untyped-def]
    from fpte.robot import RobotModel

    model = load_pretrained(name)
    robot = RobotModel.lbr4_allegro()
    lo, hi = robot.joint_limits
    if isinstance(model, GraspGenerator):
        grasps = model.propose(observation.bps, 16, seed=0, hand_limits=(lo[7:], hi[7:]))
        assert len(grasps) == 16
        v = grasps.to_vector()
        assert np.all(np.isfinite(v))
        # palm positions near the object: within 30 cm of the cloud's centroid (object frame)
        assert np.median(np.linalg.norm(v[:, :3], axis=1)) < 0.3
    else:
        assert isinstance(model, GraspEvaluator)
        assert float(model.temperature) != 1.0  # calibrated
        gen = load_pretrained("diffusion")
        assert isinstance(gen, GraspGenerator)
        grasps = gen.propose(observation.bps, 16, seed=0, hand_limits=(lo[7:], hi[7:]))
        s = model.score(observation.bps, grasps)
        assert s.shape == (16,) and np.all((s >= 0) & (s <= 1))
        # grasps moved 30 cm away from the object score lower than the generator's own
        far = grasps.to_vector().copy()
        far[:, :3] += 0.3
        from fpte.grasp import Grasps

        s_far = model.score(observation.bps, Grasps.from_vector(far, 16))
        assert s_far.mean() < s.mean()

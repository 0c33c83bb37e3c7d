"""The real-robot entry point: cloud + obstacle boxes in, approach + closing profile out."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from fpte.bps import BasisPointSet, BpsConfig
from fpte.errors import ConfigError, PlanningError, SanityError, ShapeError
from fpte.models import make_model
from fpte.pipeline import GraspRequest, HeuristicProposer, StrategyConfig, make_strategy, plan_grasp
from fpte.planning.world_model import WorldModel
from fpte.robot import RobotModel
from fpte.scene.camera import DepthCamera
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig


@pytest.fixture(scope="module")
def parts() -> dict:
    robot = RobotModel.lbr4_allegro()
    scene = build_scene(SceneConfig(objects=(ObjectPlacement("cylinder_01"),), seed=1), robot=robot)
    cloud = (
        DepthCamera(scene).observe(scene.new_data(), n_points=512, rng=np.random.default_rng(1)).points_world
    )
    boxes = WorldModel.from_scene(scene, include_objects=False)  # what a robot's scene model gives
    torch.manual_seed(0)
    ev = make_model("evaluator", width=16, blocks=1, bps_blocks=1).eval()
    return {
        "robot": robot,
        "scene": scene,
        "cloud": cloud,
        "boxes": boxes,
        "ev": ev,
        "basis": BasisPointSet.from_config(BpsConfig()),
    }


def _request(p: dict, **kw: object) -> GraspRequest:
    b = p["boxes"]
    args = dict(
        points_world=p["cloud"],
        q_current=p["robot"].q_home,
        box_centers=b.box_centers,
        box_half_sizes=b.box_half_sizes,
        box_rotations=b.box_rotations,
        T_world_base=p["scene"].T_world_base,
        table_z=p["scene"].table_top_z,
    )
    args.update(kw)
    return GraspRequest.create(**args)  # type: ignore[arg-type]


def _strategy(p: dict, **cfg: object):  # type: ignore[no-untyped-def]
    return make_strategy(
        "fpte",
        HeuristicProposer(p["robot"]),
        p["ev"],
        p["robot"],
        config=StrategyConfig(k=8, planner="fabrics", **cfg),
    )  # type: ignore[arg-type]


def test_command_is_a_complete_grasp(parts: dict) -> None:
    robot = parts["robot"]
    cmd = plan_grasp(_request(parts), _strategy(parts), parts["basis"])
    d = cmd.decision
    assert d.index is not None and d.collision_free[d.index]
    np.testing.assert_allclose(cmd.approach[0], robot.q_home, atol=1e-9)
    theta_p = cmd.approach[-1, robot.n_arm :]
    np.testing.assert_allclose(cmd.closing[-1], d.theta_grasp, atol=1e-12)
    # the cubic closing profile moves every joint monotonically from theta_p to theta_g
    steps = np.diff(np.vstack([theta_p, cmd.closing]), axis=0) * np.sign(d.theta_grasp - theta_p)
    assert (steps >= -1e-12).all() and cmd.closing.shape == (25, robot.n_hand)
    back = json.loads(cmd.to_json())
    np.testing.assert_allclose(np.array(back["approach"]), cmd.approach)
    assert back["lift_height"] > 0 and back["stiffness_gain"] > 1


def test_bad_requests(parts: dict) -> None:
    with pytest.raises(PlanningError, match="23 joints"):
        plan_grasp(_request(parts, q_current=np.zeros(7)), _strategy(parts), parts["basis"])
    with pytest.raises(SanityError, match="cloud-points"):
        plan_grasp(_request(parts, points_world=np.full((40, 3), np.nan)), _strategy(parts), parts["basis"])
    with pytest.raises(ShapeError):
        _request(parts, box_half_sizes=np.ones((1, 3)))
    with pytest.raises(PlanningError, match="below"):
        plan_grasp(_request(parts), _strategy(parts, abstain_below=1.0), parts["basis"])
    # teleport places the robot at its goal: a simulator can, a real arm cannot
    tele = make_strategy(
        "fpte", HeuristicProposer(parts["robot"]), parts["ev"], parts["robot"],
        config=StrategyConfig(k=8, planner="teleport"),
    )  # fmt: skip
    with pytest.raises(ConfigError, match="only a simulator"):
        plan_grasp(_request(parts), tele, parts["basis"])

"""The one rule for which backend runs where (`fpte.planning.backend`), recorded in the plan,
and a CPU-backend plan computed with the robot core's compiled kinematics only."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from planning_worlds import OBJECT, T_base, scene_world, targets_for

from fpte.errors import ConfigError
from fpte.planning import make_planner, resolve_backend
from fpte.planning.problems import palm_targets_around
from fpte.robot import RobotModel, robot_core
from fpte.robot.kinematics import BatchKinematics
from fpte.robot.torch_kinematics import TorchKinematics


def test_the_rule() -> None:
    assert resolve_backend("auto", "cpu") == ("cpu", torch.device("cpu"))
    assert resolve_backend("torch", "cpu") == ("torch", torch.device("cpu"))
    assert resolve_backend("cpu", "cpu")[0] == "cpu"
    if torch.cuda.is_available():
        assert resolve_backend("auto", "cuda")[0] == "torch"
        assert resolve_backend("auto", "auto")[0] == "torch"
        with pytest.raises(ConfigError, match="CPU only"):
            resolve_backend("cpu", "cuda")
    else:
        assert resolve_backend("auto", "auto")[0] == "cpu"  # no GPU: the CPU, as by default
        with pytest.raises(ConfigError, match="CUDA"):
            resolve_backend("auto", "cuda")
    with pytest.raises(ConfigError, match="backend"):
        resolve_backend("jax", "cpu")


@pytest.mark.parametrize("name", ["fabrics", "trajopt", "teleport", "rrt"])
def test_every_planner_runs_the_compiled_backend_by_default_on_every_machine(
    robot: RobotModel, name: str
) -> None:
    """The default config names the device "cpu", so a machine with a GPU runs the same
    backend as one without."""
    p = make_planner(name, robot, T_base())
    assert p.backend == "cpu" and p.device.type == "cpu"


def test_a_cpu_plan_uses_the_robot_cores_compiled_kinematics_only(
    robot: RobotModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Fabrics and trajopt on the CPU backend plan (start check, rollout or optimization, goal
    IK, holds, final check, terminal poses) without MuJoCo's or torch's forward kinematics,
    and record the backend; their terminal palm poses are MuJoCo's."""
    world = scene_world()
    Ts = palm_targets_around(OBJECT, 6, np.random.default_rng(3))
    targets = targets_for(robot, Ts)
    planners = {n: make_planner(n, robot, T_base()) for n in ("fabrics", "trajopt")}

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a CPU-backend plan ran another kinematics backend")

    with monkeypatch.context() as m:
        m.setattr(TorchKinematics, "forward", refuse)
        m.setattr(BatchKinematics, "forward", refuse)
        results = {n: p.plan(robot.q_home, targets, world) for n, p in planners.items()}
    kin = BatchKinematics(robot, T_base())
    for res in results.values():
        assert res.backend == "cpu" and res.device == "cpu"
        ref = kin.forward(res.q_terminal).Ts_world_palm
        np.testing.assert_allclose(res.Ts_world_palm_terminal, ref, atol=1e-9)
    assert robot_core(robot, T_base()) is planners["fabrics"].core is planners["trajopt"].core

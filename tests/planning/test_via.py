"""Via poses (`fpte.planning.via`) and the fabrics rollout through them: none on an open
table, the way out from under a shelf's board, and the targets under the board they reach."""

from __future__ import annotations

import numpy as np
import pytest
from planning_worlds import T_base, targets_for

from fpte.errors import ConfigError
from fpte.planning.fabrics import FabricsConfig, FabricsPlanner
from fpte.planning.via import ViaConfig, overhead_room, via_poses
from fpte.planning.world_model import WorldModel
from fpte.robot import RobotModel
from fpte.robot.numba_kinematics import HAVE_NUMBA
from fpte.scene.scene_config import TableConfig, shelf_obstacles

TABLE = [([0.65, 0.0, 0.58], [0.4, 0.5, 0.02]), ([0.0, 0.0, 0.3], [0.12, 0.12, 0.299])]


def _world(shelf: bool) -> WorldModel:
    boxes = list(TABLE)
    if shelf:  # the `tall` shelf: board 0.36 m over the table, 0.34 m deep, open side at x = 0.63
        for b in shelf_obstacles(TableConfig(height=0.6), (0.8, 0.0), (0.34, 0.6, 0.36)):
            boxes.append((list(b.center), list(b.half_size)))
    c, h = zip(*boxes, strict=True)
    return WorldModel.from_boxes(np.array(c), np.array(h))


def _top_down(xyz: tuple[float, float, float], yaw_deg: float) -> np.ndarray:
    """A palm pose facing down (palm x = world -z), fingers (palm z) pointing at ``yaw_deg``."""
    a = np.radians(yaw_deg)
    z = np.array([np.cos(a), np.sin(a), 0.0])
    x = np.array([0.0, 0.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = xyz
    return T


def _targets_under_the_board(yaws: np.ndarray) -> np.ndarray:
    return np.stack([_top_down((0.76, 0.0, 0.78), y) for y in yaws])


def test_no_via_where_nothing_is_overhead() -> None:
    Ts = _targets_under_the_board(np.arange(0.0, 360.0, 45.0))
    V, n = via_poses(Ts, _world(shelf=False), T_base())
    assert not n.any()
    np.testing.assert_array_equal(V[:, 0], Ts)
    assert np.all(np.isinf(overhead_room(Ts[:, :3, 3], _world(shelf=False))))


def test_vias_lead_out_from_under_the_board_and_in_above_the_target() -> None:
    cfg = ViaConfig()
    world = _world(shelf=True)
    Ts = _targets_under_the_board(np.arange(0.0, 360.0, 45.0))
    room = overhead_room(Ts[:, :3, 3], world)
    np.testing.assert_allclose(room, 0.6 + 0.36 - 0.78)  # up to the board's bottom face
    V, n = via_poses(Ts, world, T_base(), cfg)
    assert np.all(n == 2)
    raise_ = min(cfg.max_raise, 0.18 - cfg.headroom)
    front = 0.8 - 0.34 / 2 - 0.02  # the board's front edge
    for k in range(len(Ts)):
        first, second = V[k]
        np.testing.assert_array_equal(first[:3, :3], Ts[k, :3, :3])  # the grasp's rotation
        np.testing.assert_array_equal(second[:3, :3], Ts[k, :3, :3])
        assert first[0, 3] < front - cfg.clearance + 1e-9  # out from under, towards the base
        assert first[0, 3] > front - cfg.clearance - cfg.step - 1e-9  # by the shortest shift
        np.testing.assert_allclose(first[1, 3], 0.0, atol=1e-12)  # straight towards the base
        np.testing.assert_allclose([first[2, 3], second[2, 3]], 0.78 + raise_)
        np.testing.assert_allclose(second[:2, 3], Ts[k, :2, 3])
    assert np.all(np.isinf(overhead_room(V[:, 0, :3, 3], world, cfg.clearance - 1e-6)))


def test_one_via_without_room_and_none_too_deep() -> None:
    world = _world(shelf=True)
    Ts = _targets_under_the_board(np.array([0.0]))
    Ts[0, 2, 3] = 0.9  # 6 cm under the board: no room to raise
    V, n = via_poses(Ts, world, T_base())
    assert n[0] == 1 and V[0, 0, 2, 3] == 0.9
    np.testing.assert_array_equal(V[0, 1], Ts[0])
    _, n = via_poses(Ts, world, T_base(), ViaConfig(max_shift=0.1))
    assert n[0] == 0
    with pytest.raises(ConfigError):
        ViaConfig(step=0.0)
    with pytest.raises(ConfigError):
        ViaConfig(step=0.5, max_shift=0.2)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
def test_on_an_open_table_the_vias_change_nothing(robot: RobotModel) -> None:
    """No box overhead: the plans with and without vias are the same, bit for bit (the
    targets under a board that vias reach are in `tests/pipeline/test_reach_screen.py`)."""
    targets = targets_for(robot, _targets_under_the_board(np.arange(0.0, 360.0, 60.0)))
    table = _world(shelf=False)
    a = FabricsPlanner(robot, T_base(), config=FabricsConfig(via=None)).plan(robot.q_home, targets, table)
    b = FabricsPlanner(robot, T_base(), config=FabricsConfig()).plan(robot.q_home, targets, table)
    np.testing.assert_array_equal(a.trajectories, b.trajectories)
    assert a.reached.any() and b.timings["vias"] == 0


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
def test_compiled_and_tensor_rollouts_agree_through_vias(robot: RobotModel) -> None:
    world = _world(shelf=True)
    targets = targets_for(robot, _targets_under_the_board(np.arange(0.0, 360.0, 60.0)))
    out = {}
    for backend in ("cpu", "torch"):
        cfg = FabricsConfig(backend=backend, dtype="float64", free_step_factor=1)
        out[backend] = FabricsPlanner(robot, T_base(), config=cfg).plan(robot.q_home, targets, world)
    a, b = out["cpu"], out["torch"]
    assert a.timings["vias"] == len(targets)
    assert a.timings["copy_steps"] == b.timings["copy_steps"]
    np.testing.assert_allclose(a.trajectories, b.trajectories, atol=1e-7)
    np.testing.assert_array_equal(a.reached, b.reached)
    assert a.reached.any()

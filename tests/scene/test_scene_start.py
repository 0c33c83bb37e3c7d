"""The start posture chosen for the environment: q_home on the default table, a lifted hand
over a high table and clear of the shelves; a 0.95 m table planned from it."""

from __future__ import annotations

import numpy as np
import pytest

from fpte.errors import StartStateError
from fpte.robot import RobotModel
from fpte.scene.scene import Scene, build_scene
from fpte.scene.scene_config import SHELVES, ObjectPlacement, SceneConfig, TableConfig, get_shelf
from fpte.scene.start_posture import CLEARANCE, HEADROOM, choose_start, self_clearance


def _scene(robot: RobotModel, h: float, shelf: str | None = None, **kw: object) -> Scene:
    t = TableConfig(height=h)
    obst = get_shelf(shelf).obstacles(t) if shelf else ()
    placement = get_shelf(shelf).placement() if shelf else SceneConfig().placement
    return build_scene(
        SceneConfig(table=t, obstacles=obst, placement=placement, settle_time=0.05, **kw),  # type: ignore[arg-type]
        robot=robot,
    )


def _choice(sc: Scene):  # type: ignore[no-untyped-def]
    return choose_start(
        sc.model, sc.robot, sc.robot_qadr, sc.robot_dofadr, sc.robot_geoms, sc.table_geoms, sc.obstacle_geoms
    )


def test_default_table_keeps_q_home(robot: RobotModel) -> None:
    sc = _scene(robot, 0.6)
    np.testing.assert_array_equal(sc.start, robot.q_home)
    np.testing.assert_array_equal(sc.qpos_init[sc.robot_qadr], robot.q_home)


@pytest.mark.parametrize("h", [0.4, 0.95])
@pytest.mark.parametrize("shelf", [None, *SHELVES])
def test_start_clears_table_and_shelf(robot: RobotModel, h: float, shelf: str | None) -> None:
    sc = _scene(robot, h, shelf)
    ch = _choice(sc)
    assert ch.cleared
    np.testing.assert_allclose(sc.start, ch.q)
    assert ch.table_distance >= HEADROOM and ch.obstacle_distance >= CLEARANCE
    assert self_clearance(robot, sc.start) >= 0.0
    robot.check_configuration(sc.start)
    if h > 0.9:  # q_home's fingers are within the headroom of (or in) these tables
        assert ch.lift > 0 and not np.allclose(sc.start, robot.q_home)


def test_given_start_is_kept_and_checked(robot: RobotModel) -> None:
    q = robot.q_home.copy()
    q[0] = 0.1
    sc = _scene(robot, 0.6, robot_start=tuple(q))
    np.testing.assert_array_equal(sc.start, q)
    from fpte.errors import FpteError

    with pytest.raises(FpteError, match="robot_start"):
        _scene(robot, 0.6, robot_start=(0.0, 1.0))


def test_high_table_planned_from_the_adapted_start(robot: RobotModel) -> None:
    from fpte.bps import BasisPointSet, BpsConfig
    from fpte.pipeline import HeuristicProposer, StrategyConfig, make_strategy, observe_world
    from fpte.pipeline.components import load_evaluator

    sc = build_scene(
        SceneConfig(
            table=TableConfig(height=0.95),
            objects=(ObjectPlacement("box_01", xy=(0.6, 0.0), yaw=0.3),),
            settle_time=0.1,
        ),
        robot=robot,
    )
    obs, world = observe_world(sc, sc.new_data(), BasisPointSet.from_config(BpsConfig()))
    strategy = make_strategy(
        "fpte", HeuristicProposer(robot), load_evaluator("evaluator"), robot, config=StrategyConfig(k=16)
    )
    with pytest.raises(StartStateError):  # q_home's fingers are in the table
        strategy.decide(obs, world, robot.q_home, sc.T_world_base)
    d = strategy.decide(obs, world, sc.start, sc.T_world_base)
    assert d.executes and d.index is not None
    assert bool(d.reached[d.index]) and bool(d.collision_free[d.index])
    assert d.trajectory is not None
    np.testing.assert_allclose(d.trajectory[0], sc.start, atol=1e-9)

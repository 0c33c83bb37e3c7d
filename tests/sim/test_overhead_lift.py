"""The lift under an obstacle (`fpte.sim.overhead`, `ExecutionConfig.adapt_lift_to_obstacles`):
the room over the robot is measured from its collision spheres, and a grasp under a board is
lifted by what the room allows instead of into the board."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fpte.errors import ShapeError
from fpte.grasp.scripted import scripted_top_down
from fpte.robot import BatchKinematics
from fpte.scene.objects import procedural as P
from fpte.scene.scene import Scene, build_scene
from fpte.scene.scene_config import BoxObstacle, ObjectPlacement, SceneConfig
from fpte.sim.execution import ExecutionConfig, GraspExecutor
from fpte.sim.overhead import boxes_bounds, lift_room, world_boxes

BOX = dataclasses.replace(
    P.box("light_box", (0.05, 0.05, 0.08)), explicit_mass=0.1, friction=(0.6, 0.005, 0.0001)
)
HALF = (0.1, 0.1, 0.01)  # a board 20 x 20 x 2 cm over the box


def _scene(board_bottom: float | None, x: float = 0.62) -> Scene:
    obstacles = ()
    if board_bottom is not None:
        obstacles = (BoxObstacle("board", (x, 0.0, board_bottom + HALF[2]), HALF),)
    cfg = SceneConfig(objects=(ObjectPlacement(BOX.name, xy=(0.62, 0.0), yaw=0.0),), obstacles=obstacles)
    return build_scene(cfg, user_objects={BOX.name: BOX})


def _grasp(scene: Scene):  # type: ignore[no-untyped-def]
    kin = BatchKinematics(scene.robot, scene.T_world_base)
    c = scene.new_data().xpos[scene.object_body_ids[0]].copy()
    return scripted_top_down(kin, scene.robot.q_home, c)


def _room(scene: Scene, q: np.ndarray) -> np.ndarray:
    cfg, ex = ExecutionConfig(), GraspExecutor(scene)
    n = int(round(cfg.lift_time / (ex.substeps * ex.dt)))
    b_lo, b_hi = world_boxes(scene, np.asarray(scene.object_geoms[0]))
    return lift_room(
        scene.robot, q, world_boxes(scene, np.asarray(scene.obstacle_geoms)), (b_lo.min(0), b_hi.max(0)),
        cfg.lift_height, n, cfg.lift_damping, cfg.lift_clearance, ex._palm_jacobian, ex._kin,
    )  # fmt: skip


def _grasp_and_top() -> tuple[object, np.ndarray, float]:
    """The top-down grasp (hand closed), and the top of the robot's highest sphere over the
    board's footprint."""
    free = _scene(None)
    g = _grasp(free)
    q = g.trajectory[-1:].copy()
    q[:, free.robot.n_arm :] = g.theta_grasp
    c = BatchKinematics(free.robot, free.T_world_base).forward(q).spheres_world[0]
    r = np.asarray(free.robot.collision_spheres.radii)
    under = (np.abs(c[:, 0] - 0.62) < HALF[0]) & (np.abs(c[:, 1]) < HALF[1])  # centres inside
    return g, q, float((c[:, 2] + r)[under].max())


def test_the_room_is_where_the_lifted_robot_meets_the_board_and_unbounded_without_one() -> None:
    g, q, top = _grasp_and_top()
    assert np.isinf(_room(_scene(None), q)).all()
    lift = ExecutionConfig().lift_height
    assert _room(_scene(1.5), q)[0] == lift  # far above: the whole lift
    assert _room(_scene(top + 0.07, x=2.0), q)[0] == lift  # beside the robot, not above it
    low, higher = _room(_scene(top + 0.07), q)[0], _room(_scene(top + 0.09), q)[0]
    assert 0.02 < low < 0.07 and low < higher < lift
    with pytest.raises(ShapeError):
        _room(_scene(None), q[:, :7])
    # given as boxes (a real robot's obstacles): the same room, and the table under the fingers
    # (close at the start, farther on the way up) does not shorten it
    board = _scene(top + 0.07)
    cfg, ex = ExecutionConfig(), GraspExecutor(board)
    n = int(round(cfg.lift_time / (ex.substeps * ex.dt)))
    o_lo, o_hi = world_boxes(board, np.asarray(board.obstacle_geoms))
    t_lo, t_hi = boxes_bounds(np.array([[0.62, 0.0, 0.55]]), np.array([[0.4, 0.4, 0.05]]))
    with_table = lift_room(
        board.robot, q, (np.vstack([o_lo, t_lo]), np.vstack([o_hi, t_hi])), None, cfg.lift_height, n,
        cfg.lift_damping, cfg.lift_clearance, ex._palm_jacobian, ex._kin,
    )  # fmt: skip
    assert with_table[0] == pytest.approx(low, abs=1e-9)


def test_a_grasp_under_a_board_is_lifted_by_the_room_instead_of_into_the_board() -> None:
    """A firm top-down grasp of a 100 g box with a board 7 cm above the robot's top: the
    straight 15 cm lift drives the arm into the board and the box stays below the success
    height; the adapted lift stops short of the board, touches nothing, and holds the box
    through the margin and the pushes at its scaled success height."""
    g, _, top = _grasp_and_top()
    scene = _scene(top + 0.07)
    start = np.array([len(g.trajectory) - 1])  # start at the grasp: the board is over the approach
    args = (g.trajectory[None], g.traj_dt, g.theta_grasp[None])
    straight = GraspExecutor(scene, ExecutionConfig(adapt_lift_to_obstacles=False)).execute(
        *args, start_index=start
    )
    adapted = GraspExecutor(scene, ExecutionConfig()).execute(*args, start_index=start)
    assert not straight.diverged[0] and not adapted.diverged[0]
    assert straight.robot_obstacle_contact[0] and not straight.success[0]
    assert straight.object_rise[0] < ExecutionConfig().success_height
    assert not adapted.robot_obstacle_contact[0]
    assert adapted.success[0] and adapted.held_before_disturbance[0]
    assert 0.02 < adapted.object_rise[0] < 0.07
    # and where nothing is overhead, the script is the straight one, bit for bit
    free = _scene(None)
    on, off = (
        GraspExecutor(free, ExecutionConfig(adapt_lift_to_obstacles=a)).execute(*args, start_index=start)
        for a in (True, False)
    )
    assert np.array_equal(on.object_rise, off.object_rise) and on.success[0] and off.success[0]


def test_the_real_robot_command_lifts_by_the_same_room() -> None:
    """`fpte grasp`'s command: the whole lift over a bare table, the shortened one under a board
    given as an obstacle box, from the object's cloud instead of the simulator's geoms."""
    from fpte.pipeline.robot_interface import GraspRequest, command_lift_height

    g, q, top = _grasp_and_top()
    free = _scene(None)
    b_lo, b_hi = world_boxes(free, np.asarray(free.object_geoms[0]))
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    cloud = b_lo.min(0) + corners * (b_hi.max(0) - b_lo.min(0))
    table = ([0.62, 0.0, 0.55], [0.4, 0.4, 0.05])
    board = ([0.62, 0.0, top + 0.07 + HALF[2]], list(HALF))

    def lift(*boxes: tuple[list[float], list[float]]) -> float:
        req = GraspRequest.create(cloud, g.trajectory[0], [b[0] for b in boxes], [b[1] for b in boxes])
        return command_lift_height(free.robot, free.T_world_base, q[0], g.theta_grasp, req, ExecutionConfig())

    assert lift(table) == ExecutionConfig().lift_height
    assert lift(table, board) == pytest.approx(_room(_scene(top + 0.07), q)[0], abs=1e-9)

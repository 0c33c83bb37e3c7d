"""`observe_world`: the planner's world holds every object the camera segments, not only the
target. A motion that the old world (the target's cloud alone) passes drives the hand into a
neighbour; the new world, like the simulator's own geometry, refuses it."""

from __future__ import annotations

import numpy as np
import pytest

from fpte.bps import BasisPointSet, BpsConfig
from fpte.pipeline import observe_scene, observe_world
from fpte.planning.world_model import WorldModel
from fpte.robot import BatchKinematics, RobotModel
from fpte.scene.scene import Scene, build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig
from fpte.scene.start_posture import solve_palm_pose

PALM_DROP = 0.15  # m: the hand lowered from its start, into the neighbour under it


@pytest.fixture(scope="module")
def clutter(robot: RobotModel) -> Scene:
    """The target off to the side, a 9 cm box right under the hand's start."""
    cfg = SceneConfig(
        objects=(
            ObjectPlacement("box_01", xy=(0.62, -0.18), yaw=0.0),
            ObjectPlacement("box_05", xy=(0.56, 0.0), yaw=0.0),
        ),
        settle_time=0.1,
    )
    return build_scene(cfg, robot=robot)


def _object_gap(scene: Scene, world: WorldModel, qs: np.ndarray) -> np.ndarray:
    """[T] the robot's smallest sphere-to-object-sphere gap (m) along the path qs [T, J]."""
    x = BatchKinematics(scene.robot, scene.T_world_base).forward(qs).spheres_world  # [T, S, 3]
    r = scene.robot.collision_spheres.radii
    c, ro = world.object_spheres_centers, world.object_spheres_radii
    d = np.linalg.norm(x[:, :, None] - c[None, None], axis=-1) - r[None, :, None] - ro[None, None]
    return d.min(axis=(1, 2))


def test_old_world_misses_the_neighbour_new_world_sees_it(clutter: Scene) -> None:
    basis = BasisPointSet.from_config(BpsConfig())
    rng = lambda: np.random.default_rng(3)  # noqa: E731
    obs, world = observe_world(clutter, clutter.new_data(), basis, rng=rng())
    old = WorldModel.from_scene(clutter, include_objects=False).with_object_cloud(
        observe_scene(clutter, clutter.new_data(), basis, rng=rng()).points_world
    )
    oracle = WorldModel.from_scene(clutter, include_objects=True)  # the simulator's own geoms
    # the target's cloud is the same in both; the new world adds the neighbour's
    assert world.n_object_spheres - world.n_obstacle_spheres == old.n_object_spheres
    assert world.n_obstacle_spheres > 20
    assert np.all(np.abs(obs.obstacle_points_world[:, 1]) < 0.06)  # the neighbour's points only
    # the hand lowered straight down from its start, palm orientation kept
    q0 = clutter.start
    kin = BatchKinematics(clutter.robot, clutter.T_world_base)
    T = kin.forward(q0[None]).Ts_world_palm[0]
    q1 = solve_palm_pose(clutter, q0, T[:3, 3] - [0.0, 0.0, PALM_DROP], T[:3, :3])
    assert q1 is not None
    path = q0 + np.linspace(0.0, 1.0, 25)[:, None] * (q1 - q0)
    assert _object_gap(clutter, old, path).min() > 0.0  # the old world: free all the way
    assert _object_gap(clutter, oracle, path).min() < -0.01  # but the hand enters the neighbour
    gap_new = _object_gap(clutter, world, path)
    assert gap_new.min() < -0.01  # the new world refuses it
    assert gap_new[0] > 0.0  # and the start itself stays free


def test_episode_counts_the_neighbour_touched_on_the_approach(clutter: Scene) -> None:
    """The same lowering as an executed approach in physics: the episode books one other
    object touched, and none for a start that stays put."""
    from fpte.grasp import Grasps
    from fpte.pipeline.decision import Decision
    from fpte.pipeline.episode import execute_decision

    robot = clutter.robot
    q0 = clutter.start
    kin = BatchKinematics(robot, clutter.T_world_base)
    T = kin.forward(q0[None]).Ts_world_palm[0]
    q1 = solve_palm_pose(clutter, q0, T[:3, 3] - [0.0, 0.0, PALM_DROP], T[:3, :3])
    assert q1 is not None
    one = Grasps.create(np.eye(4)[None], robot.theta_open[None], robot.theta_open[None])

    def decision(path: np.ndarray) -> Decision:
        t = np.ones(1, bool)
        return Decision(
            "test", 0, path, 0.05, robot.theta_open.copy(), 1.0, False, "", one, one, np.ones(1), t, t, t, 1
        )

    down = execute_decision(clutter, decision(q0 + np.linspace(0.0, 1.0, 40)[:, None] * (q1 - q0)))
    assert down.executed and down.other_objects_touched == 1 and not down.unintended_contact
    still = execute_decision(clutter, decision(np.repeat(q0[None], 10, axis=0)))
    assert still.other_objects_touched == 0 and not still.table_contact

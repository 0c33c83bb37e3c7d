"""Worlds and targets shared by the planning tests (fpte's default scene geometry)."""

from __future__ import annotations

import numpy as np

from fpte.grasp.frames import rotation_error_per_axis_deg
from fpte.planning import PlanResult, PlanTargets
from fpte.planning.collision import CollisionChecker
from fpte.planning.world_model import WorldModel
from fpte.robot import BatchKinematics, RobotModel

OBJECT = np.array([0.62, 0.0, 0.65])


def _T_base() -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = 0.6
    return T


def table_world() -> WorldModel:
    """Table top at z = 0.6 over x in [0.25, 1.05], y in [-0.5, 0.5] (fpte's default scene)."""
    return WorldModel.from_boxes([[0.65, 0.0, 0.3]], [[0.4, 0.5, 0.3]], names=("table",))


def bad_targets() -> np.ndarray:
    """A palm under the table top and one 3 m away."""
    T = np.tile(np.eye(4), (2, 1, 1))
    T[0, :3, :3] = np.diag([1.0, -1.0, -1.0])
    T[0, :3, 3] = [0.6, 0.0, 0.45]
    T[1, :3, 3] = [3.0, 0.0, 0.8]
    return T


def check_result(
    res: PlanResult,
    robot: RobotModel,
    targets: PlanTargets,
    world: WorldModel,
    q_start: np.ndarray | None = None,
) -> None:
    """Properties every planner result must have."""
    K = len(targets)
    assert res.trajectories.shape[0] == K and res.trajectories.shape[2] == robot.n_joints
    if q_start is not None:
        np.testing.assert_allclose(res.trajectories[:, 0], np.tile(q_start, (K, 1)), atol=1e-9)
    # reached is exactly the threshold test on independently measured terminal errors
    T = BatchKinematics(robot, _T_base()).forward(res.trajectories[:, -1]).Ts_world_palm
    pos = np.linalg.norm(T[:, :3, 3] - targets.Ts_world_palm[:, :3, 3], axis=1)
    rot = rotation_error_per_axis_deg(targets.Ts_world_palm[:, :3, :3], T[:, :3, :3])
    np.testing.assert_allclose(res.position_error, pos, atol=1e-9)
    th = res.threshold
    np.testing.assert_array_equal(
        res.reached, (pos <= th.position_m) & np.all(rot <= th.rotation_deg_per_axis, axis=1)
    )
    # joint and velocity limits
    lo, hi = robot.joint_limits
    assert np.all(res.trajectories >= lo - 1e-9) and np.all(res.trajectories <= hi + 1e-9)
    vel = np.abs(np.diff(res.trajectories, axis=1)) / res.dt
    assert np.all(vel <= robot.velocity_limits + 1e-6)
    # collision-free trajectories (the first few) stay free under a 4x denser check
    free = np.flatnonzero(res.collision_free)[:6]
    if free.size:
        dense = CollisionChecker(robot, world, T_world_base=_T_base())
        # a teleported robot is only ever where it is placed: its terminal state
        checked = (
            res.trajectories[free][:, -1:].repeat(2, axis=1) if res.teleported else res.trajectories[free]
        )
        assert not dense.in_collision_path(checked, substeps=16).any()


def T_base() -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = 0.6
    return T


def object_spheres() -> tuple[np.ndarray, np.ndarray]:
    """A 6 x 6 x 10 cm box-shaped object standing on the table, as 36 spheres."""
    g = np.stack(
        np.meshgrid(
            np.linspace(-0.02, 0.02, 3),
            np.linspace(-0.02, 0.02, 3),
            np.linspace(-0.035, 0.035, 4),
            indexing="ij",
        ),
        -1,
    ).reshape(-1, 3)
    return OBJECT + g, np.full(len(g), 0.015)


def scene_world(extra: list[tuple[list[float], list[float]]] | None = None) -> WorldModel:
    """Table top at z = 0.6 over x in [0.25, 1.05], y in [-0.5, 0.5], the robot's pedestal, an
    object at OBJECT, and optional extra boxes (centre, half size)."""
    c = [[0.65, 0.0, 0.58], [0.0, 0.0, 0.3]]
    h = [[0.4, 0.5, 0.02], [0.12, 0.12, 0.299]]
    for cc, hh in extra or []:
        c.append(cc)
        h.append(hh)
    oc, orad = object_spheres()
    return WorldModel.from_boxes(
        np.array(c), np.array(h), object_spheres_centers=oc, object_spheres_radii=orad
    )


def targets_for(robot: RobotModel, Ts: np.ndarray) -> PlanTargets:
    return PlanTargets.create(Ts, np.tile(robot.theta_open, (len(Ts), 1)), robot.n_hand)

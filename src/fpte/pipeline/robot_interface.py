"""The real-robot entry point: a segmented object cloud and obstacle boxes in, the grasp to run
out (approach trajectory, closing profile, stiffness and lift), with no simulator involved.

The robot's driver tracks ``approach`` (joint waypoints ``dt`` apart), then commands the hand
along ``closing`` (theta_p -> theta_g on the cubic spline the simulator uses), multiplies the
finger stiffness by ``stiffness_gain`` and lifts the palm by ``lift_height`` (shortened under
an obstacle box over the grasp, as the simulator shortens it: `command_lift_height`).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from fpte._validate import as_array
from fpte.bps import BasisPointSet
from fpte.errors import ConfigError, NoGraspError, PlanningError
from fpte.pipeline.decision import Decision
from fpte.pipeline.observation import (
    OCCLUDED_DEPTH,
    check_occluded_depth,
    observation_from_cloud,
    planning_world,
)
from fpte.pipeline.sanity import check_cloud_dtype, check_waivers, gate, waiving
from fpte.pipeline.strategy import Strategy
from fpte.robot.robot_model import RobotModel
from fpte.sim.execution import ExecutionConfig


@dataclass(frozen=True)
class GraspRequest:
    points_world: np.ndarray  # [N, 3] the object's cloud, robot world frame (NaN rows ignored)
    q_current: np.ndarray  # [J] the robot's joints now (arm, then hand)
    box_centers: np.ndarray  # [Nb, 3] obstacles (table, shelf boards, ...), world frame
    box_half_sizes: np.ndarray  # [Nb, 3]
    box_rotations: np.ndarray | None = None  # [Nb, 3, 3] R_world_box; identity when None
    T_world_base: np.ndarray | None = None  # [4, 4] the arm's base; identity when None
    table_z: float | None = None  # the supporting surface's height; None: read off the clouds
    # [M, 3] the rest of the scene (other objects, table, walls; `fpte.pipeline.scene_cloud`):
    # its objects become planner obstacles; None: the target's cloud and the boxes alone
    scene_points_world: np.ndarray | None = None
    waive: frozenset[str] = field(default_factory=frozenset)  # gate checks waived (`fpte.pipeline.sanity`)
    waived: tuple[str, ...] = ()  # what `create`'s dtype check waived
    # [3] the camera's position (world frame): the object frame is then the view-canonical one
    # (`fpte.scene.pointcloud.object_frame_from_cloud`); None: world-aligned
    camera_pos_world: np.ndarray | None = None

    @classmethod
    def create(
        cls,
        points_world: npt.ArrayLike,
        q_current: npt.ArrayLike,
        box_centers: npt.ArrayLike,
        box_half_sizes: npt.ArrayLike,
        box_rotations: npt.ArrayLike | None = None,
        T_world_base: npt.ArrayLike | None = None,
        table_z: float | None = None,
        scene_points_world: npt.ArrayLike | None = None,
        waive: Iterable[str] = (),
        camera_pos_world: npt.ArrayLike | None = None,
    ) -> GraspRequest:
        """Shapes checked here; what the numbers mean is the gate's (`plan_grasp`). A cloud
        that is not of a float dtype is refused here, before it is converted."""
        w = check_waivers(waive)
        waived = check_cloud_dtype(points_world, w)
        c = as_array(box_centers, (None, 3), "box_centers", finite=False)
        return cls(
            as_array(points_world, (None, 3), "points_world", finite=False),
            as_array(q_current, (None,), "q_current", finite=False),
            c,
            as_array(box_half_sizes, (len(c), 3), "box_half_sizes", finite=False),
            None
            if box_rotations is None
            else as_array(box_rotations, (len(c), 3, 3), "box_rotations", finite=False),
            None if T_world_base is None else as_array(T_world_base, (4, 4), "T_world_base", finite=False),
            None if table_z is None else float(table_z),
            None
            if scene_points_world is None
            else as_array(scene_points_world, (None, 3), "scene_points_world", finite=False),
            w,
            tuple(waived),
            None if camera_pos_world is None else as_array(camera_pos_world, (3,), "camera_pos_world"),
        )


@dataclass(frozen=True)
class GraspCommand:
    decision: Decision
    approach: np.ndarray  # [T, J]
    dt: float
    closing: np.ndarray  # [C, H] hand joint targets, closing_dt apart, theta_p -> theta_g
    closing_dt: float
    stiffness_gain: float
    lift_height: float
    waived: tuple[str, ...] = ()  # the gate checks that would have refused the request, waived

    def to_json(self) -> str:
        return json.dumps(
            {
                "strategy": self.decision.strategy,
                "score": self.decision.score,
                "approach": self.approach.tolist(),
                "dt": self.dt,
                "closing": self.closing.tolist(),
                "closing_dt": self.closing_dt,
                "stiffness_gain": self.stiffness_gain,
                "lift_height": self.lift_height,
                "waived": list(self.waived),
            }
        )


def plan_grasp(
    request: GraspRequest,
    strategy: Strategy,
    basis: BasisPointSet,
    close_time: float = 0.5,
    closing_dt: float = 0.02,
    occluded_depth: float = OCCLUDED_DEPTH,
) -> GraspCommand:
    """Decide with ``strategy`` and return the command; `PlanningError` when nothing is executable
    (the decision's reason says why: no collision-free trajectory, or abstention). The safety gate
    (`fpte.pipeline.sanity`) runs first: `SanityError` for input no real scene produces.
    ``occluded_depth`` > 0 fills the object's unseen side for the planner (`planning_world`); it
    needs the request's ``camera_pos_world`` (`ConfigError` without it)."""
    from fpte.planning.world_model import WorldModel
    from fpte.sim.execution import ExecutionConfig, smoothstep_cubic

    robot = strategy.robot
    if request.q_current.shape != (robot.n_joints,):
        raise PlanningError(f"q_current: expected {robot.n_joints} joints, got {request.q_current.shape}")
    T_wb = np.eye(4) if request.T_world_base is None else request.T_world_base
    waived = gate(
        robot,
        request.points_world,
        request.q_current,
        T_wb,
        request.table_z,
        request.box_centers,
        request.box_half_sizes,
        request.box_rotations,
        waive=request.waive,
    )
    obs = observation_from_cloud(
        request.points_world, basis, request.table_z, request.scene_points_world, request.camera_pos_world
    )
    check_occluded_depth(occluded_depth)
    if occluded_depth > 0 and request.camera_pos_world is None:
        raise ConfigError("occluded_depth > 0 needs the camera's position (camera_pos_world, --camera-pos)")
    boxes = WorldModel.from_boxes(request.box_centers, request.box_half_sizes, request.box_rotations)
    world = planning_world(obs, boxes, occluded_depth)
    if strategy.planner_for(T_wb).teleports:
        raise ConfigError(
            f"planner {strategy.config.planner!r} places the robot at its goal, which only a simulator "
            "can do; a real robot needs a planner that moves it there (fabrics, trajopt, rrt)"
        )
    with waiving(request.waive, reported=True):
        d = strategy.decide(obs, world, request.q_current, T_wb)
    if d.trajectory is None or d.theta_grasp is None:
        raise NoGraspError(f"no grasp to execute: {d.reason}")
    n = max(1, int(round(close_time / closing_dt)))
    s = smoothstep_cubic(np.arange(1, n + 1) / n)[:, None]
    theta_p = d.trajectory[-1, robot.n_arm :]
    cfg = ExecutionConfig()
    lift = command_lift_height(robot, T_wb, d.trajectory[-1], d.theta_grasp, request, cfg)
    return GraspCommand(
        decision=d,
        approach=d.trajectory,
        dt=d.dt,
        closing=theta_p + s * (d.theta_grasp - theta_p),
        closing_dt=closing_dt,
        stiffness_gain=cfg.stiffness_gain,
        lift_height=lift,
        waived=request.waived + waived,
    )


def command_lift_height(
    robot: RobotModel,
    T_world_base: np.ndarray,
    q_pre: np.ndarray,
    theta_grasp: np.ndarray,
    request: GraspRequest,
    cfg: ExecutionConfig,
) -> float:
    """The lift the command asks for: the simulator's straight `ExecutionConfig.lift_height`,
    shortened under an obstacle box above the robot or the object (a shelf's top board) as the
    simulator shortens it (`fpte.sim.overhead.lift_room`, with the object's cloud as its
    bounds); at least ``min_lift``."""
    from fpte.robot.kinematics import BatchKinematics
    from fpte.robot.numba_kinematics import PackedTree
    from fpte.sim.overhead import boxes_bounds, lift_room

    if not cfg.adapt_lift_to_obstacles or len(request.box_centers) == 0:
        return cfg.lift_height
    q = np.array(q_pre, dtype=float)[None]
    q[0, robot.n_arm :] = theta_grasp
    pts = request.points_world[np.isfinite(request.points_world).all(axis=1)]
    n_ticks = max(1, int(round(cfg.lift_time / cfg.control_dt)))
    room = lift_room(
        robot, q, boxes_bounds(request.box_centers, request.box_half_sizes, request.box_rotations),
        (pts.min(axis=0), pts.max(axis=0)), cfg.lift_height, n_ticks, cfg.lift_damping, cfg.lift_clearance,
        PackedTree.from_robot(robot, T_world_base).palm_jacobian, BatchKinematics(robot, T_world_base),
    )  # fmt: skip
    return float(np.clip(room[0], cfg.min_lift, cfg.lift_height))

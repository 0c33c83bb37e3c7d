"""The lift's room in the choice: under an obstacle above the object (a shelf's top board), a
candidate whose straight lift would bring the robot or the object within the script's clearance
of the board after less than `LiftRoomConfig.min_room` is chosen only when no other is.

The evaluator sees the object's cloud and the grasp, not the board: in a shelf its best-scored
candidate is often one whose lift meets the board at once (`docs/experiments.md`, "0.30.0").
The execution script, in simulation and in the command `fpte grasp` writes, lifts such a grasp
by at least `ExecutionConfig.min_lift` into the board's clearance, or by a centimetre or two.
The room is the script's own (`fpte.sim.overhead.lift_room`): the robot's collision spheres at
the terminal arm joints with the hand at theta_g, and the cloud's bounds carried up with the
palm, against the world's boxes that lie wholly above the cloud. Without such a box nothing is
computed and every choice is as before.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpte.errors import ConfigError
from fpte.robot import RobotModel


@dataclass(frozen=True)
class LiftRoomConfig:
    enabled: bool = True
    min_room: float = 0.03  # m: the script's `ExecutionConfig.min_lift`
    max_checked: int = 32  # candidates whose room is computed, best-scored first
    n_ticks: int = 50  # steps of the replayed lift (3 mm each for the 15 cm lift)

    def __post_init__(self) -> None:
        if (
            not (np.isfinite(self.min_room) and self.min_room >= 0)
            or self.max_checked < 1
            or self.n_ticks < 1
        ):
            raise ConfigError(
                f"LiftRoomConfig: min_room >= 0 m, max_checked and n_ticks >= 1; got {self.min_room}, "
                f"{self.max_checked}, {self.n_ticks}"
            )


def overhead_boxes(world: object, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """World axis-aligned bounds (lo [O, 3], hi [O, 3]) of the planner world's boxes whose
    bottom lies above the cloud's top, or None where there is none (or no world of boxes)."""
    from fpte.sim.overhead import boxes_bounds

    centers = getattr(world, "box_centers", None)
    if centers is None or len(centers) == 0 or len(points_world) == 0:
        return None
    lo, hi = boxes_bounds(centers, world.box_half_sizes, world.box_rotations)  # type: ignore[attr-defined]
    above = lo[:, 2] > float(np.max(points_world[:, 2]))
    if not above.any():
        return None
    return lo[above], hi[above]


def lift_rooms(
    robot: RobotModel,
    T_world_base: np.ndarray,
    q_terminal: np.ndarray,
    thetas_grasp: np.ndarray,
    boxes: tuple[np.ndarray, np.ndarray],
    points_world: np.ndarray,
    cfg: LiftRoomConfig,
) -> np.ndarray:
    """[n] the room (m) of the lift from each terminal state q_terminal [n, J] with its hand
    closed to thetas_grasp [n, H], as the execution script replays it."""
    from fpte.robot.kinematics import BatchKinematics
    from fpte.robot.numba_kinematics import PackedTree
    from fpte.sim.execution import ExecutionConfig
    from fpte.sim.overhead import lift_room

    e = ExecutionConfig()
    q = np.array(q_terminal, dtype=float)
    q[:, robot.n_arm :] = thetas_grasp
    return lift_room(
        robot, q, boxes, (points_world.min(axis=0), points_world.max(axis=0)), e.lift_height, cfg.n_ticks,
        e.lift_damping, e.lift_clearance, PackedTree.from_robot(robot, T_world_base).palm_jacobian,
        BatchKinematics(robot, T_world_base),
    )  # fmt: skip


def roomy(
    robot: RobotModel,
    T_world_base: np.ndarray,
    world: object,
    points_world: np.ndarray,
    scores: np.ndarray,
    candidates: np.ndarray,
    q_terminal: np.ndarray,
    thetas_grasp: np.ndarray,
    cfg: LiftRoomConfig,
) -> np.ndarray | None:
    """[K] bool: the candidates (a [K] bool mask of those that may be chosen) among the
    ``max_checked`` best-scored whose lift has at least ``min_room``; None where the rule does
    not apply (disabled, or nothing overhead)."""
    if not cfg.enabled:
        return None
    boxes = overhead_boxes(world, points_world)
    if boxes is None:
        return None
    s = np.where(candidates, np.nan_to_num(scores, nan=-np.inf), -np.inf)
    top = np.argsort(-s, kind="stable")[: cfg.max_checked]
    top = top[np.isfinite(s[top])]
    ok = np.zeros(len(scores), bool)
    if len(top):
        room = lift_rooms(robot, T_world_base, q_terminal[top], thetas_grasp[top], boxes, points_world, cfg)
        ok[top] = room >= cfg.min_room
    return ok

"""`HandKinematics`: the hand view of the kinematic tree, with the fingertip bookkeeping that
the grasp heuristic asks for (which joints move which fingertip, the fingertip spheres and
radius). Forward kinematics and Jacobians are `KinematicTree.hand`'s (no arm, palm frame);
`fingertip_ik` and the hand's self clearance run in the compiled `HandKernels`.
"""

from __future__ import annotations

from functools import cached_property

import mujoco
import numpy as np
import numpy.typing as npt
import torch

from fpte._validate import as_array
from fpte.errors import ShapeError
from fpte.robot.chain import KinematicTree
from fpte.robot.hand_kernels import HandKernels
from fpte.robot.robot_model import RobotModel
from fpte.robot.self_collision import allowed_self_pairs
from fpte.robot.self_pairs import SelfPairTable


class HandKinematics:
    """Hand-only forward kinematics and fingertip Jacobians in the palm-site frame, in numpy.

    The restriction of the robot's `KinematicTree` to the bodies below
    ``robot.hand_root_body`` and the hand joints (`KinematicTree.hand`), evaluated for B hand
    configurations at once; it agrees with `BatchKinematics` (which needs the whole arm) to
    machine precision and is much faster for the many small solves of the fingertip IK.
    Only hinge joints are supported.
    """

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self.view = KinematicTree(robot).hand()
        v = self.view
        m = robot.mj_model
        self.n_tips = v.n_sites
        self.tip_joint_mask = v.joint_mask  # [F, H] the joints that move each tip
        self.sphere_index = v.sphere_index  # the hand's spheres among robot.collision_spheres
        self.sphere_radii = v.sphere_radii
        tip_bodies = {int(v.bodies[s]) for s in v.site_slot}
        radii = [
            m.geom_size[g, 0]
            for g in range(m.ngeom)
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE and int(m.geom_bodyid[g]) in tip_bodies
        ]
        self.tip_radius = float(max(radii, default=0.0))
        # the collision spheres of the fingertips (the spheres centred on a fingertip site)
        tip_sites = np.column_stack([v.site_slot, v.site_pos])
        sph = np.column_stack([v.sphere_slot, v.sphere_local])
        self.tip_sphere_index = np.array(
            [i for i, row in enumerate(sph) if np.any(np.all(np.abs(tip_sites - row) < 1e-9, axis=1))],
            dtype=int,
        )

    def forward(self, thetas: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """thetas [B, H] -> (fingertip sites [B, F, 3], hand collision-sphere centres [B, S, 3])
        in the palm frame."""
        th = as_array(thetas, (None, self.robot.n_hand), "thetas")
        R, p, _, _ = self.view.frames(th)
        return self.view.site_positions(R, p), self.view.sphere_centres(R, p)

    def jacobians(self, thetas: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """thetas [B, H] -> (fingertips [B, F, 3], position Jacobians [B, F, 3, H]), palm frame."""
        th = as_array(thetas, (None, self.robot.n_hand), "thetas")
        R, p, axes, anchors = self.view.frames(th)
        tips = self.view.site_positions(R, p)
        return tips, self.view.jacobian_of(tips, axes, anchors, rotation=False)

    @cached_property
    def kernels(self) -> HandKernels:
        """The compiled fingertip IK and self clearance of this hand (`HandKernels`)."""
        return HandKernels.from_hand(self)

    @cached_property
    def self_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """The planners' self-collision pairs among the hand's spheres (i [P], j [P]), as
        indices into `forward`'s spheres."""
        pairs = allowed_self_pairs(self.robot)
        local = np.full(len(self.robot.collision_spheres), -1)
        local[self.sphere_index] = np.arange(len(self.sphere_index))
        li, lj = local[pairs[:, 0]], local[pairs[:, 1]]
        both = (li >= 0) & (lj >= 0)
        return li[both], lj[both]

    @cached_property
    def self_pair_table(self) -> SelfPairTable:
        """`self_pairs` grouped by body pair (`SelfPairTable`, float64, CPU)."""
        i, j = self.self_pairs
        spheres = self.robot.collision_spheres
        idx = self.sphere_index
        return SelfPairTable(
            np.stack([i, j], 1),
            np.unique(np.asarray(spheres.bodies)[idx], return_inverse=True)[1],  # body ids
            spheres.centers_body[idx],
            self.sphere_radii,
            np.zeros((1, len(idx))),  # no sweeps here: only `min_below` is used
            torch.float64,
            torch.device("cpu"),
        )


def fingertip_ik(
    hand: HandKinematics,
    thetas_start: npt.ArrayLike,
    targets_palm: npt.ArrayLike,
    active: npt.ArrayLike | None = None,
    iterations: int = 40,
    damping: float = 0.01,
    step_limit: float = 0.25,
    theta_rest: npt.ArrayLike | None = None,
    rest_gain: float = 0.2,
) -> tuple[np.ndarray, np.ndarray]:
    """Damped-least-squares fingertip IK, every finger on its own joints, B problems at once.

    thetas_start [B, H]; targets_palm [B, F, 3] fingertip-site targets in the palm frame;
    active [B, F] (default all): inactive fingers keep their start joints. A finger has more
    joints than its tip has coordinates: ``theta_rest`` ([H] or [B, H]) picks the posture, by
    pulling the joints toward it (``rest_gain`` per iteration) in the Jacobian's null space.
    Returns (thetas [B, H] within the joint limits, residual [B, F] m; 0 where inactive).
    Compiled (`HandKernels.ik`).
    """
    robot = hand.robot
    th = as_array(thetas_start, (None, robot.n_hand), "thetas_start")
    B, F = th.shape[0], hand.n_tips
    tg = as_array(targets_palm, (B, F, 3), "targets_palm")
    act = np.ones((B, F), bool) if active is None else np.asarray(active, bool)
    if act.shape != (B, F):
        raise ShapeError(f"active: expected shape ({B}, {F}), got {act.shape}")
    lo, hi = (lim[robot.n_arm :] for lim in robot.joint_limits)
    rest = None if theta_rest is None else np.broadcast_to(np.asarray(theta_rest, dtype=float), th.shape)
    out, resid, _ = hand.kernels.ik(th, tg, act, iterations, damping, step_limit, rest, rest_gain, lo, hi)
    return out, resid

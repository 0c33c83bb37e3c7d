"""`HandKinematics`: the hand view of the kinematic tree, with the fingertip bookkeeping that
the grasp heuristic asks for (which joints move which fingertip, the fingertip spheres and
radius). Forward kinematics and Jacobians are `KinematicTree.hand`'s (no arm, palm frame).
"""

from __future__ import annotations

from functools import cached_property

import mujoco
import numpy as np
import numpy.typing as npt
import torch

from fpte._validate import as_array
from fpte.robot.chain import KinematicTree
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
    def compiled(self) -> object:
        """The compiled fingertip IK's view of this hand (`fpte.grasp.fused.HandChain`)."""
        from fpte.grasp.fused import HandChain

        return HandChain.from_hand(self)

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

"""`RobotModel`: everything fpte needs to know about an arm + hand, in one description.

Nothing else in fpte hard-codes the number of joints: arm and hand joint names, the palm and
fingertip sites, limits and the collision-sphere approximation all come from here, so a user can
bring another arm and hand by writing another `RobotModel`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import mujoco
import numpy as np

from fpte.errors import JointLimitError, RobotModelError, ShapeError
from fpte.robot.lbr4_allegro import (
    ARM_JOINTS,
    FINGERTIP_SITES,
    HAND_JOINTS,
    PALM_SITE,
    Lbr4AllegroConfig,
    lbr4_allegro_mjcf,
)
from fpte.robot.rotations import mj_quat_matrix
from fpte.robot.self_collision import structural_contact_pairs


@dataclass(frozen=True)
class CollisionSpheres:
    """Sphere approximation of the robot: sphere s sits at ``centers_body[s]`` in ``bodies[s]``."""

    bodies: tuple[str, ...]
    centers_body: np.ndarray  # [S, 3]
    radii: np.ndarray  # [S]

    def __len__(self) -> int:
        return len(self.bodies)


@dataclass(frozen=True, eq=False)
class RobotModel:
    """An arm carrying a hand, described by MJCF plus the names fpte needs.

    The joint vector of every fpte API is ``arm_joints + hand_joints`` in that order (J entries);
    hand-only vectors (theta_p, theta_g) follow ``hand_joints`` (H entries).
    """

    name: str
    mjcf: str
    base_body: str
    arm_joints: tuple[str, ...]
    hand_joints: tuple[str, ...]
    palm_site: str
    fingertip_sites: tuple[str, ...]
    hand_root_body: str
    velocity_limits: np.ndarray  # [J] rad/s
    q_home: np.ndarray  # [J]
    theta_open: np.ndarray  # [H] a wide-open hand
    excluded_pairs: tuple[tuple[str, str], ...] = ()  # body pairs never checked for collision
    sphere_spacing: float = 0.75  # spacing of spheres along a capsule, in radii (sag < 8%)
    _extra_spheres: tuple[tuple[str, tuple[float, float, float], float], ...] = field(default=())

    def __post_init__(self) -> None:
        m = self.mj_model
        for j in self.joint_names:
            if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) < 0:
                raise RobotModelError(f"robot {self.name!r}: joint {j!r} is not in its MJCF")
        for s in (self.palm_site, *self.fingertip_sites):
            if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) < 0:
                raise RobotModelError(f"robot {self.name!r}: site {s!r} is not in its MJCF")
        for b in (self.base_body, self.hand_root_body):
            if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) < 0:
                raise RobotModelError(f"robot {self.name!r}: body {b!r} is not in its MJCF")
        if self.velocity_limits.shape != (self.n_joints,):
            raise RobotModelError(
                f"velocity_limits must have {self.n_joints} entries, got {self.velocity_limits.shape}"
            )
        if m.nu != self.n_joints:
            raise RobotModelError(
                f"robot {self.name!r}: expected one position actuator per joint "
                f"({self.n_joints}), found {m.nu}"
            )
        self.check_configuration(self.q_home, "q_home")

    # ---------------------------------------------------------------- sizes and names
    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.arm_joints + self.hand_joints

    @property
    def n_arm(self) -> int:
        return len(self.arm_joints)

    @property
    def n_hand(self) -> int:
        return len(self.hand_joints)

    @property
    def n_joints(self) -> int:
        return self.n_arm + self.n_hand

    # ---------------------------------------------------------------- compiled model
    @cached_property
    def mj_model(self) -> mujoco.MjModel:
        try:
            return mujoco.MjModel.from_xml_string(self.mjcf)
        except ValueError as exc:
            raise RobotModelError(f"robot {self.name!r}: MJCF does not compile: {exc}") from exc

    def spec(self) -> mujoco.MjSpec:
        """A fresh editable MjSpec of the robot alone (base at the world origin)."""
        return mujoco.MjSpec.from_string(self.mjcf)

    @cached_property
    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower [J], upper [J]) in radians."""
        m = self.mj_model
        ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in self.joint_names]
        rng = m.jnt_range[ids]
        return rng[:, 0].copy(), rng[:, 1].copy()

    @cached_property
    def qpos_indices(self) -> np.ndarray:
        """qpos address of each joint in the robot-only model, [J]."""
        m = self.mj_model
        return np.array(
            [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in self.joint_names]
        )

    def hand_slice(self) -> slice:
        return slice(self.n_arm, self.n_joints)

    def check_configuration(self, q: np.ndarray, name: str = "q", atol: float = 1e-6) -> None:
        """Raise JointLimitError if any configuration in q [..., J] leaves the joint limits."""
        q = np.asarray(q, dtype=float)
        if q.shape[-1:] != (self.n_joints,):
            raise ShapeError(f"{name}: last dimension must be J={self.n_joints}, got {q.shape}")
        lo, hi = self.joint_limits
        bad = (q < lo - atol) | (q > hi + atol)
        if np.any(bad):
            idx = np.argwhere(bad)[0]
            j = int(idx[-1])
            raise JointLimitError(
                f"{name}: joint {self.joint_names[j]!r} = {float(q[tuple(idx)]):.4f} rad is outside "
                f"[{lo[j]:.4f}, {hi[j]:.4f}] ({int(bad.sum())} violations); clip to "
                f"RobotModel.joint_limits"
            )

    def clip_to_limits(self, q: np.ndarray) -> np.ndarray:
        lo, hi = self.joint_limits
        return np.clip(q, lo, hi)

    # ---------------------------------------------------------------- sphere approximation
    @cached_property
    def collision_spheres(self) -> CollisionSpheres:
        """Spheres covering every collision geom of the robot (capsules, spheres, boxes,
        cylinders), derived from the compiled model so any MJCF robot gets one."""
        m = self.mj_model
        bodies: list[str] = []
        centers: list[np.ndarray] = []
        radii: list[float] = []
        base_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, self.base_body)
        for g in range(m.ngeom):
            if m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0:
                continue
            b = int(m.geom_bodyid[g])
            if b == 0 or b == base_id:
                continue  # the fixed base never moves; the world model handles it
            bname = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
            pos = m.geom_pos[g]
            rot = mj_quat_matrix(m.geom_quat[g])
            size = m.geom_size[g]
            t = int(m.geom_type[g])
            local: list[tuple[np.ndarray, float]] = []
            if t == int(mujoco.mjtGeom.mjGEOM_SPHERE):
                local.append((np.zeros(3), float(size[0])))
            elif t in (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER)):
                r, half = float(size[0]), float(size[1])
                n = max(2, int(np.ceil(2 * half / (self.sphere_spacing * r))) + 1)
                for z in np.linspace(-half, half, n):
                    local.append((np.array([0.0, 0.0, z]), r))
            elif t == int(mujoco.mjtGeom.mjGEOM_BOX):
                # spheres of the box's smallest half-size on a grid spaced one radius apart:
                # radius 1.2 r: bulges 0.2 r past the faces, keeps the edges and corners covered
                r = float(np.min(size))
                step = r
                axes = []
                for s in size:
                    c = max(1, int(np.ceil(2 * (s - r) / step)) + 1)
                    axes.append(np.linspace(-(s - r), s - r, c) if c > 1 else np.zeros(1))
                for x in axes[0]:
                    for y in axes[1]:
                        for z in axes[2]:
                            local.append((np.array([x, y, z]), 1.2 * r))
            else:
                raise RobotModelError(
                    f"geom {g} of robot {self.name!r}: type {t} has no sphere approximation; "
                    "use capsules, spheres, cylinders or boxes for collision geometry"
                )
            for c_local, r_local in local:
                bodies.append(bname)
                centers.append(pos + rot @ c_local)
                radii.append(r_local)
        for bname, c_extra, r_extra in self._extra_spheres:
            bodies.append(bname)
            centers.append(np.asarray(c_extra, dtype=float))
            radii.append(r_extra)
        return CollisionSpheres(tuple(bodies), np.array(centers), np.array(radii))

    # ---------------------------------------------------------------- factories
    @classmethod
    def lbr4_allegro(cls, cfg: Lbr4AllegroConfig | None = None) -> RobotModel:
        """The paper's robot: a 7-DoF KUKA LBR4 with a 16-DoF Allegro right hand."""
        cfg = cfg or Lbr4AllegroConfig()
        raw = mujoco.MjModel.from_xml_string(lbr4_allegro_mjcf(cfg))
        # the thumb's proximal links move inside the palm's box: structural, like the sampled ones
        excluded = tuple(
            sorted(
                set(structural_contact_pairs(raw))
                | {("hand_root", "thumb_link0"), ("hand_root", "thumb_link2")}
            )
        )
        q_home = np.zeros(len(ARM_JOINTS) + len(HAND_JOINTS))
        q_home[:7] = np.deg2rad([0.0, -30.0, 0.0, 80.0, 0.0, -70.0, 0.0])
        theta_open = np.array([0.0, 0.1, 0.1, 0.1] * 3 + [0.4, 0.2, 0.1, 0.1])
        q_home[7:] = theta_open
        return cls(
            name="lbr4_allegro",
            mjcf=lbr4_allegro_mjcf(cfg, excluded),
            base_body="robot_base",
            arm_joints=ARM_JOINTS,
            hand_joints=HAND_JOINTS,
            palm_site=PALM_SITE,
            fingertip_sites=FINGERTIP_SITES,
            hand_root_body="hand_root",
            velocity_limits=np.concatenate(
                [np.deg2rad(cfg.arm.velocity_limits_deg), np.full(len(HAND_JOINTS), 3.0)]
            ),
            q_home=q_home,
            theta_open=theta_open,
            excluded_pairs=excluded,
        )

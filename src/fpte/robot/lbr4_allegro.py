"""MJCF of a KUKA LBR4 (LWR4+) arm with an Allegro right hand on its flange.

Written for fpte from the published kinematic parameters (link offsets, joint axes, limits).
Collision geometry is primitive (capsules, boxes, spheres) and sized like the real links; the
fingertips are hemispheres. Everything is in the robot base frame, metres and radians.

Hand frame (the ``hand_root`` body, the Allegro palm link): z along the fingers, x the palm
normal (the fingers curl toward +x), y toward the index finger and the thumb.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fpte.robot.rotations import quat_from_axis_angle, quat_from_rpy

ARM_JOINTS: tuple[str, ...] = tuple(f"arm_j{i}" for i in range(1, 8))
FINGERS: tuple[str, ...] = ("index", "middle", "ring", "thumb")
HAND_JOINTS: tuple[str, ...] = tuple(f"{f}_j{i}" for f in FINGERS for i in range(4))
FINGERTIP_SITES: tuple[str, ...] = tuple(f"{f}_tip" for f in FINGERS)
PALM_SITE = "palm"


@dataclass(frozen=True)
class Lbr4Params:
    """KUKA LBR4 kinematics (facts from the published description)."""

    base_to_j1: float = 0.102
    d1: float = 0.3105  # base to shoulder (J2) axis
    d3: float = 0.40  # shoulder to elbow (J4)
    d5: float = 0.39  # elbow to wrist (J6)
    d7: float = 0.078  # wrist to flange
    axes: tuple[tuple[float, float, float], ...] = (
        (0, 0, 1),
        (0, -1, 0),
        (0, 0, 1),
        (0, 1, 0),
        (0, 0, 1),
        (0, -1, 0),
        (0, 0, 1),
    )
    limits_deg: tuple[float, ...] = (170, 120, 170, 120, 170, 120, 170)
    # joint speed limits of the LBR4 (deg/s), used by planners for time parameterization
    velocity_limits_deg: tuple[float, ...] = (110, 110, 128, 128, 204, 184, 184)
    link_radius: tuple[float, ...] = (0.07, 0.065, 0.065, 0.06, 0.06, 0.055, 0.045)
    link_mass: tuple[float, ...] = (2.7, 2.7, 2.5, 2.5, 1.7, 1.6, 0.3)


@dataclass(frozen=True)
class AllegroParams:
    """Allegro right hand kinematics (facts from the published description)."""

    finger_base_y: tuple[float, ...] = (0.0435, 0.0, -0.0435)  # index, middle, ring
    finger_base_z: tuple[float, ...] = (-0.001542, 0.0007, -0.001542)
    finger_roll_deg: tuple[float, ...] = (-5.0, 0.0, 5.0)
    finger_links: tuple[float, ...] = (0.0164, 0.054, 0.0384, 0.0267)
    finger_limits: tuple[tuple[float, float], ...] = (
        (-0.47, 0.47),
        (-0.196, 1.61),
        (-0.174, 1.709),
        (-0.227, 1.618),
    )
    thumb_base: tuple[float, float, float] = (-0.0182, 0.019333, -0.045987)
    thumb_base_rpy: tuple[float, float, float] = (np.pi, -1.48353, 1.5708)
    thumb_offset: tuple[float, float, float] = (-0.027, 0.005, 0.0399)
    thumb_links: tuple[float, ...] = (0.0177, 0.0514, 0.0423)
    thumb_limits: tuple[tuple[float, float], ...] = (
        (0.263, 1.396),
        (-0.105, 1.163),
        (-0.189, 1.644),
        (-0.162, 1.719),
    )
    palm_size: tuple[float, float, float] = (0.0408, 0.113, 0.095)
    palm_center: tuple[float, float, float] = (-0.0093, 0.0, -0.0475)
    palm_mass: float = 0.415
    link_half_width: float = 0.0098
    tip_radius: float = 0.012
    mount_length: float = 0.01  # flange adapter between the LBR4 flange and the palm


@dataclass(frozen=True)
class Gains:
    """Position-actuator gains and joint limits (N m / rad, N m s / rad, N m). See docs/physics.md."""

    arm_kp: tuple[float, ...] = (4000, 4000, 2000, 2000, 1000, 600, 300)
    arm_damping_ratio: float = 1.0
    # Allegro finger joint stiffness and damping: 3 N m/rad and 0.1 N m s/rad are the PD gains
    # that the widely used simulated Allegro hands run with (Isaac Gym's AllegroHand task,
    # Qi et al. 2022 "In-Hand Object Rotation via Rapid Motor Adaptation"); at 0.7 N m they
    # saturate 0.23 rad from the set-point, as the real hand's current-limited servos do.
    hand_kp: float = 3.0
    hand_kv: float = 0.1
    arm_armature: float = 0.2
    # reflected rotor inertia of the Allegro's geared DC motors (order 1e-3 kg m^2 at the joint);
    # TOOL-NOTES: small finger links at dt = 0.002 need armature or they blow up
    hand_armature: float = 0.003
    hand_damping: float = 0.05
    # Allegro Hand V4 (Wonik Robotics spec sheet): about 0.7 N m continuous per finger joint.
    # The servo never exerts more, also after stiffening.
    hand_force_limit: float = 0.7
    # LBR4 (KUKA LWR4+ data sheet): 176 N m at J1-J2, 100 N m at J3-J5, 38 N m at J6-J7
    arm_force_limit: tuple[float, ...] = (176, 176, 100, 100, 100, 38, 38)


@dataclass(frozen=True)
class ContactParams:
    """Friction and solver settings of the robot's contacts (see docs/physics.md).

    Elliptic friction cones with ``impratio`` > 1 are MuJoCo's documented setting for grasping:
    the pyramidal default and impratio 1 let a held object creep out of the soft frictional
    constraint (TOOL-NOTES: grasps slip at impratio 1). Friction is the sliding coefficient.

    The hand's geoms have contact ``priority`` above the table's and the objects', so MuJoCo
    takes a hand contact's friction, condim, solref and solimp from the hand geom: a fingertip
    contact runs at the pad's parameters below, a link or palm contact at the link's. Each
    hand material has a range of sliding coefficients over the surfaces it meets; the object's
    own coefficient places a scene within both ranges (`fpte.sim.materials`). The values in
    the model are the ranges' middles.
    """

    impratio: float = 5.0  # frictional/normal impedance ratio; 10 was generous (docs/physics.md)
    # hand contacts take the hand geom's parameters: above the table (2) and objects (1)
    priority: int = 3
    # silicone fingertip pad on household surfaces (finger pad on glass 0.78; rubber on
    # concrete 0.8 kinetic, 1.0 static; docs/physics.md)
    tip_friction: tuple[float, float] = (0.6, 0.9)
    # aluminium links and palm (aluminium 0.30-0.45 static; leather on metal 0.4; docs/physics.md)
    link_friction: tuple[float, float] = (0.3, 0.5)
    # torsional friction (m): a contact patch of about 1 cm radius on a soft pad
    torsional_friction: float = 0.01
    rolling_friction: float = 0.0001
    # tip contact stiffness: time constant 4 ms (twice dt = 2 ms, MuJoCo's stability rule)
    tip_solref: tuple[float, float] = (0.004, 1.0)
    tip_solimp: tuple[float, float, float] = (0.95, 0.99, 0.001)


@dataclass(frozen=True)
class Lbr4AllegroConfig:
    arm: Lbr4Params = field(default_factory=Lbr4Params)
    hand: AllegroParams = field(default_factory=AllegroParams)
    gains: Gains = field(default_factory=Gains)
    contacts: ContactParams = field(default_factory=ContactParams)
    hand_roll_deg: float = 0.0  # mounting roll of the hand about the flange axis


def _f(v: float) -> str:
    return f"{v:.6g}"


def _v(vs: tuple[float, ...] | np.ndarray | list[float]) -> str:
    return " ".join(_f(float(v)) for v in vs)


def _arm_xml(p: Lbr4Params, g: Gains) -> tuple[str, str]:
    """Return (body xml opening tags, closing tags) of the arm chain down to the flange."""
    # joint positions along the (straight, zero-configuration) arm, relative to the previous body
    z_joint = [
        p.base_to_j1,
        p.d1 - p.base_to_j1,
        p.d3 / 2,
        p.d3 / 2,
        p.d5 / 2,
        p.d5 / 2,
        0.0,
    ]
    # extent of each link's capsule along z in its own frame (from joint i to joint i+1)
    z_next = z_joint[1:] + [p.d7]
    opens, closes = [], []
    for i in range(7):
        name = f"arm_link{i + 1}"
        lo = float(np.deg2rad(p.limits_deg[i]))
        r = p.link_radius[i]
        length = z_next[i]
        if i == 6:  # keep the last capsule's cap below the flange
            length = max(length - r, 0.0)
        geoms = []
        if length > 2e-3:
            geoms.append(
                f'<geom name="{name}_col" class="arm_col" type="capsule" '
                f'fromto="0 0 0 0 0 {_f(length)}" size="{_f(r)}"/>'
            )
        else:
            geoms.append(f'<geom name="{name}_col" class="arm_col" type="sphere" size="{_f(r)}"/>')
        opens.append(
            f'<body name="{name}" pos="0 0 {_f(z_joint[i])}" gravcomp="1">'
            f'<inertial pos="0 0 {_f(max(length, 0.02) / 2)}" mass="{_f(p.link_mass[i])}" '
            f'diaginertia="{_f(0.02)} {_f(0.02)} {_f(0.005)}"/>'
            f'<joint name="{ARM_JOINTS[i]}" axis="{_v(p.axes[i])}" range="{_f(-lo)} {_f(lo)}" '
            f'armature="{_f(g.arm_armature)}" damping="{_f(0.5)}" '
            f'actuatorfrcrange="{_f(-g.arm_force_limit[i])} {_f(g.arm_force_limit[i])}"/>' + "".join(geoms)
        )
        closes.append("</body>")
    return "".join(opens), "".join(closes)


def _finger_xml(
    name: str,
    pos: tuple[float, float, float],
    quat: np.ndarray,
    axes: tuple[tuple[float, float, float], ...],
    offsets: tuple[tuple[float, float, float], ...],
    limits: tuple[tuple[float, float], ...],
    tip_len: float,
    h: AllegroParams,
) -> str:
    """A 4-joint finger; ``offsets[i]`` places joint i+1 in link i's frame."""
    xml = f'<body name="{name}_base" pos="{_v(pos)}" quat="{_v(quat)}">'
    closes = "</body>"
    w = h.link_half_width
    for i in range(4):
        lo, hi = limits[i]
        body_pos = (0.0, 0.0, 0.0) if i == 0 else offsets[i - 1]
        seg = offsets[i] if i < 3 else (0.0, 0.0, tip_len)
        seg_len = float(np.linalg.norm(seg))
        xml += (
            f'<body name="{name}_link{i}" pos="{_v(body_pos)}" gravcomp="1">'
            f'<inertial pos="{_v(np.asarray(seg) / 2)}" mass="0.02" diaginertia="2e-6 2e-6 1e-6"/>'
            f'<joint name="{name}_j{i}" class="hand_joint" axis="{_v(axes[i])}" '
            f'range="{_f(lo)} {_f(hi)}"/>'
        )
        if seg_len > 0.012:
            xml += (
                f'<geom name="{name}_link{i}_col" class="hand_col" type="capsule" '
                f'fromto="0 0 0 {_v(seg)}" size="{_f(w)}"/>'
            )
        closes += "</body>"
    # fingertip: hemisphere on the last link (a sphere centered where the link ends)
    xml += (
        f'<geom name="{name}_tip_col" class="tip_col" type="sphere" pos="0 0 {_f(tip_len)}" '
        f'size="{_f(h.tip_radius)}"/>'
        f'<site name="{name}_tip" pos="0 0 {_f(tip_len)}" size="0.004" rgba="1 0 0 1"/>'
    )
    return xml + closes


def _hand_xml(h: AllegroParams, roll_deg: float, flange: float) -> str:
    hz = flange + h.mount_length + h.palm_size[2]
    a = np.deg2rad(roll_deg) / 2
    q_roll = np.array([np.cos(a), 0.0, 0.0, np.sin(a)])
    palm_front_x = h.palm_center[0] + h.palm_size[0] / 2
    xml = (
        f'<body name="hand_root" pos="0 0 {_f(hz)}" quat="{_v(q_roll)}" gravcomp="1">'
        f'<inertial pos="{_v(h.palm_center)}" mass="{_f(h.palm_mass)}" '
        f'diaginertia="4e-4 3.5e-4 2e-4"/>'
        f'<geom name="palm_col" class="hand_col" type="box" pos="{_v(h.palm_center)}" '
        f'size="{_v(np.asarray(h.palm_size) / 2)}"/>'
        f'<geom name="mount_col" class="hand_col" type="cylinder" '
        f'pos="0 0 {_f(-h.palm_size[2] - h.mount_length / 2)}" '
        f'size="0.04 {_f(h.mount_length / 2)}"/>'
        f'<site name="{PALM_SITE}" pos="{_f(palm_front_x)} 0 {_f(h.palm_center[2])}" '
        f'size="0.006" rgba="0 0 1 1"/>'
    )
    fl = h.finger_links
    for i, fname in enumerate(("index", "middle", "ring")):
        xml += _finger_xml(
            fname,
            (0.0, h.finger_base_y[i], h.finger_base_z[i]),
            quat_from_axis_angle((1.0, 0.0, 0.0), np.deg2rad(h.finger_roll_deg[i])),
            ((0, 0, 1), (0, 1, 0), (0, 1, 0), (0, 1, 0)),
            ((0, 0, fl[0]), (0, 0, fl[1]), (0, 0, fl[2])),
            h.finger_limits,
            fl[3],
            h,
        )
    tl = h.thumb_links
    xml += _finger_xml(
        "thumb",
        h.thumb_base,
        quat_from_rpy(h.thumb_base_rpy),
        ((-1, 0, 0), (0, 0, 1), (0, 1, 0), (0, 1, 0)),
        (h.thumb_offset, (0, 0, tl[0]), (0, 0, tl[1])),
        h.thumb_limits,
        tl[2],
        h,
    )
    return xml + "</body>"


def lbr4_allegro_mjcf(
    cfg: Lbr4AllegroConfig | None = None,
    excluded_pairs: tuple[tuple[str, str], ...] = (),
) -> str:
    """The robot as a standalone MJCF document (a ``robot_base`` body at the world origin).

    ``excluded_pairs`` are body pairs whose contacts are switched off (structural overlaps).
    """
    cfg = cfg or Lbr4AllegroConfig()
    excludes = "".join(f'<exclude body1="{a}" body2="{b}"/>' for a, b in excluded_pairs)
    g, c = cfg.gains, cfg.contacts
    tip_fr = f"{_f(float(np.mean(c.tip_friction)))} {_f(c.torsional_friction)} {_f(c.rolling_friction)}"
    link_fr = f"{_f(float(np.mean(c.link_friction)))} {_f(c.torsional_friction)} {_f(c.rolling_friction)}"
    arm_open, arm_close = _arm_xml(cfg.arm, g)
    hand = _hand_xml(cfg.hand, cfg.hand_roll_deg, cfg.arm.d7)
    acts = []
    for i, j in enumerate(ARM_JOINTS):
        kp = g.arm_kp[i]
        kv = 2 * g.arm_damping_ratio * np.sqrt(kp * (g.arm_armature + 0.5))
        acts.append(f'<position name="{j}_act" joint="{j}" kp="{_f(kp)}" kv="{_f(kv)}" inheritrange="1"/>')
    for j in HAND_JOINTS:
        acts.append(f'<position name="{j}_act" joint="{j}" class="hand_act" inheritrange="1"/>')
    return f"""<mujoco model="lbr4_allegro">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" cone="elliptic" impratio="{_f(c.impratio)}" integrator="implicitfast"/>
  <default>
    <default class="arm_col">
      <geom contype="1" conaffinity="1" condim="3" group="0" rgba="0.85 0.45 0.1 1"/>
    </default>
    <default class="hand_col">
      <geom contype="1" conaffinity="1" condim="4" friction="{link_fr}" group="0"
            priority="{c.priority}" rgba="0.15 0.15 0.15 1"/>
    </default>
    <default class="tip_col">
      <geom contype="1" conaffinity="1" condim="4" friction="{tip_fr}" group="0" priority="{c.priority}"
            solref="{_v(c.tip_solref)}" solimp="{_v(c.tip_solimp)}" rgba="0.9 0.9 0.9 1"/>
    </default>
    <default class="hand_joint">
      <joint armature="{_f(g.hand_armature)}" damping="{_f(g.hand_damping)}"
             actuatorfrcrange="{_f(-g.hand_force_limit)} {_f(g.hand_force_limit)}"/>
    </default>
    <default class="hand_act">
      <position kp="{_f(g.hand_kp)}" kv="{_f(g.hand_kv)}"/>
    </default>
  </default>
  <worldbody>
    <body name="robot_base">
      <geom name="base_col" class="arm_col" type="cylinder" pos="0 0 0.051" size="0.09 0.051"/>
      {arm_open}
      {hand}
      {arm_close}
    </body>
  </worldbody>
  <contact>{excludes}</contact>
  <actuator>
    {"".join(acts)}
  </actuator>
</mujoco>
"""

"""The configuration of the grasp heuristic (`fpte.grasp.heuristic`) and of its part family's
cut of the cloud (`fpte.grasp.parts`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpte.errors import ConfigError

__all__ = ["ALLEGRO_PRE_GRASP", "HeuristicConfig", "SplitConfig"]

# The Allegro's pinch pre-grasp (index, middle, ring: j0..j3; thumb: j0..j3): fingers half
# curled, thumb opposed. The heuristic's default preshape and the scripted top-down pinch's.
ALLEGRO_PRE_GRASP = (0.0, 0.7, 0.4, 0.2) * 3 + (1.396, 0.1, 0.2, 0.3)


@dataclass(frozen=True)
class HeuristicConfig:
    """Parameters of the heuristic (metres, radians unless named ``_deg``).

    Attributes:
        n_grasps: K, the number of proposals returned.
        standoff_range: palm-face distance from the surface along the approach axis, sampled.
        n_rolls: discrete rolls about the approach axis (evenly spaced, random phase per pose).
        top_down_fraction: share of candidates approaching straight down; the rest approach
            along sampled surface normals.
        max_approach_tilt_deg: largest angle between the approach direction (palm normal) and
            world down; above 90 allows side approaches, below 180 rejects those from under.
        normal_k: neighbours of the PCA normal estimate.
        pinch_offset: where along the finger direction (palm ``z``) the pinch centre sits.
        thumb_lateral: palm ``y`` of the thumb's contact line (the pinch centre's ``y``).
        finger_spacing: lateral distance between neighbouring fingers' contact lines.
        min_finger_spacing: fingers closer than this (narrow objects) are left out of contact.
        contact_depth_fraction: contact depth below the surface point, as a fraction of the
            object's thickness along the approach axis, limited to ``contact_depth_range``.
        contact_x_range: reach of the contacts along the palm normal, from the palm face.
        center_jitter: std of the pinch axis' offset from the object's centre.
        side_top_margin: side approaches raise the pinch axis by up to the object's half height
            less this (uniformly sampled).
        touch_penetration: with the fingertips touching their contacts, no fingertip sphere may
            be deeper than this in the cloud elsewhere (e.g. a bottle's shoulder under its neck).
        contact_tube_radius: cloud points this close to a contact line count as on it.
        pre_clearance: theta_p keeps each fingertip this far out of its contact.
        squeeze: theta_g pushes each fingertip this far past the surface.
        collision_margin: extra clearance of the hand spheres from the hull.
        table_clearance: every hand sphere of theta_p stays this far above the table.
        approach_sweep: theta_p is also checked backed off by these distances along the axis.
        contact_tolerance: a contact counts as reached within this IK residual.
        oversample: candidates drawn per requested grasp and round.
        max_rounds: rounds of sampling before giving up on finding K valid grasps.
        pinch_grasps: add the table pinch family (:mod:`fpte.grasp.pinch`) for objects at most
            ``pinch_max_height`` tall and ``pinch_max_width`` wide across (the narrowest horizontal
            width of the cloud, whatever the object's yaw): index and thumb tips
            ``pinch_table_clearance`` above the table, the palm ``pinch_palm_height_range``
            above the tips and ``pinch_palm_offset_range`` back along the pinch axis, with
            ``pinch_pre_clearance`` and ``pinch_squeeze`` in place of the others'; the pinch
            axis' world yaw drawn from ``pinch_yaw_range``; theta_g drops the two tips to
            ``pinch_grasp_tip_height`` over the table (negative: into it, pressing on it).
        ik_iterations, ik_damping, ik_step_limit: fingertip damped least squares.
        preshape: nominal open hand [H] where the fingertip IK starts; None: the Allegro
            pinch pre-grasp for a 16-joint hand, else the robot's ``theta_open``.
        thumb_site: index of the thumb in ``RobotModel.fingertip_sites`` (-1: the last).
        rim_grasps: add the rim family (:mod:`fpte.grasp.rim`) where the cloud shows an open top.
        hand_self_check: reject a ``theta_p`` whose fingers touch one another (the planners'
            self-collision pairs of the hand, at `fpte.grasp.shape.HAND_SELF_MARGIN`): no collision-free
            trajectory can end there.
        part_grasps: add the part family (:mod:`fpte.grasp.parts`) where the cloud cuts into
            convex parts side by side (a hammer's head and handle).
        view_point: the camera's position (world), which the rim family needs to tell the inner
            face of a wall from the outer; None: the scene's fixed camera (`CameraConfig`).
        seed: the random generator's seed (the proposals are a function of the inputs and it).
    """

    n_grasps: int = 32
    standoff_range: tuple[float, float] = (0.02, 0.06)
    n_rolls: int = 8
    top_down_fraction: float = 0.5
    max_approach_tilt_deg: float = 100.0
    normal_k: int = 16
    pinch_offset: float = 0.06
    thumb_lateral: float = 0.01
    finger_spacing: float = 0.03
    min_finger_spacing: float = 0.025
    contact_depth_fraction: float = 0.5
    contact_depth_range: tuple[float, float] = (0.012, 0.05)
    contact_x_range: tuple[float, float] = (0.045, 0.105)
    center_jitter: float = 0.008
    side_top_margin: float = 0.02
    touch_penetration: float = 0.004
    contact_tube_radius: float = 0.006
    pre_clearance: float = 0.025
    squeeze: float = 0.015
    collision_margin: float = 0.003
    table_clearance: float = 0.008
    approach_sweep: tuple[float, ...] = (0.03, 0.06, 0.09, 0.12)
    contact_tolerance: float = 0.008
    oversample: int = 8
    max_rounds: int = 4
    ik_iterations: int = 40
    ik_damping: float = 0.01
    ik_step_limit: float = 0.25
    preshape: tuple[float, ...] | None = None
    thumb_site: int = -1
    rim_grasps: bool = True
    part_grasps: bool = True
    pinch_grasps: bool = False  # off: it seldom lifts through a planner (docs/experiments.md)
    pinch_max_height: float = 0.045
    pinch_max_width: float = 0.07
    pinch_table_clearance: float = 0.006
    pinch_palm_height_range: tuple[float, float] = (0.07, 0.11)
    pinch_palm_offset_range: tuple[float, float] = (-0.07, -0.04)
    pinch_pre_clearance: float = 0.015
    pinch_squeeze: float = 0.01
    pinch_grasp_tip_height: float = -0.004  # m, the tip spheres' bottom at theta_g over the table
    pinch_yaw_range: tuple[float, float] = (0.0, float(np.pi))  # world yaw of the pinch axis (rad)
    hand_self_check: bool = True
    view_point: tuple[float, float, float] | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        def positive(name: str) -> None:
            if not getattr(self, name) > 0:
                raise ConfigError(f"HeuristicConfig.{name} must be > 0, got {getattr(self, name)}")

        for name in ("n_grasps", "n_rolls", "normal_k", "oversample", "max_rounds", "ik_iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise ConfigError(f"HeuristicConfig.{name} must be an int >= 1, got {v!r}")
        if self.normal_k < 3:
            raise ConfigError(f"HeuristicConfig.normal_k must be >= 3 for a PCA normal, got {self.normal_k}")
        for name in ("standoff_range", "contact_depth_range", "contact_x_range", "pinch_palm_height_range"):
            lo, hi = getattr(self, name)
            if not (0 <= lo <= hi):
                raise ConfigError(f"HeuristicConfig.{name} must be 0 <= lo <= hi, got {(lo, hi)}")
        if self.standoff_range[0] <= 0:
            raise ConfigError("HeuristicConfig.standoff_range must start above 0 (palm off the surface)")
        if not 0.0 <= self.top_down_fraction <= 1.0:
            raise ConfigError(
                f"HeuristicConfig.top_down_fraction must be in [0, 1], got {self.top_down_fraction}"
            )
        if not 0.0 < self.max_approach_tilt_deg <= 180.0:
            raise ConfigError(
                f"HeuristicConfig.max_approach_tilt_deg must be in (0, 180], got {self.max_approach_tilt_deg}"
            )
        for name in (
            "finger_spacing",
            "min_finger_spacing",
            "contact_tolerance",
            "ik_damping",
            "ik_step_limit",
            "contact_tube_radius",
        ):
            positive(name)
        for name in (
            "pre_clearance",
            "squeeze",
            "collision_margin",
            "table_clearance",
            "center_jitter",
            "side_top_margin",
            "touch_penetration",
            "pinch_max_height",
            "pinch_max_width",
            "pinch_table_clearance",
            "pinch_pre_clearance",
            "pinch_squeeze",
        ):
            if getattr(self, name) < 0:
                raise ConfigError(f"HeuristicConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 < self.contact_depth_fraction <= 1.0:
            raise ConfigError(
                f"HeuristicConfig.contact_depth_fraction must be in (0, 1], got {self.contact_depth_fraction}"
            )
        if self.view_point is not None and not (
            len(self.view_point) == 3 and np.all(np.isfinite(np.asarray(self.view_point, dtype=float)))
        ):
            raise ConfigError(
                f"HeuristicConfig.view_point must be 3 finite numbers or None, got {self.view_point}"
            )
        for rng_name in ("pinch_palm_offset_range", "pinch_yaw_range"):
            lo, hi = getattr(self, rng_name)
            if not lo <= hi:
                raise ConfigError(f"HeuristicConfig.{rng_name} must be lo <= hi, got {(lo, hi)}")
        if any(d < 0 for d in self.approach_sweep):
            raise ConfigError("HeuristicConfig.approach_sweep distances must be >= 0")


@dataclass(frozen=True)
class SplitConfig:
    """How the observed cloud is cut into parts.

    Attributes:
        gain: a cut is made when the two parts' extruded hulls fill at most this fraction of
            the volume of the hull of their union.
        max_parts: at most this many parts.
        min_points: each part keeps at least this many observed points.
        cuts: candidate cut positions per axis (quantiles of the points along it).
    """

    gain: float = 0.7
    max_parts: int = 3
    min_points: int = 40
    cuts: int = 15

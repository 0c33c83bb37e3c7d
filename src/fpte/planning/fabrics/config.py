"""`FabricsConfig`: the gains and switches of the fabrics planner (`fpte.planning.fabrics`)."""

from __future__ import annotations

from dataclasses import dataclass

from fpte._validate import check_config_numbers
from fpte.errors import ConfigError
from fpte.planning.backend import check_backend_fields
from fpte.planning.via import ViaConfig


@dataclass(frozen=True)
class FabricsConfig:
    """Gains of the reactive planner. Units: metres, radians, seconds."""

    # integration step (s): 0.03 reached the same targets as 0.02 with every trajectory
    # collision-free, in 2/3 of the steps; 0.04 cut trajectories short (docs/planning.md)
    dt: float = 0.03
    horizon_s: float = 5.0  # longest rollout (s)
    # palm attractor (task space)
    position_gain: float = 40.0  # 1/s^2
    rotation_gain: float = 40.0  # 1/s^2
    position_saturation: float = 0.15  # m: beyond this error the pull no longer grows
    rotation_saturation: float = 1.0  # rad
    task_damping: float = 12.0  # 1/s, on the palm's task-space velocity
    rotation_weight: float = 0.1  # metric weight of the rotation rows (m^2/rad^2)
    # obstacle and self-collision leaves
    obstacle_margin: float = 0.001  # m kept free beyond the sphere radii (world)
    self_margin: float = 0.001  # m between robot spheres
    push_range: float = 0.004  # m: the barrier push acts within this distance (world)
    self_push_range: float = 0.004  # m: the same between robot spheres
    push_gain: float = 0.01  # m^2/s^2 (push = gain * (1/x - 1/range))
    approach_speed: float = 0.02  # m/s: braking and its metric switch on above this speed
    # m: braking acts within this distance. 0.03 (0.25.0: 0.06) lifts what 0.06 lifts on val
    # (default cell 49 against 48 of 100, shelf `tall` 19 of 50 each) and halves the near-field
    # cost of a step: distances are exact only within it (docs/planning.md, 0.26.0)
    brake_range: float = 0.03
    brake_gain: float = 1.5  # dimensionless (brake = gain * xdot^2 / x)
    distance_metric: float = 0.05  # metric scale of the distance leaves (m)
    # joint limits
    limit_margin: float = 0.02  # rad: the joint-limit barrier acts within this distance
    limit_gain: float = 0.5  # rad^2/s^2
    limit_metric: float = 0.05
    # hand joints and arm posture
    hand_gain: float = 60.0  # 1/s^2
    hand_damping: float = 15.0  # 1/s
    posture_gain: float = 1.0  # 1/s^2, arm joints toward q_start (null space)
    posture_metric: float = 0.003
    # damping of the whole blend (speed-dependent)
    damping: float = 1.0  # 1/s everywhere on the arm
    velocity_scale: float = 0.5  # joint speeds are kept within this fraction of the limits
    speed_fraction: float = 0.9  # of those speeds, above which extra braking acts
    speed_damping: float = 20.0  # 1/s per unit of excess speed ratio
    # stopping, output
    rest_velocity: float = 0.01  # rad/s: a copy rests below this joint speed ...
    rest_acceleration: float = 0.2  # rad/s^2: ... and this joint acceleration,
    rest_palm_speed: float = 0.005  # m/s: ... or once its palm moves slower than this ...
    rest_palm_angular_speed: float = 0.02  # rad/s: ... and turns slower than this ...
    rest_hand_velocity: float = 0.05  # rad/s: ... with its hand joints slower than this
    min_time_s: float = 0.3  # never stop before this
    # arrival: a copy also stops once its palm is within arrive_position (m) and
    # arrive_rotation (rad, the angle of the error) of its target, moving slower than
    # arrive_palm_speed (m/s), its hand joints within arrive_hand (rad) of theta_p: the end
    # state is then well inside the reach threshold, and the ~1 s a reached copy spends
    # settling is not simulated (docs/planning.md).
    arrive_position: float = 0.0025
    arrive_rotation: float = 0.087
    arrive_palm_speed: float = 0.02
    arrive_hand: float = 0.02
    check_every: int = 5  # steps between rest checks
    # free steps (the compiled CPU backend): where every distance leaf of a copy is wider than
    # free_clearance (m, beyond the barrier's push) and none would close half its gap within 4
    # steps at its speed, no joint comes within its limit barrier, every sphere stays clear of
    # the world to the midpoint and the palm is farther than free_palm_distance (m) from its
    # target, the copy advances 2 steps of dt on one evaluation of the policy (the state in
    # between on the straight joint-space segment, as a step of dt moves). 1: every step
    # evaluated (the tensor backend always does: on a GPU the copies step together, so it
    # would save nothing)
    free_step_factor: int = 2
    free_clearance: float = 0.008
    free_palm_distance: float = 0.05
    max_waypoints: int = 101  # output subsampled to at most this many states
    # via poses (`fpte.planning.via`): a target with a box overhead (a shelf's board) is
    # approached through the pose in front of it, out from under the box; None: straight at it
    via: ViaConfig | None = ViaConfig()
    hold_before_collision: bool = True
    dtype: str = "float32"  # "float32" | "float64" (the torch backend's; "cpu" is float64)
    # where the rollout runs, by the rule of `fpte.planning.backend`: "auto" runs the compiled
    # rollout (`fabrics.cpu`) on the device "cpu" and the tensor rollout (`fabrics.torch`) on
    # "cuda"; "torch" forces the tensor rollout (the reference), "cpu" the compiled one
    device: str = "cpu"  # "cpu" | "cuda" | "auto" (cuda where torch sees a GPU)
    backend: str = "auto"

    @property
    def distance_reach(self) -> float:
        """m: world distances are exact below this (the brake leaf's range, its margin and 5 mm;
        the final path check reads the rollout's clearances, exact up to here less the
        checker's margin, and takes those above its 3 cm cut without a search)."""
        return self.brake_range + self.obstacle_margin + 0.005

    def __post_init__(self) -> None:
        positive = (
            "dt horizon_s position_gain rotation_gain position_saturation rotation_saturation "
            "push_range self_push_range brake_range approach_speed limit_margin rest_velocity "
            "rest_acceleration rest_palm_speed rest_palm_angular_speed rest_hand_velocity "
            "speed_fraction velocity_scale arrive_position arrive_rotation arrive_palm_speed arrive_hand "
            "free_palm_distance free_clearance"
        ).split()
        nonneg = (
            "task_damping rotation_weight obstacle_margin self_margin push_gain brake_gain "
            "distance_metric limit_gain limit_metric hand_gain hand_damping posture_gain "
            "posture_metric damping speed_damping "
            "min_time_s"
        ).split()
        check_config_numbers(self, positive, nonneg)
        if self.velocity_scale > 1.0:
            raise ConfigError(f"FabricsConfig.velocity_scale must be <= 1, got {self.velocity_scale}")
        if self.free_step_factor not in (1, 2):
            raise ConfigError(f"FabricsConfig.free_step_factor must be 1 or 2, got {self.free_step_factor}")
        if self.check_every < 1 or self.max_waypoints < 2:
            raise ConfigError("FabricsConfig: check_every >= 1 and max_waypoints >= 2 are required")
        if self.dtype not in ("float32", "float64"):
            raise ConfigError(f"FabricsConfig.dtype must be float32 or float64, got {self.dtype!r}")
        check_backend_fields("FabricsConfig", self.backend, self.device)

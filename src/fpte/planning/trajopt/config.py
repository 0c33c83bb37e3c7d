"""`TrajOptConfig`: the knobs of the trajectory optimizer (`fpte.planning.trajopt`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpte._validate import check_config_numbers
from fpte.errors import ConfigError
from fpte.planning.backend import check_backend_fields


@dataclass(frozen=True)
class TrajOptConfig:
    """Knobs of the trajectory optimizer. Units: metres, radians, seconds."""

    n_waypoints: int = 24  # T, q_start included
    seeds: int = 4  # trajectories per goal (S)
    seed_noise: float = 0.5  # rad, std of the mid-path bump of seeds after the first
    iterations: int = 60
    lr: float = 0.02  # Adam step (rad)
    # cost weights
    goal_position_weight: float = 3000.0  # per m^2
    goal_rotation_weight: float = 30.0  # per unit of 3 - tr(R_goal^T R) (~ rad^2)
    hand_weight: float = 10.0  # per rad^2, terminal hand joints vs theta_p
    velocity_weight: float = 1.0  # per rad^2 of joint step between waypoints
    acceleration_weight: float = 10.0  # per rad^2 of second difference
    collision_weight: float = 3000.0  # per m^2 of activation-distance violation
    limit_weight: float = 100.0  # per rad^2 beyond the shrunk limits
    # collision model
    activation_distance: float = 0.015  # m, world
    self_activation_distance: float = 0.005  # m, arm vs the rest of the robot
    final_activation_fraction: float = 0.1  # ... times this at the goal (targets sit close)
    taper: float = 0.3  # fraction of the path (at its end) over which the activation shrinks
    limit_margin: float = 0.01  # rad
    # IK seeds (fpte.planning.goal_ik)
    ik_seeds: int = 12
    ik_restarts: int = 1
    ik_tolerance: float = 0.002  # m
    ik_rotation_tolerance_deg: float = 1.0
    # loop and output
    check_every: int = 5  # iterations between records / stopping checks
    stall_tolerance: float = 0.002  # a path stops when its cost fell less than this fraction
    min_iterations: int = 20  # ... between checks, but not before this many iterations
    suspect_clearance: float = 0.001  # m: paths closer than this get the dense check
    dt: float = 0.05  # s between output waypoints after retiming
    speed_scale: float = 0.5  # retime: peak joint speed as a fraction of the velocity limits
    hold_before_collision: bool = True
    seed: int = 0
    dtype: str = "float32"  # "float32" | "float64" (the torch backend's; "cpu" is float64)
    # where the loop runs, by the rule of `fpte.planning.backend`: "auto" runs the compiled
    # loop (`trajopt.cpu`, gradients in closed form) on the device "cpu" and the autograd loop
    # (`trajopt.torch`) on "cuda"; "torch" forces the autograd loop, "cpu" the compiled one
    device: str = "cpu"  # "cpu" | "cuda" | "auto" (cuda where torch sees a GPU)
    backend: str = "auto"

    def __post_init__(self) -> None:
        ints = {
            "n_waypoints": 3,
            "seeds": 1,
            "iterations": 0,
            "min_iterations": 0,
            "check_every": 1,
            "ik_seeds": 1,
            "ik_restarts": 0,
        }
        for name, least in ints.items():
            v = getattr(self, name)
            if not isinstance(v, int) or v < least:
                raise ConfigError(f"TrajOptConfig.{name} must be an integer >= {least}, got {v!r}")
        positive = "lr dt speed_scale ik_tolerance ik_rotation_tolerance_deg".split()
        nonneg = (
            "stall_tolerance suspect_clearance seed_noise goal_position_weight goal_rotation_weight "
            "hand_weight velocity_weight "
            "acceleration_weight collision_weight limit_weight activation_distance "
            "self_activation_distance limit_margin final_activation_fraction taper"
        ).split()
        check_config_numbers(self, positive, nonneg)
        if self.speed_scale > 1.0:
            raise ConfigError(f"TrajOptConfig.speed_scale must be <= 1, got {self.speed_scale}")
        if self.dtype not in ("float32", "float64"):
            raise ConfigError(f"TrajOptConfig.dtype must be float32 or float64, got {self.dtype!r}")
        check_backend_fields("TrajOptConfig", self.backend, self.device)


def activation_profile(c: TrajOptConfig, T1: int) -> np.ndarray:
    """[2 (T-1)] activation scale of the waypoints 1..T-1 then of the midpoints before them:
    1 along the path, shrinking linearly to ``final_activation_fraction`` over the last
    ``taper`` of it (the targets sit close to the object)."""
    s_way = np.arange(1, T1 + 1, dtype=np.float64) / T1
    s_mid = s_way - 0.5 / T1
    s = np.concatenate([s_way, s_mid])
    f = c.final_activation_fraction
    if c.taper <= 0:
        return np.ones_like(s)
    return f + (1.0 - f) * np.minimum((1.0 - s) / c.taper, 1.0)

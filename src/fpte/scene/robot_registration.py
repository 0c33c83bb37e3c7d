"""The camera's extrinsics refined against the robot it sees (after the table, `table_registration`).

The table fixes the calibration error's tilt and height but not its turn about the vertical or
its horizontal shift: after it, a target 0.8 m away is still 6 mm (median) to 12 mm (p90) off
(`docs/camera.md`). The robot knows its own shape and joint angles, and its base, first link
and hand are in the camera's view, so their pixels fix the rest, as a depth camera's
robot-to-camera registration does:

1. *Model.* The robot's surface as the believed camera would see it: one ray per pixel from the
   believed pose into the robot's geometry at its current joints (`DepthCamera.predicted_robot`).
2. *Pixels.* The observed pixels outside the object's mask within ``near_m`` of that surface.
3. *ICP.* ``iterations`` rounds of nearest model points (scipy's k-d tree) and the best rigid
   motion of the pairs within the ``trim_quantile`` distance (at least ``min_trim_m``; scipy's
   `Rotation.align_vectors`, the Kabsch solution), composed into one correction of the world.
4. *Checks.* At least ``min_points`` pairs, a final RMS of at most ``max_rms_m``, a correction of
   at most ``max_shift_m`` (at the robot's pixels) and ``max_turn_deg``; otherwise the pose stays
   (`RobotFit.applied` False, with the reason).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from fpte.errors import ConfigError

__all__ = ["RobotFit", "RobotRegistration", "register_to_robot"]


@dataclass(frozen=True)
class RobotRegistration:
    """How the robot's pixels are matched to its model (see the module doc)."""

    near_m: float = 0.04
    iterations: int = 30
    trim_quantile: float = 0.8
    min_trim_m: float = 0.004
    min_points: int = 300
    max_rms_m: float = 0.006
    max_shift_m: float = 0.04
    max_turn_deg: float = 3.0

    def __post_init__(self) -> None:
        if not (0.0 < self.near_m <= 0.2 and 0.0 < self.trim_quantile <= 1.0 and self.min_trim_m > 0):
            raise ConfigError(
                "RobotRegistration: near_m in (0, 0.2] m, trim_quantile in (0, 1], min_trim_m > 0"
            )
        if self.iterations < 1 or self.min_points < 3:
            raise ConfigError("RobotRegistration: iterations >= 1 and min_points >= 3")
        if min(self.max_rms_m, self.max_shift_m, self.max_turn_deg) <= 0:
            raise ConfigError("RobotRegistration: max_rms_m, max_shift_m and max_turn_deg must be > 0")


@dataclass(frozen=True)
class RobotFit:
    """The correction the robot's pixels gave, and whether it was applied."""

    applied: bool
    n_points: int  # robot pixels paired in the last round
    rms_m: float  # their distance to the model, after the correction
    shift_m: float  # how far the correction moves the robot's pixels, on average
    turn_deg: float  # its rotation angle
    reason: str = ""  # why it was not applied ("" when it was)


def register_to_robot(
    T_world_camera: np.ndarray,
    observed_points_camera: np.ndarray,
    model_points_world: np.ndarray,
    cfg: RobotRegistration | None = None,
) -> tuple[np.ndarray, RobotFit]:
    """(``T_world_camera`` corrected so that ``observed_points_camera [M, 3]`` (candidate pixels,
    camera frame) meet ``model_points_world [N, 3]`` (the robot's predicted surface), the fit).
    Where a check fails, the pose comes back unchanged."""
    cfg = cfg or RobotRegistration()
    T0 = np.asarray(T_world_camera, dtype=np.float64)
    model = np.asarray(model_points_world, dtype=np.float64)
    obs = np.asarray(observed_points_camera, dtype=np.float64) @ T0[:3, :3].T + T0[:3, 3]
    if len(model) < cfg.min_points:
        return T0.copy(), RobotFit(False, 0, float("nan"), 0.0, 0.0, f"{len(model)} robot model points")
    tree = cKDTree(model)
    dist, _ = tree.query(obs, distance_upper_bound=cfg.near_m)
    src = obs[np.isfinite(dist)]
    if len(src) < cfg.min_points:
        return T0.copy(), RobotFit(
            False, len(src), float("nan"), 0.0, 0.0,
            f"{len(src)} pixels near the robot (need {cfg.min_points})",
        )  # fmt: skip
    R_acc, t_acc = np.eye(3), np.zeros(3)
    cur = src
    n_pairs = 0
    for _ in range(cfg.iterations):
        d, j = tree.query(cur)
        keep = d <= max(cfg.min_trim_m, float(np.quantile(d, cfg.trim_quantile)))
        a, b = cur[keep], model[j[keep]]
        ca, cb = a.mean(axis=0), b.mean(axis=0)
        rot, _ = Rotation.align_vectors(b - cb, a - ca)  # the rotation taking a - ca onto b - cb
        R = rot.as_matrix()
        t = cb - R @ ca
        cur = cur @ R.T + t
        R_acc, t_acc = R @ R_acc, R @ t_acc + t
        n_pairs = int(keep.sum())
    d, _ = tree.query(cur)
    keep = d <= max(cfg.min_trim_m, float(np.quantile(d, cfg.trim_quantile)))
    rms = float(np.sqrt(np.mean(d[keep] ** 2)))
    shift = float(np.linalg.norm(cur - src, axis=1).mean())
    turn = float(np.degrees(Rotation.from_matrix(R_acc).magnitude()))
    reason = ""
    if n_pairs < cfg.min_points:
        reason = f"{n_pairs} robot pixels paired (need {cfg.min_points})"
    elif rms > cfg.max_rms_m:
        reason = (
            f"the robot's pixels stay {1000 * rms:.1f} mm from its model "
            f"(more than {1000 * cfg.max_rms_m:.1f})"
        )
    elif shift > cfg.max_shift_m or turn > cfg.max_turn_deg:
        reason = f"a correction of {1000 * shift:.0f} mm / {turn:.1f} deg is no calibration error"
    fit = RobotFit(not reason, n_pairs, rms, shift, turn, reason)
    if reason:
        return T0.copy(), fit
    T_fix = np.eye(4)
    T_fix[:3, :3], T_fix[:3, 3] = R_acc, t_acc
    return T_fix @ T0, fit

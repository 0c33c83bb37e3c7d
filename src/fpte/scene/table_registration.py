"""The camera's extrinsics refined against the table it sees (the robot's side of the camera).

A hand-eye calibration error of 1 degree moves the cloud of an object 0.8 m away by about
14 mm (`docs/camera.md`), more than a fingertip pinch can miss by. Two of the error's three
rotation components and its vertical translation tilt and lift the table in the cloud, and the
robot knows its table: horizontal, at a known height (the simulator's, or the one the user
gives). So the table's pixels fix them, as a real pipeline's plane fit does:

1. *Pixels.* The image's pixels outside the object's mask with a depth, put in the world with
   the believed extrinsics, within ``band_m`` of the table height and ``radius_m`` (horizontally)
   of the object's cloud: the table patch around the object, where the correction matters. Other
   objects, shelf boards and leaked pixels in the band are outliers of step 2.
2. *Plane.* The consensus of ``hypotheses`` seeded three-point planes (RANSAC: the pixels
   within ``inlier_m`` of the best-supported one), then a least-squares plane
   ``z = a x + b y + c``, refitted ``iterations`` times on the points within ``trim_sigma``
   robust standard deviations (1.4826 x the median absolute residual) of the previous fit. At
   least ``min_points`` must remain and the plane must tilt at most ``max_tilt_deg``;
   otherwise nothing is corrected (`TableFit.applied` False).
3. *Correction.* The smallest rotation that turns the plane's normal to vertical, about the
   believed camera centre (the calibration error is a rotation about the camera), then the
   vertical shift that puts the plane at the table height under the object's cloud.

What it cannot see: the rotation about the vertical and the horizontal translation leave a
horizontal table unchanged, so they stay (about 0.6 degrees and 4 mm RMS of the error model's
1 degree and 5 mm). The fit is a few lines of numpy (64 three-point hypotheses and a trimmed
least squares on at most 20,000 pixels); scikit-learn's or scikit-image's RANSAC would add a
dependency for one plane near a known height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from fpte.errors import ConfigError

__all__ = [
    "TableFit",
    "TableRegistration",
    "fit_table_plane",
    "level_to_table",
    "register_to_table",
    "tilt_correction",
]


@dataclass(frozen=True)
class TableRegistration:
    """How the table patch is found and fitted (see the module doc)."""

    band_m: float = 0.04  # table pixels: believed world z within this of the table height
    radius_m: float = 0.35  # ... and horizontally within this of the object's cloud centre
    min_points: int = 200
    trim_sigma: float = 2.5
    iterations: int = 4
    max_tilt_deg: float = 4.0  # a fitted tilt beyond this is no calibration error: not applied
    # a correction this small is below what the fit resolves: not applied (an exact camera's
    # pose stays bit for bit what it was)
    min_tilt_deg: float = 0.002
    min_shift_m: float = 0.0001
    max_points: int = 20000  # a larger patch is subsampled evenly (the fit needs no more)
    hypotheses: int = 64  # RANSAC draws of the plane's first consensus
    inlier_m: float = 0.003  # ... and the distance that counts a pixel as on it

    def __post_init__(self) -> None:
        if not (0.0 < self.band_m <= 0.2 and 0.0 < self.radius_m <= 2.0):
            raise ConfigError(
                "TableRegistration: band_m in (0, 0.2] and radius_m in (0, 2] m, got "
                f"{self.band_m}, {self.radius_m}"
            )
        if (
            self.min_points < 3
            or self.iterations < 1
            or self.trim_sigma <= 0
            or self.max_points < self.min_points
        ):
            raise ConfigError(
                "TableRegistration: min_points >= 3, iterations >= 1, trim_sigma > 0, "
                "max_points >= min_points"
            )
        if self.hypotheses < 1 or not 0.0 < self.inlier_m <= 0.05:
            raise ConfigError("TableRegistration: hypotheses >= 1 and inlier_m in (0, 0.05] m")
        if self.min_tilt_deg < 0 or self.min_shift_m < 0:
            raise ConfigError("TableRegistration: min_tilt_deg and min_shift_m must be >= 0")
        if not 0.0 < self.max_tilt_deg <= 15.0:
            raise ConfigError(f"TableRegistration.max_tilt_deg must lie in (0, 15], got {self.max_tilt_deg}")


@dataclass(frozen=True)
class TableFit:
    """A table plane fitted in the believed world frame, and whether it corrected anything."""

    applied: bool
    normal_world: np.ndarray  # [3] unit, z > 0 (the believed frame's table normal)
    height_m: float  # the plane's z under the object's cloud centre (believed frame)
    tilt_deg: float  # the normal's angle from vertical
    n_points: int  # the pixels the last fit kept
    residual_rms_m: float  # of those pixels about the plane
    reason: str = ""  # why it was not applied ("" when it was)


def fit_table_plane(points_world: np.ndarray, centre_xy: np.ndarray, cfg: TableRegistration) -> TableFit:
    """The trimmed least-squares plane of ``points_world [N, 3]`` (step 2 of the module doc),
    its height read at ``centre_xy [2]``. ``applied`` says whether it passed the checks."""
    p = np.asarray(points_world, dtype=np.float64)
    if len(p) > cfg.max_points:
        p = p[np.linspace(0, len(p) - 1, cfg.max_points).astype(np.int64)]
    keep = _consensus(p, cfg) if len(p) >= cfg.min_points else np.ones(len(p), bool)
    coef = np.array([0.0, 0.0, float(np.median(p[:, 2])) if len(p) else 0.0])
    resid = np.zeros(len(p))
    for _ in range(cfg.iterations):
        if keep.sum() < cfg.min_points:
            break
        q = p[keep]
        A = np.column_stack([q[:, 0] - centre_xy[0], q[:, 1] - centre_xy[1], np.ones(len(q))])
        coef = np.linalg.lstsq(A, q[:, 2], rcond=None)[0]
        resid = p[:, 2] - (coef[0] * (p[:, 0] - centre_xy[0]) + coef[1] * (p[:, 1] - centre_xy[1]) + coef[2])
        sigma = max(1.4826 * float(np.median(np.abs(resid[keep]))), 1e-4)
        keep = np.abs(resid) <= cfg.trim_sigma * sigma
    n = np.array([-coef[0], -coef[1], 1.0])
    n /= np.linalg.norm(n)
    tilt = float(np.degrees(np.arccos(np.clip(n[2], -1.0, 1.0))))
    n_kept = int(keep.sum())
    rms = float(np.sqrt(np.mean(resid[keep] ** 2))) if n_kept else float("nan")
    reason = ""
    if n_kept < cfg.min_points:
        reason = f"{n_kept} table pixels near the object (need {cfg.min_points})"
    elif tilt > cfg.max_tilt_deg:
        reason = f"the table patch tilts {tilt:.1f} deg (more than {cfg.max_tilt_deg} deg)"
    return TableFit(not reason, n, float(coef[2]), tilt, n_kept, rms, reason)


def _consensus(p: np.ndarray, cfg: TableRegistration) -> np.ndarray:
    """[N] bool: the points within ``inlier_m`` of the plane through three of them that most
    points lie near, among ``hypotheses`` seeded draws tilted at most ``max_tilt_deg`` (RANSAC:
    a neighbour's footprint or a leak in the band would pull a least-squares start off)."""
    rng = np.random.default_rng(0)  # the same pixels give the same fit
    idx = rng.integers(0, len(p), size=(cfg.hypotheses, 3))
    a, b, c = p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]]
    n = np.cross(b - a, c - a)  # [H, 3]
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-12
    n = np.where(ok[:, None], n / np.where(ok, norm, 1.0)[:, None], 0.0)
    n *= np.sign(n[:, 2:3] + (n[:, 2:3] == 0))
    ok &= n[:, 2] >= math.cos(math.radians(cfg.max_tilt_deg))
    if not ok.any():
        return np.ones(len(p), bool)
    n, a = n[ok], a[ok]
    inl = np.abs(p @ n.T - np.einsum("hi,hi->h", a, n)) <= cfg.inlier_m  # [N, H]
    return inl[:, int(np.argmax(inl.sum(axis=0)))]


def tilt_correction(normal_world: np.ndarray, pivot_world: np.ndarray, dz: float = 0.0) -> np.ndarray:
    """[4, 4] the world transform that turns ``normal_world`` to +z by the smallest rotation
    about ``pivot_world``, then shifts by ``dz`` vertically."""
    n = np.asarray(normal_world, dtype=np.float64) / np.linalg.norm(normal_world)
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(n, z)
    s, c = float(np.linalg.norm(v)), float(n @ z)
    R = np.eye(3)
    if s > 1e-12:
        k = v / s
        K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
        R = np.eye(3) + s * K + (1.0 - c) * (K @ K)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = pivot_world - R @ pivot_world + np.array([0.0, 0.0, dz])
    return T


def level_to_table(
    table_points_world: np.ndarray,
    object_points_world: np.ndarray,
    table_z: float,
    pivot_world: np.ndarray,
    cfg: TableRegistration | None = None,
) -> tuple[np.ndarray, TableFit]:
    """(the world correction [4, 4] that levels a cloud's table and puts it at ``table_z``, the
    fit), for clouds already in the world: ``table_points_world [N, 3]`` the candidate pixels
    (everything but the object), ``object_points_world [M, 3]`` the object's cloud,
    ``pivot_world [3]`` the camera's position (the calibration error turns the cloud about it).
    The identity where the fit fails its checks (`TableFit.reason`)."""
    cfg = cfg or TableRegistration()
    if not np.isfinite(table_z):
        raise ConfigError(f"level_to_table: table_z must be finite, got {table_z}")
    pivot = np.asarray(pivot_world, dtype=np.float64).reshape(3)
    obj = np.asarray(object_points_world, dtype=np.float64).reshape(-1, 3)
    tab = np.asarray(table_points_world, dtype=np.float64).reshape(-1, 3)
    centre = obj[:, :2].mean(axis=0) if len(obj) else pivot[:2]
    near = (np.abs(tab[:, 2] - table_z) <= cfg.band_m) & (
        np.linalg.norm(tab[:, :2] - centre, axis=1) <= cfg.radius_m
    )
    fit = fit_table_plane(tab[near], centre, cfg)
    if not fit.applied:
        return np.eye(4), fit
    if fit.tilt_deg < cfg.min_tilt_deg and abs(table_z - fit.height_m) < cfg.min_shift_m:
        return np.eye(4), replace(fit, applied=False, reason="below the fit's resolution")
    # the plane's point under the object's centre, turned about the pivot: its new height
    below = np.array([centre[0], centre[1], fit.height_m])
    T_fix = tilt_correction(fit.normal_world, pivot)
    moved = T_fix[:3, :3] @ below + T_fix[:3, 3]
    T_fix[2, 3] += table_z - moved[2]
    return T_fix, fit


def register_to_table(
    T_world_camera: np.ndarray,
    table_points_camera: np.ndarray,
    object_points_camera: np.ndarray,
    table_z: float,
    cfg: TableRegistration | None = None,
) -> tuple[np.ndarray, TableFit]:
    """(``T_world_camera`` corrected against the table, the fit): ``table_points_camera [N, 3]``
    are the candidate pixels (outside the object's mask, with a depth), ``object_points_camera
    [M, 3]`` the object's cloud, both in the camera frame; ``table_z`` the table top's true
    height. Where the fit fails its checks the pose comes back unchanged."""
    R, t = T_world_camera[:3, :3], T_world_camera[:3, 3]
    obj_w = np.asarray(object_points_camera, dtype=np.float64) @ R.T + t
    tab_w = np.asarray(table_points_camera, dtype=np.float64) @ R.T + t
    T_fix, fit = level_to_table(tab_w, obj_w, table_z, t, cfg)
    if not fit.applied:
        return T_world_camera.copy(), fit
    return T_fix @ T_world_camera, fit

"""Domain randomization of a scene, seeded and stored per scene, and the camera noise model.

:class:`RandomizationConfig` holds the ranges; :func:`draw_randomization` draws one
:class:`SceneRandomization` from a seeded generator (the values go into the dataset's scene
rows, schema v2); :func:`randomize_object` and :func:`randomize_table` apply it. The camera
noise model (:class:`CameraNoise`, :func:`apply_camera_noise`) is the one every pipeline uses
for a simulated depth camera: data generation draws its parameters per scene, an evaluation
passes a fixed one. The ranges and their sources are in ``docs/physics.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from fpte.errors import ConfigError
from fpte.scene.objects.object_spec import ObjectSpec
from fpte.scene.pointcloud import add_depth_noise
from fpte.scene.scene_config import TableConfig


def _check_range(name: str, r: tuple[float, float], lo: float, hi: float = math.inf) -> None:
    a, b = r
    if not (math.isfinite(a) and math.isfinite(b) and lo <= a <= b <= hi):
        raise ConfigError(f"{name} must satisfy {lo} <= low <= high <= {hi}, got {r}")


@dataclass(frozen=True)
class CameraNoise:
    """Depth noise along each ray (metres, std) and the fraction of object points lost.

    Dropout stands for the pixels a real depth camera loses on object edges, dark and shiny
    surfaces; at least ``min_points`` points are always kept.
    """

    depth_noise_std: float = 0.002
    dropout: float = 0.05
    min_points: int = 16

    def __post_init__(self) -> None:
        if not (math.isfinite(self.depth_noise_std) and self.depth_noise_std >= 0):
            raise ConfigError(f"CameraNoise.depth_noise_std must be >= 0 m, got {self.depth_noise_std}")
        if not (0.0 <= self.dropout < 1.0):
            raise ConfigError(f"CameraNoise.dropout must lie in [0, 1), got {self.dropout}")
        if self.min_points < 1:
            raise ConfigError(f"CameraNoise.min_points must be >= 1, got {self.min_points}")


NO_NOISE = CameraNoise(depth_noise_std=0.0, dropout=0.0)


def apply_camera_noise(
    points_camera: npt.ArrayLike, noise: CameraNoise, rng: np.random.Generator
) -> np.ndarray:
    """``[M, 3]`` camera-frame points -> ``[M', 3]``: each point's range perturbed by
    ``N(0, depth_noise_std)`` along its ray, then each point dropped with probability
    ``dropout`` (keeping at least ``min_points`` of them, or all if fewer)."""
    pts = add_depth_noise(points_camera, float(noise.depth_noise_std), rng)
    if noise.dropout > 0 and len(pts):
        keep = rng.random(len(pts)) >= noise.dropout
        if keep.sum() < min(noise.min_points, len(pts)):
            keep[rng.choice(len(pts), size=min(noise.min_points, len(pts)), replace=False)] = True
        pts = pts[keep]
    return pts


@dataclass(frozen=True)
class RandomizationConfig:
    """Ranges of the per-scene draws (uniform unless noted)."""

    # object mass, log-uniform: household objects the hand can hold, 30 g to 0.5 kg
    mass_range: tuple[float, float] = (0.03, 0.5)
    # the object surface's sliding coefficient, 0.3-0.9 (polypropylene, nylon, aluminium, dry
    # wood 0.3-0.5 up to ABS, acrylic, glass on metal 0.6-0.75; docs/physics.md); it places the
    # hand-object pair coefficients within the pads' and links' ranges (fpte.sim.materials)
    object_friction_range: tuple[float, float] = (0.3, 0.9)
    # object-table sliding friction: wood, laminate, cloth, 0.3-0.8
    table_friction_range: tuple[float, float] = (0.3, 0.8)
    # depth camera: 0-3 mm range noise at about 0.8 m (structured-light / stereo class)
    depth_noise_range: tuple[float, float] = (0.0, 0.003)
    dropout_range: tuple[float, float] = (0.0, 0.15)
    enabled: bool = True

    def __post_init__(self) -> None:
        _check_range("RandomizationConfig.mass_range", self.mass_range, 1e-3)
        _check_range("RandomizationConfig.object_friction_range", self.object_friction_range, 0.05, 3.0)
        _check_range("RandomizationConfig.table_friction_range", self.table_friction_range, 0.05, 3.0)
        _check_range("RandomizationConfig.depth_noise_range", self.depth_noise_range, 0.0, 0.05)
        _check_range("RandomizationConfig.dropout_range", self.dropout_range, 0.0, 0.9)


@dataclass(frozen=True)
class SceneRandomization:
    """One scene's draw; ``object_mass`` is None when the object keeps its own mass."""

    object_mass: float | None
    object_friction: float | None
    table_friction: float
    camera: CameraNoise = field(default_factory=CameraNoise)


def draw_randomization(cfg: RandomizationConfig, rng: np.random.Generator) -> SceneRandomization:
    """One seeded draw from ``cfg`` (all draws are taken, also when disabled, so the rest of the
    scene's random stream does not depend on ``enabled``)."""
    u = rng.random(5)
    lo, hi = np.log(cfg.mass_range[0]), np.log(cfg.mass_range[1])
    mass = float(np.exp(lo + u[0] * (hi - lo)))

    def lin(r: tuple[float, float], x: float) -> float:
        return float(r[0] + x * (r[1] - r[0]))

    if not cfg.enabled:
        return SceneRandomization(None, None, TableConfig().friction, NO_NOISE)
    return SceneRandomization(
        object_mass=mass,
        object_friction=lin(cfg.object_friction_range, u[1]),
        table_friction=lin(cfg.table_friction_range, u[2]),
        camera=CameraNoise(lin(cfg.depth_noise_range, u[3]), lin(cfg.dropout_range, u[4])),
    )


def randomize_object(spec: ObjectSpec, r: SceneRandomization) -> ObjectSpec:
    """``spec`` with the drawn mass and sliding friction (torsional/rolling kept)."""
    out = spec
    if r.object_mass is not None:
        out = replace(out, explicit_mass=float(r.object_mass))
    if r.object_friction is not None:
        out = replace(out, friction=(float(r.object_friction), *spec.friction[1:]))
    return out


def randomize_table(table: TableConfig, r: SceneRandomization) -> TableConfig:
    return replace(table, friction=float(r.table_friction))

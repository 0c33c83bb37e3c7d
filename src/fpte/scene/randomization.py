"""Domain randomization of a scene, seeded and stored per scene, and the camera's parameters.

:class:`RandomizationConfig` holds the ranges; :func:`draw_randomization` draws one
:class:`SceneRandomization` from a seeded generator (the values go into the dataset's scene
rows); :func:`randomize_object` and :func:`randomize_table` apply it. :class:`CameraNoise` is
one scene's depth camera (noise, holes, flying pixels, mask leak, hand-eye calibration error),
the parameters of the one camera model (:mod:`fpte.scene.sensor_model`, applied by
:meth:`fpte.scene.camera.DepthCamera.observe`) that data generation and evaluation share:
data generation draws it with the rest of the scene (:func:`draw_randomization`), an evaluation
draws it from its episode's seed with :func:`draw_camera`. Friction and mass sources are in
``docs/physics.md``, the camera's in ``docs/camera.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np
import numpy.typing as npt

from fpte.errors import ConfigError
from fpte.scene.objects.object_spec import ObjectSpec
from fpte.scene.scene_config import TableConfig


def _check_range(name: str, r: tuple[float, float], lo: float, hi: float = math.inf) -> None:
    a, b = r
    if not (math.isfinite(a) and math.isfinite(b) and lo <= a <= b <= hi):
        raise ConfigError(f"{name} must satisfy {lo} <= low <= high <= {hi}, got {r}")


@dataclass(frozen=True)
class CameraNoise:
    """One scene's depth camera: the parameters of :mod:`fpte.scene.sensor_model` (a draw of
    :class:`RandomizationConfig`; the defaults are the nominal sensor an evaluation uses when it
    draws nothing).

    Depth noise is axial and grows with depth squared: ``depth_noise_std`` (white, per pixel) and
    ``correlated_noise_std`` (a smooth field of correlation length ``correlated_scale_px``) are
    the standard deviations at 1 m. Holes: each pixel with probability ``dropout +
    grazing_dropout * (1 - cos(incidence))^2``, blobs covering ``hole_fraction`` of the image,
    and ``edge_dropout`` of the pixels on a depth jump over ``edge_jump_m``; ``flying_pixel_prob``
    of those get a depth between the two sides instead. The object's mask grows into its border
    band of ``mask_leak_px`` pixels, in patches covering ``mask_leak`` of it. The extrinsics the
    robot believes are the true ones moved by ``calibration_translation`` (metres, camera frame)
    and ``calibration_rotation`` (rotation vector, radians). At least ``min_points`` object
    points are kept. The cloud then goes through the robot's cleanup, a statistical outlier removal
    at ``outlier_std_ratio`` (0: none). Magnitudes and their sources: ``docs/camera.md``.
    """

    depth_noise_std: float = 0.0015
    dropout: float = 0.01
    min_points: int = 16
    correlated_noise_std: float = 0.001
    correlated_scale_px: float = 24.0
    grazing_dropout: float = 0.5
    hole_fraction: float = 0.01
    flying_pixel_prob: float = 0.4
    edge_dropout: float = 0.25
    edge_jump_m: float = 0.01
    mask_leak_px: int = 2
    mask_leak: float = 0.2
    calibration_translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    calibration_rotation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # the robot's cleanup of the segmented cloud: statistical outlier removal at this many
    # standard deviations (8 neighbours; 0 = none), fpte.scene.pointcloud.inlier_mask
    outlier_std_ratio: float = 2.0

    def __post_init__(self) -> None:
        for name in ("depth_noise_std", "correlated_noise_std"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 0.05):
                raise ConfigError(f"CameraNoise.{name} must lie in [0, 0.05] m (at 1 m), got {v}")
        for name in (
            "dropout",
            "grazing_dropout",
            "hole_fraction",
            "flying_pixel_prob",
            "edge_dropout",
            "mask_leak",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v < 1.0):
                raise ConfigError(f"CameraNoise.{name} must lie in [0, 1), got {v}")
        if not (math.isfinite(self.correlated_scale_px) and self.correlated_scale_px >= 1.0):
            raise ConfigError(f"CameraNoise.correlated_scale_px must be >= 1, got {self.correlated_scale_px}")
        if not (math.isfinite(self.edge_jump_m) and self.edge_jump_m > 0.0):
            raise ConfigError(f"CameraNoise.edge_jump_m must be > 0 m, got {self.edge_jump_m}")
        if not (isinstance(self.mask_leak_px, int) and 0 <= self.mask_leak_px <= 10):
            raise ConfigError(
                f"CameraNoise.mask_leak_px must be an int in [0, 10], got {self.mask_leak_px!r}"
            )
        if self.min_points < 1:
            raise ConfigError(f"CameraNoise.min_points must be >= 1, got {self.min_points}")
        if not (self.outlier_std_ratio == 0.0 or 0.5 <= self.outlier_std_ratio <= 10.0):
            raise ConfigError(
                f"CameraNoise.outlier_std_ratio must be 0 (off) or in [0.5, 10], got {self.outlier_std_ratio}"
            )
        t, r = np.asarray(self.calibration_translation), np.asarray(self.calibration_rotation)
        if t.shape != (3,) or r.shape != (3,) or not (np.all(np.isfinite(t)) and np.all(np.isfinite(r))):
            raise ConfigError("CameraNoise.calibration_translation / _rotation must be 3 finite numbers each")
        if np.linalg.norm(t) > 0.1 or np.linalg.norm(r) > math.radians(10.0):
            raise ConfigError(
                "CameraNoise: a calibration error over 10 cm or 10 degrees is not a calibration error; "
                f"got {np.linalg.norm(t):.3f} m, {math.degrees(np.linalg.norm(r)):.1f} deg"
            )

    def to_vector(self) -> np.ndarray:
        """``[C]`` float32, the fields in `CAMERA_NOISE_FIELDS` order (for a scene record)."""
        vals: list[float] = []
        for name in CAMERA_NOISE_FIELDS:
            v = getattr(self, name)
            vals.extend(float(x) for x in v) if isinstance(v, tuple) else vals.append(float(v))
        return np.asarray(vals, dtype=np.float32)

    @classmethod
    def from_vector(cls, vec: npt.ArrayLike) -> CameraNoise:
        """The inverse of :meth:`to_vector` (float32 rounding aside)."""
        v = np.asarray(vec, dtype=np.float64).ravel()
        if v.shape != (CAMERA_NOISE_SIZE,):
            raise ConfigError(f"a camera-noise vector has {CAMERA_NOISE_SIZE} values, got {v.shape}")
        kw: dict[str, object] = {}
        i = 0
        for name in CAMERA_NOISE_FIELDS:
            if name.startswith("calibration_"):
                kw[name] = (float(v[i]), float(v[i + 1]), float(v[i + 2]))
                i += 3
            else:
                kw[name] = int(round(v[i])) if name in ("min_points", "mask_leak_px") else float(v[i])
                i += 1
        return cls(**kw)  # type: ignore[arg-type]


# the order of CameraNoise.to_vector (a stored scene's camera: its record field)
CAMERA_NOISE_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(CameraNoise))
CAMERA_NOISE_SIZE = len(CAMERA_NOISE_FIELDS) + 4  # the two calibration triples take 3 values each

NO_NOISE = CameraNoise(
    depth_noise_std=0.0,
    dropout=0.0,
    correlated_noise_std=0.0,
    grazing_dropout=0.0,
    hole_fraction=0.0,
    flying_pixel_prob=0.0,
    edge_dropout=0.0,
    mask_leak_px=0,
    mask_leak=0.0,
    outlier_std_ratio=0.0,
)
"""A perfect camera: exact depth, exact segmentation, exact extrinsics."""


def apply_camera_noise(
    points_camera: npt.ArrayLike, noise: CameraNoise, rng: np.random.Generator
) -> np.ndarray:
    """The point-level part of the model, for clouds without a depth image (e.g. a cloud from
    elsewhere): ``[M, 3]`` camera-frame points -> ``[M', 3]``, each point's range perturbed by
    ``N(0, depth_noise_std * r^2)`` along its ray (r in metres), then each point dropped with
    probability ``dropout`` (keeping at least ``min_points`` of them, or all if fewer)."""
    pts = np.asarray(points_camera, dtype=np.float64)
    if noise.depth_noise_std > 0 and len(pts):
        r = np.linalg.norm(pts, axis=1)
        e = rng.normal(0.0, 1.0, size=len(pts)) * noise.depth_noise_std * r**2
        new_r = np.maximum(r + e, 0.0)
        pts = pts * np.where(r > 0, new_r / np.where(r > 0, r, 1.0), 1.0)[:, None]
    if noise.dropout > 0 and len(pts):
        keep = rng.random(len(pts)) >= noise.dropout
        if keep.sum() < min(noise.min_points, len(pts)):
            keep[rng.choice(len(pts), size=min(noise.min_points, len(pts)), replace=False)] = True
        pts = pts[keep]
    return pts


@dataclass(frozen=True)
class RandomizationConfig:
    """Ranges of the per-scene draws (uniform unless noted). Camera ranges: ``docs/camera.md``."""

    # object mass = the object's own (its density times its volume) times a log-uniform
    # density scale, clipped to mass_range (what the hand can lift, and not so light that a
    # touch flicks it away: MuJoCo contacts with gram-light bodies under a 0.6 kg hand are stiff)
    mass_range: tuple[float, float] = (0.03, 0.5)
    density_scale_range: tuple[float, float] = (0.7, 1.4)
    # the object surface's sliding coefficient, 0.3-0.9 (polypropylene, nylon, aluminium, dry
    # wood 0.3-0.5 up to ABS, acrylic, glass on metal 0.6-0.75; docs/physics.md); it places the
    # hand-object pair coefficients within the pads' and links' ranges (fpte.sim.materials)
    object_friction_range: tuple[float, float] = (0.3, 0.9)
    # object-table sliding friction: wood, laminate, cloth, 0.3-0.8
    table_friction_range: tuple[float, float] = (0.3, 0.8)
    # depth camera (structured-light / active-stereo class): axial std at 1 m, white and
    # correlated; holes; flying pixels; mask leak; hand-eye calibration error (RMS)
    depth_noise_range: tuple[float, float] = (0.0005, 0.003)
    correlated_noise_range: tuple[float, float] = (0.0, 0.002)
    dropout_range: tuple[float, float] = (0.0, 0.04)
    grazing_dropout_range: tuple[float, float] = (0.2, 0.9)
    hole_fraction_range: tuple[float, float] = (0.0, 0.03)
    flying_pixel_range: tuple[float, float] = (0.1, 0.7)
    edge_dropout_range: tuple[float, float] = (0.1, 0.5)
    mask_leak_px_range: tuple[int, int] = (1, 2)
    mask_leak_range: tuple[float, float] = (0.05, 0.35)
    calibration_translation_rms: float = 0.005  # metres
    calibration_rotation_rms_deg: float = 1.0
    enabled: bool = True

    def __post_init__(self) -> None:
        _check_range("RandomizationConfig.mass_range", self.mass_range, 1e-3)
        _check_range("RandomizationConfig.density_scale_range", self.density_scale_range, 0.05, 20.0)
        _check_range("RandomizationConfig.object_friction_range", self.object_friction_range, 0.05, 3.0)
        _check_range("RandomizationConfig.table_friction_range", self.table_friction_range, 0.05, 3.0)
        _check_range("RandomizationConfig.depth_noise_range", self.depth_noise_range, 0.0, 0.05)
        _check_range("RandomizationConfig.correlated_noise_range", self.correlated_noise_range, 0.0, 0.05)
        for name in (
            "dropout",
            "grazing_dropout",
            "hole_fraction",
            "flying_pixel",
            "edge_dropout",
            "mask_leak",
        ):
            _check_range(f"RandomizationConfig.{name}_range", getattr(self, f"{name}_range"), 0.0, 0.99)
        _check_range("RandomizationConfig.mask_leak_px_range", self.mask_leak_px_range, 0, 10)
        if not (0.0 <= self.calibration_translation_rms <= 0.03):
            raise ConfigError(
                f"RandomizationConfig.calibration_translation_rms must lie in [0, 0.03] m, got "
                f"{self.calibration_translation_rms}"
            )
        if not (0.0 <= self.calibration_rotation_rms_deg <= 3.0):
            raise ConfigError(
                f"RandomizationConfig.calibration_rotation_rms_deg must lie in [0, 3], got "
                f"{self.calibration_rotation_rms_deg}"
            )


@dataclass(frozen=True)
class SceneRandomization:
    """One scene's draw; ``density_scale`` None when the object keeps its own mass."""

    density_scale: float | None
    object_friction: float | None
    table_friction: float
    camera: CameraNoise = field(default_factory=CameraNoise)
    mass_range: tuple[float, float] = (0.03, 0.5)


_N_CAMERA_UNIFORM = 11  # uniform draws of one camera (and 6 normals)


def draw_camera_noise(cfg: RandomizationConfig, u: np.ndarray, normal: np.ndarray) -> CameraNoise:
    """The camera of one scene from 11 uniforms ``u`` and 6 standard normals ``normal``."""

    def lin(r: tuple[float, float], x: float) -> float:
        return float(r[0] + x * (r[1] - r[0]))

    lo, hi = cfg.mask_leak_px_range
    t = normal[:3] * cfg.calibration_translation_rms / math.sqrt(3.0)
    rot = normal[3:6] * math.radians(cfg.calibration_rotation_rms_deg) / math.sqrt(3.0)
    return CameraNoise(
        depth_noise_std=lin(cfg.depth_noise_range, u[0]),
        dropout=lin(cfg.dropout_range, u[1]),
        correlated_noise_std=lin(cfg.correlated_noise_range, u[2]),
        correlated_scale_px=lin((12.0, 48.0), u[3]),
        grazing_dropout=lin(cfg.grazing_dropout_range, u[4]),
        hole_fraction=lin(cfg.hole_fraction_range, u[5]),
        flying_pixel_prob=lin(cfg.flying_pixel_range, u[6]),
        edge_dropout=lin(cfg.edge_dropout_range, u[7]),
        mask_leak_px=int(lo + min(int(u[8] * (hi - lo + 1)), hi - lo)),
        mask_leak=lin(cfg.mask_leak_range, u[9]),
        calibration_translation=(float(t[0]), float(t[1]), float(t[2])),
        calibration_rotation=(float(rot[0]), float(rot[1]), float(rot[2])),
    )


def draw_camera(rng: np.random.Generator, cfg: RandomizationConfig | None = None) -> CameraNoise:
    """One camera drawn from ``cfg``'s camera ranges (default: `RandomizationConfig()`), for an
    evaluation episode: the same model and ranges as a data-generation scene."""
    cfg = RandomizationConfig() if cfg is None else cfg
    return draw_camera_noise(cfg, rng.random(_N_CAMERA_UNIFORM), rng.standard_normal(6))


def draw_randomization(cfg: RandomizationConfig, rng: np.random.Generator) -> SceneRandomization:
    """One seeded draw from ``cfg``. It takes five uniforms from ``rng`` whatever ``cfg`` says
    (also when disabled) and draws the camera from a child generator (``rng.spawn``), so the
    rest of the scene's random stream depends neither on ``enabled`` nor on the camera model."""
    u = rng.random(5)
    (camera_rng,) = rng.spawn(1)
    lo, hi = np.log(cfg.density_scale_range[0]), np.log(cfg.density_scale_range[1])
    scale = float(np.exp(lo + u[0] * (hi - lo)))

    def lin(r: tuple[float, float], x: float) -> float:
        return float(r[0] + x * (r[1] - r[0]))

    if not cfg.enabled:
        return SceneRandomization(None, None, TableConfig().friction, NO_NOISE, cfg.mass_range)
    return SceneRandomization(
        density_scale=scale,
        object_friction=lin(cfg.object_friction_range, u[1]),
        table_friction=lin(cfg.table_friction_range, u[2]),
        camera=draw_camera(camera_rng, cfg),
        mass_range=cfg.mass_range,
    )


def randomized_mass(spec: ObjectSpec, r: SceneRandomization) -> float:
    """The mass the scene gives ``spec``: its own (density x volume) x the drawn density scale,
    clipped to the draw's mass range."""
    if r.density_scale is None:
        return spec.mass()
    return float(np.clip(spec.mass() * r.density_scale, *r.mass_range))


def randomize_object(spec: ObjectSpec, r: SceneRandomization) -> ObjectSpec:
    """``spec`` with the drawn mass and sliding friction (torsional/rolling kept)."""
    out = spec
    if r.density_scale is not None:
        out = replace(out, explicit_mass=randomized_mass(spec, r))
    if r.object_friction is not None:
        out = replace(out, friction=(float(r.object_friction), *spec.friction[1:]))
    return out


def randomize_table(table: TableConfig, r: SceneRandomization) -> TableConfig:
    return replace(table, friction=float(r.table_friction))

"""What the pipeline knows of the scene: the target's partial cloud, its object frame, its BPS,
the clouds of every other object seen, and the table height; and the one step that turns it
into the planner's world (`planning_world`, `observe_world`).

The same for simulation (`observe_scene`: the fixed depth camera and its segmentation) and a real
robot (`observation_from_cloud`: a segmented target cloud in the robot's world frame, and a
cloud of the rest of the scene, see `fpte.pipeline.scene_cloud`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import numpy.typing as npt

from fpte._validate import as_array
from fpte.bps import BasisPointSet
from fpte.errors import ConfigError, PerceptionError
from fpte.grasp.frames import invert_transform
from fpte.scene.pointcloud import object_frame_from_cloud
from fpte.scene.randomization import CameraNoise, apply_camera_noise

if TYPE_CHECKING:
    from fpte.planning.world_model import WorldModel
    from fpte.scene.camera import DepthCamera
    from fpte.scene.camera import Observation as CameraFrame
    from fpte.scene.scene import Scene

DEFAULT_NOISE = CameraNoise()  # what the evaluation pipelines see
TABLE_BAND = 0.01  # m: scene points this close above the table top are the table, not obstacles
TARGET_BAND = 0.015  # m: scene points this close to the target's cloud are the target's
TABLE_BIN = 0.004  # m: the z histogram's bin when the table height is read off a cloud


def _empty_cloud() -> np.ndarray:
    a = np.zeros((0, 3))
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class Observation:
    points_world: np.ndarray  # [N, 3] target object cloud, world frame
    T_world_object: np.ndarray  # [4, 4] the object frame the grasps are expressed in
    cloud_object: np.ndarray  # [N, 3] the cloud in that frame
    bps: np.ndarray  # [P] float32 BPS of cloud_object
    table_z: float | None = None  # world z of the supporting table top, where known
    # [M, 3] every other object seen (world frame; neither the target nor the table): the
    # planner's obstacles besides the known boxes
    obstacle_points_world: np.ndarray = field(default_factory=_empty_cloud)
    # [3] where the camera that saw the clouds stood (world frame), where known: the planner's
    # world then fills the target's occluded side (`planning_world`)
    camera_pos_world: np.ndarray | None = None


def estimate_table_z(target_world: np.ndarray, scene_world: np.ndarray | None = None) -> float:
    """The table top's height read off the clouds: the most populated horizontal layer
    (``TABLE_BIN`` thick) of the scene cloud at or below the target's lowest point + 2 cm,
    refined to the median z of the points within one bin of it; without scene points there,
    the target's lowest point (the object stands on the table)."""
    z_low = float(target_world[:, 2].min())
    if scene_world is not None and len(scene_world):
        z = scene_world[:, 2]
        z = z[z <= z_low + 0.02]
        if len(z) >= 10:
            edges = np.arange(z.min(), z.max() + 2 * TABLE_BIN, TABLE_BIN)
            counts, edges = np.histogram(z, bins=edges)
            k = int(np.argmax(counts))
            mid = 0.5 * (edges[k] + edges[k + 1])
            return float(np.median(z[np.abs(z - mid) <= TABLE_BIN]))
    return z_low


def _obstacle_points(scene_world: np.ndarray, target_world: np.ndarray, table_z: float | None) -> np.ndarray:
    """The scene points that are obstacles: not the table top (within ``TABLE_BAND`` above it,
    or below it) and not the target (within ``TARGET_BAND`` of its cloud)."""
    from scipy.spatial import cKDTree

    pts = scene_world
    if table_z is not None:
        pts = pts[pts[:, 2] > table_z + TABLE_BAND]
    if len(pts):
        dist, _ = cKDTree(target_world).query(pts, k=1)
        pts = pts[dist > TARGET_BAND]
    return pts


def observation_from_cloud(
    points_world: npt.ArrayLike,
    basis: BasisPointSet,
    table_z: float | None = None,
    scene_points_world: npt.ArrayLike | None = None,
    camera_pos_world: npt.ArrayLike | None = None,
) -> Observation:
    """A segmented object cloud [N, 3] (world frame; NaN rows dropped) -> `Observation`.

    ``camera_pos_world`` [3]: where the camera that saw the cloud stands (world frame); given,
    the object frame is the view-canonical one (`object_frame_from_cloud`: turned about world
    ``z`` so the camera sees the object from the reference camera's azimuth; exactly the
    world-aligned frame for a camera at the reference camera's ``x, y``); None: world-aligned.

    ``scene_points_world`` [M, 3]: a cloud of the rest of the scene (other objects, the table,
    walls; NaN rows dropped). Its points that are neither the table top nor the target
    (`TABLE_BAND`, `TARGET_BAND`) become the obstacle cloud. ``table_z`` None: read off the
    clouds (`estimate_table_z`)."""
    pts = as_array(points_world, (None, 3), "points_world", finite=False)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < 10:
        raise PerceptionError(f"points_world: {len(pts)} finite points; at least 10 are needed")
    scene = None
    if scene_points_world is not None:
        scene = as_array(scene_points_world, (None, 3), "scene_points_world", finite=False)
        scene = scene[np.isfinite(scene).all(axis=1)]
    if table_z is None:
        table_z = estimate_table_z(pts, scene)
    elif not np.isfinite(table_z):
        raise PerceptionError(f"table_z must be finite or None, got {table_z}")
    T_wo = object_frame_from_cloud(pts, camera_pos_world)
    T_ow = invert_transform(T_wo)
    cloud = pts @ T_ow[:3, :3].T + T_ow[:3, 3]
    others = _empty_cloud() if scene is None else _obstacle_points(scene, pts, table_z)
    cam = None if camera_pos_world is None else as_array(camera_pos_world, (3,), "camera_pos_world")
    return Observation(pts, T_wo, cloud, basis.encode(cloud), float(table_z), others, cam)


def _pixels_world(
    cam: DepthCamera,
    frame: CameraFrame,
    mask: np.ndarray,
    rng: np.random.Generator,
    noise: CameraNoise | None,
) -> np.ndarray:
    """The world points [M, 3] of the pixels ``mask`` [H, W] of one depth frame, with the
    camera noise model where given."""
    v, u = np.nonzero(mask)
    z = frame.depth[v, u]
    pts_cam = np.stack([(u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z], axis=1)
    if noise is not None and len(pts_cam):
        pts_cam = apply_camera_noise(pts_cam, noise, rng)
    T = frame.T_world_camera
    return pts_cam @ T[:3, :3].T + T[:3, 3]


def observe_scene(
    scene: Scene,
    data: mujoco.MjData,
    basis: BasisPointSet,
    n_points: int = 1024,
    rng: np.random.Generator | None = None,
    noise: CameraNoise | None = DEFAULT_NOISE,
    view_canonical: bool = True,
    camera_refine: str = "none",
) -> Observation:
    """The scene's fixed depth camera -> `Observation` (as the data generator sees it), with
    the camera noise model of `fpte.scene.randomization` (range noise and point dropout;
    ``None`` uses the scene's camera config alone).

    Object 0 is the target. The camera's segmentation (the geom each pixel's ray hit) gives
    every other object's cloud from the same frame, with the same noise model: the obstacle
    cloud. The table height is the scene's (given by the simulator). ``view_canonical``: the
    object frame is turned about ``z`` for the scene's configured camera position (not the
    calibration-perturbed pose the cloud is put in the world with; `object_frame_from_cloud`),
    which is exactly the world-aligned frame for the reference camera; False: world-aligned.
    ``camera_refine``: refine the believed camera pose first, against the table ("table") or the
    table and the robot ("robot"; `fpte.scene.camera.refinement`); the other objects' clouds are
    put in the world with the same pose."""
    from fpte.scene.camera import DepthCamera, refinement

    rng = rng if rng is not None else np.random.default_rng(0)  # as DepthCamera.observe's
    cam = DepthCamera(scene)
    frame = cam.observe(data, n_points=n_points, rng=rng, noise=noise, **refinement(camera_refine))  # type: ignore[arg-type]
    cam_pos = scene.config.camera.pos if view_canonical else None
    obs = observation_from_cloud(
        frame.points_world, basis, float(scene.table_top_z), camera_pos_world=cam_pos
    )
    # the believed camera position (calibration error and refinement included), for the
    # planner's fill of the occluded side
    obs = replace(obs, camera_pos_world=np.array(frame.T_world_camera[:3, 3], dtype=np.float64))
    if scene.n_objects < 2:
        return obs
    others = np.isin(frame.geom_ids, np.concatenate(scene.object_geoms[1:]))
    pts = _pixels_world(cam, frame, others, rng, noise)
    pts.flags.writeable = False
    return replace(obs, obstacle_points_world=pts)


OCCLUDED_DEPTH = 0.0  # m: how far behind the target's seen surface the planner's world fills it
MAX_OCCLUDED_DEPTH = 0.3  # m: deeper than the largest object fpte is meant for


def check_occluded_depth(depth: float, name: str = "occluded_depth") -> float:
    """``depth`` if it is a fill depth in [0, `MAX_OCCLUDED_DEPTH`] m, else a `ConfigError`
    naming it as ``name`` (NaN included)."""
    if not (0 <= depth <= MAX_OCCLUDED_DEPTH):
        raise ConfigError(f"{name} must be in [0, {MAX_OCCLUDED_DEPTH:g}] m, got {depth}")
    return float(depth)


def occluded_fill(
    points_world: npt.ArrayLike,
    camera_pos_world: npt.ArrayLike,
    depth: float,
    step: float = 0.01,
    table_z: float | None = None,
) -> np.ndarray:
    """The seen surface ``points_world`` [N, 3] pushed back along the camera's rays by ``step``,
    ``2 step``, ... up to ``depth`` [N * n, 3] (world frame): the volume just behind what the
    camera saw, which is the object's as likely as not. Points at or below ``table_z`` are
    dropped (the table is in the world already). ``depth`` 0 gives no points."""
    p = as_array(points_world, (None, 3), "points_world")
    c = as_array(camera_pos_world, (3,), "camera_pos_world")
    if not (np.isfinite(depth) and depth >= 0 and np.isfinite(step) and step > 0):
        raise ConfigError(f"occluded_fill: depth must be >= 0 and step > 0, got {depth}, {step}")
    n = int(np.floor(depth / step + 1e-9))
    if n == 0 or len(p) == 0:
        return np.zeros((0, 3))
    ray = p - c
    norm = np.linalg.norm(ray, axis=1, keepdims=True)
    u = ray / np.where(norm > 0, norm, 1.0)
    t = step * np.arange(1, n + 1)
    out = (p[:, None, :] + t[None, :, None] * u[:, None, :]).reshape(-1, 3)
    if table_z is not None:
        out = out[out[:, 2] > table_z]
    return out


def planning_world(
    obs: Observation, static_world: WorldModel, occluded_depth: float = OCCLUDED_DEPTH
) -> WorldModel:
    """The planner's world: ``static_world``'s boxes (table, shelf, obstacles), the target's
    cloud and every other object's cloud as spheres (`WorldModel.with_object_cloud`, the same
    voxel grid for both). With ``occluded_depth`` > 0 and the camera's position known, the
    target's cloud is first filled ``occluded_depth`` behind its seen surface along the camera's
    rays (`occluded_fill`), so that no approach passes through the object's unseen side."""
    target = obs.points_world
    if occluded_depth > 0 and obs.camera_pos_world is not None:
        fill = occluded_fill(target, obs.camera_pos_world, occluded_depth, table_z=obs.table_z)
        target = np.concatenate([target, fill])
    return static_world.with_object_cloud(target, obstacle_points_world=obs.obstacle_points_world)


def observe_world(
    scene: Scene,
    data: mujoco.MjData,
    basis: BasisPointSet,
    n_points: int = 1024,
    rng: np.random.Generator | None = None,
    noise: CameraNoise | None = DEFAULT_NOISE,
    view_canonical: bool = True,
    camera_refine: str = "none",
    occluded_depth: float | None = None,
) -> tuple[Observation, WorldModel]:
    """Observe ``scene`` (`observe_scene`), then build the planning world (`planning_world`)
    from its static geometry (`WorldModel.from_scene` without the objects) and the clouds:
    what every simulated pipeline plans in."""
    from fpte.planning.world_model import WorldModel

    obs = observe_scene(
        scene,
        data,
        basis,
        n_points=n_points,
        rng=rng,
        noise=noise,
        view_canonical=view_canonical,
        camera_refine=camera_refine,
    )
    depth = OCCLUDED_DEPTH if occluded_depth is None else occluded_depth
    return obs, planning_world(obs, WorldModel.from_scene(scene, include_objects=False), depth)

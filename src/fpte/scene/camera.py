"""The fixed depth camera: ray-cast depth, segmentation, and the target's partial point cloud.

Depth comes from ``mj_multiRay`` through the pinhole model of the MuJoCo camera (it matches the
rendered depth buffer), and each ray reports the geom it hit, which is the segmentation.
Camera-frame points use the OpenCV convention: x right, y down, z forward (depth).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from fpte.errors import PerceptionError
from fpte.scene.pointcloud import add_depth_noise, cleanup_mask, resample_cloud
from fpte.scene.randomization import CameraNoise
from fpte.scene.robot_registration import RobotFit, RobotRegistration, register_to_robot
from fpte.scene.scene import CAMERA_NAME, Scene
from fpte.scene.sensor_model import calibration_offset, corrupt_depth, leak_mask
from fpte.scene.table_registration import TableFit, TableRegistration, register_to_table

# the neighbours of the statistical outlier removal a real camera's segmented cloud goes through
# (CameraNoise.outlier_std_ratio standard deviations)
OUTLIER_K = 8
# then its Euclidean clustering (`cluster_mask`): points linked within CLUSTER_RADIUS, or within
# CLUSTER_PIXELS pixel footprints at the cloud's median depth where that is more (a farther or
# coarser camera); kept, the largest cluster and those of CLUSTER_KEEP_SHARE of its size or more
CLUSTER_RADIUS = 0.01  # m
CLUSTER_PIXELS = 3.0
CLUSTER_KEEP_SHARE = 0.1

# MuJoCo cameras look along -z with +y up; OpenCV looks along +z with +y down.
_MJ_FROM_CV = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Observation:
    """One depth frame and the target object's partial cloud.

    ``T_world_camera`` is the camera pose the robot believes (the true one moved by the hand-eye
    calibration error of the camera model); the cloud is put in the world with it, as a real
    robot would. ``T_world_camera_true`` is the pose the rays were cast from.
    """

    depth: np.ndarray  # [H, W] metres along the optical axis, 0 where no depth (after the model)
    geom_ids: np.ndarray  # [H, W] geom hit by each pixel's ray, -1 for none (true segmentation)
    T_world_camera: np.ndarray  # [4, 4] believed OpenCV camera frame in the world
    points_world: np.ndarray  # [N, 3] target object's points (resampled to N if asked)
    points_camera: np.ndarray  # [N, 3] the same points in the camera frame
    n_visible: int  # object pixels before resampling (true segmentation, true depth)
    T_world_camera_true: np.ndarray | None = None  # [4, 4] where the rays came from
    mask: np.ndarray | None = None  # [H, W] bool: the pixels the cloud was taken from
    n_leaked: int = 0  # cloud pixels (before resampling) that are not the target's
    n_flying: int = 0  # cloud pixels (before resampling) with a mixed (flying) depth
    # the table plane the believed pose was refined against (`fpte.scene.table_registration`);
    # None: not refined (an exact camera, or registration off)
    table_fit: TableFit | None = None
    robot_fit: RobotFit | None = None  # the robot's pixels it was then refined against


# the believed camera pose's refinements a pipeline may ask for by name (`refinement`)
CAMERA_REFINES = ("none", "table", "robot")


def refinement(name: str) -> dict[str, TableRegistration | RobotRegistration | None]:
    """`DepthCamera.observe`'s refinement arguments for ``name``: "none" (the pose as believed),
    "table" (its tilt and height against the table), "robot" (the table, then the robot's own
    pixels)."""
    from fpte.errors import ConfigError

    if name not in CAMERA_REFINES:
        raise ConfigError(f"camera refinement {name!r} is not one of {CAMERA_REFINES}")
    return {
        "table_registration": TableRegistration() if name in ("table", "robot") else None,
        "robot_registration": RobotRegistration() if name == "robot" else None,
    }


class DepthCamera:
    """Casts one ray per pixel from the scene's fixed camera."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        c = scene.config.camera
        self.width, self.height = int(c.width), int(c.height)
        f = 0.5 * self.height / np.tan(np.deg2rad(c.fovy_deg) / 2)
        self.fx = self.fy = f
        self.cx, self.cy = (self.width - 1) / 2, (self.height - 1) / 2
        u, v = np.meshgrid(np.arange(self.width), np.arange(self.height))
        rays_cv = np.stack(
            [(u - self.cx) / f, (v - self.cy) / f, np.ones_like(u, dtype=float)], axis=-1
        ).reshape(-1, 3)
        self._rays_cv = rays_cv  # z = 1: depth = ray parameter along these
        self._cam_id = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAME)

    @property
    def intrinsics(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def T_world_camera(self, d: mujoco.MjData) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = d.cam_xmat[self._cam_id].reshape(3, 3) @ _MJ_FROM_CV
        T[:3, 3] = d.cam_xpos[self._cam_id]
        return T

    def depth_and_segmentation(self, d: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(depth [H, W], geom ids [H, W], T_world_camera) at the state in d (kinematics current)."""
        T = self.T_world_camera(d)
        depth, geomid = self._cast(d, T)
        return depth, geomid, T

    def predicted_robot(self, d: mujoco.MjData, T_world_camera: np.ndarray) -> np.ndarray:
        """[N, 3] world points of the robot's surface that a camera at ``T_world_camera`` would
        see, one per pixel whose ray meets a robot geom first (the robot's joints in ``d``)."""
        depth, geomid = self._cast(d, T_world_camera)
        hit = (depth > 0) & np.isin(geomid, self.scene.robot_geoms)
        rays = self._rays_cv.reshape(self.height, self.width, 3)
        pts = rays[hit] * depth[hit][:, None]
        return pts @ T_world_camera[:3, :3].T + T_world_camera[:3, 3]

    def _cast(self, d: mujoco.MjData, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(depth [H, W], geom ids [H, W]) of rays cast from the camera pose ``T``."""
        m = self.scene.model
        R = T[:3, :3]
        vec = (self._rays_cv @ R.T).astype(np.float64)
        n = vec.shape[0]
        geomid = np.full(n, -1, dtype=np.int32)
        dist = np.full(n, -1.0)
        mujoco.mj_multiRay(
            m,
            d,
            T[:3, 3].copy(),
            vec.flatten(),
            None,
            True,
            -1,
            geomid,
            dist,
            None,
            n,
            float(self.scene.config.camera.max_range),
        )
        hit = dist >= 0
        depth = np.where(hit, dist, 0.0)  # ray parameter = depth since ray z = 1
        return depth.reshape(self.height, self.width), geomid.reshape(self.height, self.width)

    def observe(
        self,
        d: mujoco.MjData,
        object_index: int = 0,
        n_points: int | None = 2048,
        rng: np.random.Generator | None = None,
        depth_noise_std: float | None = None,
        noise: CameraNoise | None = None,
        clusters: bool = True,
        table_registration: TableRegistration | None = None,
        robot_registration: RobotRegistration | None = None,
    ) -> Observation:
        """The target object's partial cloud, segmented by the geoms the rays hit.

        ``noise``: one scene's real-camera model (:class:`CameraNoise`; correlated depth noise,
        holes, flying pixels, a leaking mask and a calibration error, see
        :mod:`fpte.scene.sensor_model`), drawn from ``rng``; when given, ``depth_noise_std`` and
        the config's are not used. Without it: exact segmentation and extrinsics, and
        independent range noise of ``depth_noise_std`` (default: the camera config's).

        The real camera's cloud goes through the robot's cleanup when
        ``noise.outlier_std_ratio > 0``: the statistical outlier removal, then the Euclidean
        clustering (``clusters``; False leaves it out, to measure what it takes off). With
        ``table_registration``, the believed pose is then refined against the table's pixels
        around the object (`fpte.scene.table_registration`: the tilt and height the calibration
        error gives the table), the scene's table top being the known height; None (the
        default, what the shipped models were trained with) keeps the believed pose as drawn.
        With ``robot_registration`` too, the pose is refined further against the robot's own
        pixels (`fpte.scene.robot_registration`: the turn about the vertical and the shift the
        table cannot show).

        Raises PerceptionError if the object is not visible.
        """
        rng = rng if rng is not None else np.random.default_rng(0)
        depth, geom_ids, T = self.depth_and_segmentation(d)
        truth = np.isin(geom_ids, self.scene.object_geoms[object_index])
        n_vis = int(truth.sum())
        if n_vis == 0:
            raise PerceptionError(
                f"object {object_index} ({self.scene.objects[object_index].name}) is not visible "
                "from the camera: move the camera or the object"
            )
        rays = self._rays_cv.reshape(self.height, self.width, 3)
        T_believed, mask, flying = T, truth, np.zeros_like(truth)
        table_fit: TableFit | None = None
        robot_fit: RobotFit | None = None
        if noise is not None:
            depth, mask, flying = self._real_camera(depth, truth, rays, noise, rng)
            T_believed = T @ calibration_offset(
                np.asarray(noise.calibration_translation), np.asarray(noise.calibration_rotation)
            )
            pts_cam = rays[mask] * depth[mask][:, None]
            if noise.outlier_std_ratio > 0:
                keep = self._cleanup(pts_cam, noise, clusters)
                pts_cam = pts_cam[keep]
                mask = mask.copy()
                mask[mask] = keep
            if table_registration is not None or robot_registration is not None:
                seen = (depth > 0) & ~mask  # the pixels both refinements fit against
                rest_cam = rays[seen] * depth[seen][:, None]
            if table_registration is not None:
                T_believed, table_fit = register_to_table(
                    T_believed,
                    rest_cam,
                    pts_cam,
                    float(self.scene.table_top_z),
                    table_registration,
                )
            if robot_registration is not None:
                T_believed, robot_fit = register_to_robot(
                    T_believed,
                    rest_cam,
                    self.predicted_robot(d, T_believed),
                    robot_registration,
                )
        else:
            pts_cam = rays[mask] * depth[mask][:, None]
            sigma = self.scene.config.camera.depth_noise_std if depth_noise_std is None else depth_noise_std
            if sigma > 0:
                pts_cam = add_depth_noise(pts_cam, sigma, rng)
        n_leaked, n_flying = int((mask & ~truth).sum()), int((mask & flying).sum())
        if n_points is not None:
            pts_cam = resample_cloud(pts_cam, n_points, rng)
        pts_world = pts_cam @ T_believed[:3, :3].T + T_believed[:3, 3]
        return Observation(
            depth=depth,
            geom_ids=geom_ids,
            T_world_camera=T_believed,
            points_world=pts_world,
            points_camera=pts_cam,
            n_visible=n_vis,
            T_world_camera_true=T,
            mask=mask,
            n_leaked=n_leaked,
            n_flying=n_flying,
            table_fit=table_fit,
            robot_fit=robot_fit,
        )

    def _cleanup(self, pts_cam: np.ndarray, noise: CameraNoise, clusters: bool) -> np.ndarray:
        """``[M]`` bool, the points of the segmented cloud ``pts_cam [M, 3]`` the robot keeps
        (`cleanup_mask`), the clustering radius set by the cloud's median depth."""
        radius = (
            max(CLUSTER_RADIUS, CLUSTER_PIXELS * float(np.median(pts_cam[:, 2])) / self.fx)
            if clusters
            else None
        )
        return cleanup_mask(
            pts_cam, OUTLIER_K, noise.outlier_std_ratio, radius, CLUSTER_KEEP_SHARE, noise.min_points
        )

    def _real_camera(
        self,
        depth: np.ndarray,
        truth: np.ndarray,
        rays: np.ndarray,
        noise: CameraNoise,
        rng: np.random.Generator,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(corrupted depth, cloud mask, flying pixels; each [H, W]): the sensor model on
        the whole image, then the leaking mask; at least ``noise.min_points`` pixels of the
        object kept (the ones that lost their depth get it back, noisy)."""
        out = corrupt_depth(depth, rays, noise, rng)
        usable = out.depth > 0
        mask = leak_mask(truth, usable, noise, rng) & usable
        need = min(noise.min_points, int(truth.sum())) - int((mask & truth).sum())
        z = out.depth
        if need > 0:
            lost = np.flatnonzero(truth & ~mask)
            back = rng.choice(lost, size=min(need, len(lost)), replace=False)
            z = z.copy()
            flat = z.reshape(-1)
            flat[back] = depth.reshape(-1)[back] * (
                1.0 + noise.depth_noise_std * rng.standard_normal(len(back))
            )
            mask = mask.copy()
            mask.reshape(-1)[back] = True
        return z, mask, out.flying

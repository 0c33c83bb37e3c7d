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
from fpte.scene.pointcloud import add_depth_noise, resample_cloud
from fpte.scene.randomization import CameraNoise, apply_camera_noise
from fpte.scene.scene import CAMERA_NAME, Scene

# MuJoCo cameras look along -z with +y up; OpenCV looks along +z with +y down.
_MJ_FROM_CV = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Observation:
    """One depth frame and the target object's partial cloud."""

    depth: np.ndarray  # [H, W] metres along the optical axis, 0 where nothing was hit
    geom_ids: np.ndarray  # [H, W] geom hit by each pixel's ray, -1 for none (segmentation)
    T_world_camera: np.ndarray  # [4, 4] OpenCV camera frame in the world
    points_world: np.ndarray  # [N, 3] target object's points (resampled to N if asked)
    points_camera: np.ndarray  # [N, 3] the same points in the camera frame
    n_visible: int  # object pixels before resampling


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
        m = self.scene.model
        T = self.T_world_camera(d)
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
        return depth.reshape(self.height, self.width), geomid.reshape(self.height, self.width), T

    def observe(
        self,
        d: mujoco.MjData,
        object_index: int = 0,
        n_points: int | None = 2048,
        rng: np.random.Generator | None = None,
        depth_noise_std: float | None = None,
        noise: CameraNoise | None = None,
    ) -> Observation:
        """The target object's partial cloud, segmented by the geoms the rays hit.

        ``noise``: the camera noise model (range noise + point dropout,
        :func:`fpte.scene.randomization.apply_camera_noise`) applied to the object's points
        before resampling; when given, ``depth_noise_std`` and the config's are not used.

        Raises PerceptionError if the object is not visible.
        """
        rng = rng if rng is not None else np.random.default_rng(0)
        depth, geom_ids, T = self.depth_and_segmentation(d)
        mask = np.isin(geom_ids, self.scene.object_geoms[object_index])
        n_vis = int(mask.sum())
        if n_vis == 0:
            raise PerceptionError(
                f"object {object_index} ({self.scene.objects[object_index].name}) is not visible "
                "from the camera: move the camera or the object"
            )
        pts_cam = self._rays_cv.reshape(self.height, self.width, 3)[mask] * depth[mask][:, None]
        sigma = self.scene.config.camera.depth_noise_std if depth_noise_std is None else depth_noise_std
        if noise is not None:
            pts_cam = apply_camera_noise(pts_cam, noise, rng)
        elif sigma > 0:
            pts_cam = add_depth_noise(pts_cam, sigma, rng)
        if n_points is not None:
            pts_cam = resample_cloud(pts_cam, n_points, rng)
        pts_world = pts_cam @ T[:3, :3].T + T[:3, 3]
        return Observation(
            depth=depth,
            geom_ids=geom_ids,
            T_world_camera=T,
            points_world=pts_world,
            points_camera=pts_cam,
            n_visible=n_vis,
        )

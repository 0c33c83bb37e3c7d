"""What the pipeline knows of the object: one partial cloud, its object frame, its BPS.

The same for simulation (`observe_scene`: the fixed depth camera) and a real robot
(`observation_from_cloud`: a segmented object cloud in the robot's world frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fpte._validate import as_array
from fpte.bps import BasisPointSet
from fpte.errors import PerceptionError
from fpte.grasp.frames import invert_transform
from fpte.scene.pointcloud import object_frame_from_cloud
from fpte.scene.randomization import CameraNoise

DEFAULT_NOISE = CameraNoise()  # what the evaluation pipelines see


@dataclass(frozen=True)
class Observation:
    points_world: np.ndarray  # [N, 3] object cloud, world frame
    T_world_object: np.ndarray  # [4, 4] the object frame the grasps are expressed in
    cloud_object: np.ndarray  # [N, 3] the cloud in that frame
    bps: np.ndarray  # [P] float32 BPS of cloud_object
    table_z: float | None = None  # world z of the supporting table top, where known


def observation_from_cloud(
    points_world: npt.ArrayLike, basis: BasisPointSet, table_z: float | None = None
) -> Observation:
    """A segmented object cloud [N, 3] (world frame; NaN rows dropped) -> `Observation`."""
    pts = as_array(points_world, (None, 3), "points_world", finite=False)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < 10:
        raise PerceptionError(f"points_world: {len(pts)} finite points; at least 10 are needed")
    T_wo = object_frame_from_cloud(pts)
    T_ow = invert_transform(T_wo)
    cloud = pts @ T_ow[:3, :3].T + T_ow[:3, 3]
    return Observation(pts, T_wo, cloud, basis.encode(cloud), table_z)


def observe_scene(
    scene: object,
    data: object,
    basis: BasisPointSet,
    n_points: int = 1024,
    rng: np.random.Generator | None = None,
    noise: CameraNoise | None = DEFAULT_NOISE,
) -> Observation:
    """The scene's fixed depth camera -> `Observation` (as the data generator sees it), with
    the camera noise model of `fpte.scene.randomization` (range noise and point dropout;
    ``None`` uses the scene's camera config alone)."""
    from fpte.scene.camera import DepthCamera

    obs = DepthCamera(scene).observe(data, n_points=n_points, rng=rng, noise=noise)  # type: ignore[arg-type]
    return observation_from_cloud(obs.points_world, basis, float(scene.table_top_z))  # type: ignore[attr-defined]

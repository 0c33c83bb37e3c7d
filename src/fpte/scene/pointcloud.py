"""Pure functions on point clouds: validation, cleaning, resampling, noise, object frame.

Clouds are ``[N, 3]`` float arrays in metres. Functions that draw randomness take an explicit
``np.random.Generator``.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from fpte._validate import as_array
from fpte.errors import ConfigError, PerceptionError

__all__ = [
    "add_depth_noise",
    "cleanup_mask",
    "cluster_mask",
    "drop_invalid",
    "inlier_mask",
    "object_frame_from_cloud",
    "reference_camera_xy",
    "remove_outliers",
    "resample_cloud",
    "validate_cloud",
    "view_yaw",
]


def validate_cloud(points: npt.ArrayLike, name: str = "points") -> np.ndarray:
    """Return ``points`` as a float64 ``[N, 3]`` array (NaN rows kept) or raise.

    Raises :class:`ShapeError` for a wrong shape and :class:`PerceptionError` for an empty
    cloud or one where no row is entirely finite.
    """
    arr = as_array(points, (None, 3), name, finite=False)
    if arr.shape[0] == 0:
        raise PerceptionError(f"{name}: the point cloud is empty; the object may not be visible")
    if not np.any(np.all(np.isfinite(arr), axis=1)):
        raise PerceptionError(
            f"{name}: all {arr.shape[0]} points are NaN or infinite; the object may not be visible"
        )
    return arr


def drop_invalid(points: npt.ArrayLike) -> np.ndarray:
    """``[M', 3]``: the rows of ``points[M, 3]`` whose three coordinates are all finite.

    May return an empty ``[0, 3]`` array; use :func:`validate_cloud` to reject that.
    """
    arr = as_array(points, (None, 3), "points", finite=False)
    return arr[np.all(np.isfinite(arr), axis=1)]


def resample_cloud(points: npt.ArrayLike, n: int, rng: np.random.Generator) -> np.ndarray:
    """``[n, 3]`` points drawn from ``points[M, 3]``.

    Without replacement (a random subset, in random order) when ``M >= n``; otherwise with
    replacement (every point may repeat). ``points`` must be finite (call
    :func:`drop_invalid` first). Raises :class:`PerceptionError` when ``M == 0``.
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ConfigError(f"n must be an int >= 1, got {n!r}")
    if not isinstance(rng, np.random.Generator):
        raise ConfigError(f"rng must be a numpy Generator, got {type(rng).__name__}")
    arr = as_array(points, (None, 3), "points")
    m = arr.shape[0]
    if m == 0:
        raise PerceptionError("points: cannot resample an empty point cloud")
    idx = rng.choice(m, size=int(n), replace=m < n)
    return arr[idx]


def add_depth_noise(points_cam: npt.ArrayLike, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Perturb each point along its camera ray: range ``r -> max(r + e, 0)``, ``e ~ N(0, sigma)``.

    ``points_cam[N, 3]`` are in the camera frame (camera at the origin), so the direction of
    each point is kept and only its distance to the camera changes. A point at the origin is
    left unchanged. ``sigma`` is the standard deviation in metres (``0`` = no noise).
    """
    if not isinstance(sigma, int | float | np.floating) or not (math.isfinite(sigma) and sigma >= 0):
        raise ConfigError(f"sigma must be a finite float >= 0, got {sigma!r}")
    if not isinstance(rng, np.random.Generator):
        raise ConfigError(f"rng must be a numpy Generator, got {type(rng).__name__}")
    arr = as_array(points_cam, (None, 3), "points_cam")
    r = np.linalg.norm(arr, axis=1)
    noise = rng.normal(0.0, float(sigma), size=arr.shape[0]) if sigma > 0 else np.zeros(len(r))
    new_r = np.maximum(r + noise, 0.0)
    scale = np.where(r > 0.0, new_r / np.where(r > 0.0, r, 1.0), 1.0)
    return arr * scale[:, None]


def inlier_mask(points: npt.ArrayLike, k: int = 8, std_ratio: float = 2.0) -> np.ndarray:
    """``[M]`` bool: False for the statistical outliers of ``points[M, 3]``, the points whose
    mean distance to their ``k`` nearest neighbours exceeds the cloud's mean of it by more than
    ``std_ratio`` standard deviations (the usual depth-camera cleanup: flying pixels and thin
    leaked streaks are sparse, surfaces are dense). All True for ``k + 1`` points or fewer."""
    from scipy.spatial import cKDTree

    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ConfigError(f"k must be an int >= 1, got {k!r}")
    if not (math.isfinite(std_ratio) and std_ratio > 0):
        raise ConfigError(f"std_ratio must be > 0, got {std_ratio!r}")
    arr = as_array(points, (None, 3), "points")
    if len(arr) <= k + 1:
        return np.ones(len(arr), dtype=bool)
    dist, _ = cKDTree(arr).query(arr, k=k + 1)
    mean = dist[:, 1:].mean(axis=1)
    return np.asarray(mean <= mean.mean() + std_ratio * mean.std())


def cluster_mask(
    points: npt.ArrayLike, radius: float = 0.01, keep_share: float = 0.1, min_points: int = 1
) -> np.ndarray:
    """``[M]`` bool: the Euclidean clusters of ``points[M, 3]`` that are the object (the
    segmentation pipeline's cleanup after the outlier removal: PCL's ``EuclideanClusterExtraction``).

    Points closer than ``radius`` are linked; the connected components of that graph are the
    clusters. Kept: the largest cluster and every cluster of at least ``keep_share`` of its size
    (an object seen in pieces, e.g. a handle cut off its body by an occlusion, keeps its
    pieces); streaks of flying pixels and stray leaked patches are small clusters and go. If
    that keeps fewer than ``min_points`` points, the next largest clusters are added until it
    does (all points when there are fewer than ``min_points``). Never adds a point."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    if not (isinstance(radius, int | float | np.floating) and math.isfinite(radius) and radius > 0):
        raise ConfigError(f"radius must be a finite float > 0 m, got {radius!r}")
    if not (math.isfinite(keep_share) and 0.0 < keep_share <= 1.0):
        raise ConfigError(f"keep_share must lie in (0, 1], got {keep_share!r}")
    if isinstance(min_points, bool) or not isinstance(min_points, int | np.integer) or min_points < 1:
        raise ConfigError(f"min_points must be an int >= 1, got {min_points!r}")
    arr = as_array(points, (None, 3), "points")
    m = len(arr)
    if m <= 1:
        return np.ones(m, dtype=bool)
    pairs = cKDTree(arr).query_pairs(float(radius), output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    n_comp, labels = connected_components(graph, directed=False)
    sizes = np.bincount(labels, minlength=n_comp)
    order = np.argsort(-sizes, kind="stable")  # largest first
    keep_comp = sizes >= keep_share * sizes[order[0]]
    need = min(int(min_points), m)
    total = int(sizes[keep_comp].sum())
    for c in order:  # top up with the next largest clusters
        if total >= need:
            break
        if not keep_comp[c]:
            keep_comp[c] = True
            total += int(sizes[c])
    return np.asarray(keep_comp[labels])


def cleanup_mask(
    points: npt.ArrayLike,
    k: int = 8,
    std_ratio: float = 2.0,
    radius: float | None = 0.01,
    keep_share: float = 0.1,
    min_points: int = 1,
) -> np.ndarray:
    """``[M]`` bool: the points of a segmented cloud ``points[M, 3]`` that a robot's cleanup
    keeps: the statistical outlier removal (:func:`inlier_mask`; undone when it would leave
    fewer than ``min_points``), then the Euclidean clusters of the object (:func:`cluster_mask`
    at ``radius``; None: no clustering). At least ``min(min_points, M)`` points are kept."""
    arr = as_array(points, (None, 3), "points")
    keep = inlier_mask(arr, k, std_ratio)
    if keep.sum() < min_points:
        keep[:] = True
    if radius is not None and keep.sum() > 1:
        keep[keep] = cluster_mask(arr[keep], radius, keep_share, min_points)
    return keep


def remove_outliers(points: npt.ArrayLike, k: int = 8, std_ratio: float = 2.0) -> np.ndarray:
    """``[M', 3]``: ``points[M, 3]`` without the statistical outliers of :func:`inlier_mask`."""
    arr = as_array(points, (None, 3), "points")
    return arr[inlier_mask(arr, k, std_ratio)]


def reference_camera_xy() -> tuple[float, float]:
    """The world ``(x, y)`` of the reference camera: the scene config's default camera (the
    one the data generator observes every scene with), which the object frame's yaw is
    measured from."""
    from fpte.scene.scene_config import CameraConfig

    x, y, _ = CameraConfig().pos
    return float(x), float(y)


def view_yaw(centroid_world: npt.ArrayLike, camera_pos_world: npt.ArrayLike) -> float:
    """The view-canonical yaw (radians, in (-pi, pi]): the azimuth of the ray camera ->
    centroid minus that of the ray reference camera -> centroid (`reference_camera_xy`).
    Exactly 0.0 where the camera's ``(x, y)`` is the reference camera's. Raises
    :class:`PerceptionError` where the camera stands (in ``x, y``) on the centroid, where no
    azimuth exists."""
    c = as_array(centroid_world, (3,), "centroid_world")
    cam = as_array(camera_pos_world, (3,), "camera_pos_world")
    rx, ry = reference_camera_xy()
    if float(cam[0]) == rx and float(cam[1]) == ry:
        return 0.0
    d_cam, d_ref = c[:2] - cam[:2], c[:2] - np.array([rx, ry])
    if np.hypot(*d_cam) < 1e-6 or np.hypot(*d_ref) < 1e-6:
        raise PerceptionError(
            "camera_pos_world: the camera (or the reference camera) stands above the cloud's "
            "centroid; the view-canonical yaw is undefined there"
        )
    yaw = math.atan2(d_cam[1], d_cam[0]) - math.atan2(d_ref[1], d_ref[0])
    return float(math.atan2(math.sin(yaw), math.cos(yaw)))


def object_frame_from_cloud(
    points_world: npt.ArrayLike, camera_pos_world: npt.ArrayLike | None = None
) -> np.ndarray:
    """``T_world_object[4, 4]``: origin at the cloud centroid, ``z`` = world ``z`` (up).

    ``camera_pos_world`` None (or a camera at the reference camera's ``(x, y)``, see
    `reference_camera_xy`): the axes are the world's, the rotation is exactly the identity
    (the frame every training scene was expressed in). Otherwise the view-canonical frame:
    rotated about world ``z`` by `view_yaw` (camera -> centroid azimuth minus reference camera
    -> centroid azimuth), so the camera looks at the object, in the object frame, from the
    azimuth the reference camera looks at it from in the world. Nothing else is estimated
    from the cloud. The centroid is the mean of the finite rows; for a single-view cloud it
    lies on the visible side of the object, not at its true centre. Raises
    :class:`PerceptionError` for an empty or all-NaN cloud.
    """
    arr = validate_cloud(points_world, "points_world")
    finite = arr[np.all(np.isfinite(arr), axis=1)]
    T = np.eye(4)
    T[:3, 3] = finite.mean(axis=0)
    if camera_pos_world is not None:
        yaw = view_yaw(T[:3, 3], camera_pos_world)
        if yaw != 0.0:
            c, s = math.cos(yaw), math.sin(yaw)
            T[:2, :2] = [[c, -s], [s, c]]
    return T

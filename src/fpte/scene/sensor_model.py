"""A real depth camera's errors, as pure functions on a depth image and its segmentation.

The image model is applied by :meth:`fpte.scene.camera.DepthCamera.observe` with one
:class:`fpte.scene.randomization.CameraNoise` draw (the parameters of one scene's camera).
Arrays are images ``[H, W]`` (row ``v``, column ``u``); depth is metres along the optical axis
(OpenCV camera frame: x right, y down, z forward), 0 where a pixel has no depth. Every function
that draws randomness takes an explicit ``np.random.Generator``.

What a structured-light / active-stereo camera does to the depth of a tabletop scene, and the
magnitudes chosen (sources in ``docs/camera.md``):

* axial noise growing with depth squared (stereo: ``sigma_z = z^2 * subpixel / (f * baseline)``),
  as white per-pixel noise plus a smooth low-frequency field (the matching window and residual
  lens / projector calibration make the error spatially correlated);
* flying (mixed) pixels on depth discontinuities, their depth between the foreground and the
  background;
* holes: a few pixels everywhere, many at grazing incidence, blobs (specular and dark patches)
  and the occlusion shadows next to depth edges;
* a segmentation mask that leaks a few pixels of whatever lies next to the object (table,
  neighbours), in patches along its border;
* a hand-eye calibration error: the extrinsics the robot believes differ from the true ones by a
  small rigid motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial.transform import Rotation

from fpte.scene.randomization import CameraNoise

__all__ = [
    "DepthCorruption",
    "calibration_offset",
    "corrupt_depth",
    "depth_edges",
    "incidence_cosine",
    "leak_mask",
    "smooth_field",
]


def smooth_field(shape: tuple[int, int], scale_px: float, rng: np.random.Generator) -> np.ndarray:
    """``[H, W]`` zero-mean, unit-std random field whose correlation length is ``scale_px``.

    White noise on a grid of spacing ``scale_px``, interpolated with cubic B-splines.
    """
    h, w = shape
    s = max(float(scale_px), 1.0)
    coarse = rng.standard_normal((int(math.ceil(h / s)) + 4, int(math.ceil(w / s)) + 4))
    vv, uu = np.meshgrid(np.arange(h) / s + 1.5, np.arange(w) / s + 1.5, indexing="ij")
    f = ndimage.map_coordinates(coarse, [vv, uu], order=3, mode="nearest")
    sd = float(f.std())
    return (f - f.mean()) / (sd if sd > 0 else 1.0)


def depth_edges(depth: np.ndarray, jump_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(edge ``[H, W]`` bool, far_depth ``[H, W]``): pixels with depth whose 4-neighbour differs
    by more than ``jump_m`` or has no depth, and the depth across the largest such jump (0 where
    the neighbour has none)."""
    valid = depth > 0
    pad = np.pad(depth, 1, mode="edge")
    nbrs = np.stack([pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]])  # [4, H, W]
    diff = np.where(nbrs > 0, np.abs(nbrs - depth), np.inf)
    k = np.argmax(diff, axis=0)
    big = np.take_along_axis(diff, k[None], axis=0)[0]
    far = np.take_along_axis(nbrs, k[None], axis=0)[0]
    edge = valid & (big > jump_m)
    return edge, np.where(edge, far, 0.0)


def incidence_cosine(points_cam: np.ndarray) -> np.ndarray:
    """``[H, W]`` |cos| of the angle between each pixel's ray and the surface normal estimated
    from the point image ``points_cam[H, W, 3]`` (central differences); 1 where undefined."""
    du = np.zeros_like(points_cam)
    dv = np.zeros_like(points_cam)
    du[:, 1:-1] = points_cam[:, 2:] - points_cam[:, :-2]
    dv[1:-1] = points_cam[2:] - points_cam[:-2]
    n = np.cross(du, dv)
    nn = np.linalg.norm(n, axis=-1)
    rn = np.linalg.norm(points_cam, axis=-1)
    ok = (nn > 0) & (rn > 0)
    cos = np.ones(points_cam.shape[:2])
    cos[ok] = np.abs(np.einsum("ij,ij->i", n[ok], points_cam[ok])) / (nn[ok] * rn[ok])
    return cos


@dataclass(frozen=True)
class DepthCorruption:
    """The corrupted depth image and what was done to it (all ``[H, W]``)."""

    depth: np.ndarray  # metres, 0 where a hole
    flying: np.ndarray  # bool: mixed-depth pixels
    holes: np.ndarray  # bool: pixels that had depth and lost it


def corrupt_depth(
    depth: np.ndarray,
    rays_cv: np.ndarray,
    noise: CameraNoise,
    rng: np.random.Generator,
) -> DepthCorruption:
    """Apply ``noise``'s depth errors to ``depth[H, W]`` (rays ``rays_cv[H, W, 3]`` with z = 1).

    Order: flying pixels and edge shadows on the true edges, holes (base rate + grazing +
    blobs), then the axial noise ``z^2 (depth_noise_std * white + correlated_noise_std * field)``.
    """
    h, w = depth.shape
    valid = depth > 0
    edge, far = depth_edges(depth, noise.edge_jump_m)
    u = rng.random((3, h, w))
    out = depth.copy()
    with_far = edge & (far > 0)
    flying = with_far & (u[0] < noise.flying_pixel_prob)
    mix = rng.random((h, w))
    out[flying] = depth[flying] + mix[flying] * (far[flying] - depth[flying])
    holes = edge & ~flying & (u[1] < noise.edge_dropout)
    cos = incidence_cosine(rays_cv * depth[..., None])
    p_drop = np.clip(noise.dropout + noise.grazing_dropout * (1.0 - cos) ** 2, 0.0, 1.0)
    holes |= valid & (u[2] < p_drop)
    if noise.hole_fraction > 0:
        blob = smooth_field((h, w), 6.0, rng)
        holes |= valid & (blob > _normal_quantile(1.0 - noise.hole_fraction))
    z = out
    white = rng.standard_normal((h, w))
    field = (
        smooth_field((h, w), noise.correlated_scale_px, rng)
        if noise.correlated_noise_std > 0
        else np.zeros((h, w))
    )
    z = np.where(valid, z + z**2 * (noise.depth_noise_std * white + noise.correlated_noise_std * field), 0.0)
    z = np.where(holes | (z <= 0), 0.0, z)
    return DepthCorruption(depth=z, flying=flying & ~holes, holes=holes & valid)


def leak_mask(
    mask: np.ndarray, usable: np.ndarray, noise: CameraNoise, rng: np.random.Generator
) -> np.ndarray:
    """``mask[H, W]`` grown into its border band of ``mask_leak_px`` pixels, in patches covering
    about ``mask_leak`` of the band (only pixels where ``usable``, i.e. with depth)."""
    if noise.mask_leak_px < 1 or noise.mask_leak <= 0 or not mask.any():
        return mask.copy()
    band = ndimage.binary_dilation(mask, structure=np.ones((3, 3), bool), iterations=noise.mask_leak_px)
    band &= ~mask & usable
    patches = smooth_field(mask.shape, 2.0, rng) > _normal_quantile(1.0 - noise.mask_leak)
    return mask | (band & patches)


def calibration_offset(translation_m: np.ndarray, rotation_rad: np.ndarray) -> np.ndarray:
    """``T_true_believed[4, 4]``: the believed camera frame in the true one, from a translation
    [3] (metres) and a rotation vector [3] (radians)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.asarray(rotation_rad, dtype=float)).as_matrix()
    T[:3, 3] = np.asarray(translation_m, dtype=float)
    return T


def _normal_quantile(p: float) -> float:
    from scipy.special import ndtri

    return float(ndtri(min(max(p, 1e-9), 1 - 1e-9)))

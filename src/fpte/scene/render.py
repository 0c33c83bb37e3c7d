"""Offscreen pictures of a scene (set ``MUJOCO_GL=egl`` on a headless machine).

`render_rgb` draws the scene from the fixed camera or from a free viewpoint, optionally with a
point cloud overlaid as small spheres; `depth_to_png` turns a depth image into a grey PNG.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np
from PIL import Image

from fpte.errors import FpteError
from fpte.scene.scene import CAMERA_NAME, Scene


class RenderError(FpteError):
    """Offscreen rendering is unavailable (no GL context)."""


def _free_camera(lookat: np.ndarray, distance: float, azimuth: float, elevation: float) -> mujoco.MjvCamera:
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.distance = distance
    cam.azimuth = azimuth
    cam.elevation = elevation
    return cam


def render_rgb(
    scene: Scene,
    d: mujoco.MjData,
    width: int = 640,
    height: int = 480,
    camera: str | None = None,
    view: tuple[float, float, float] = (1.6, 135.0, -25.0),
    lookat: tuple[float, float, float] | None = None,
    points: np.ndarray | None = None,
    point_radius: float = 0.004,
    point_rgba: tuple[float, float, float, float] = (0.1, 0.8, 0.2, 1.0),
) -> np.ndarray:
    """An RGB image [H, W, 3] uint8. ``camera`` names a model camera (e.g. the depth camera);
    None uses a free camera at (distance, azimuth, elevation) = ``view`` around ``lookat``."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    m = scene.model
    m.vis.global_.offwidth = max(m.vis.global_.offwidth, width)
    m.vis.global_.offheight = max(m.vis.global_.offheight, height)
    try:
        renderer = mujoco.Renderer(m, height=height, width=width, max_geom=20000)
    except Exception as exc:  # GL errors come as several types
        raise RenderError(
            f"offscreen rendering failed ({exc}); set MUJOCO_GL=egl or MUJOCO_GL=osmesa"
        ) from exc
    try:
        if camera is not None:
            cam: mujoco.MjvCamera | str | int = camera
        else:
            t = scene.config.table
            la = np.array(lookat if lookat is not None else (t.center_xy[0] - 0.15, 0.0, t.height + 0.15))
            cam = _free_camera(la, *view)
        renderer.update_scene(d, camera=cam)
        if points is not None:
            sc = renderer.scene
            for p in np.asarray(points)[: sc.maxgeom - sc.ngeom]:
                g = sc.geoms[sc.ngeom]
                mujoco.mjv_initGeom(
                    g,
                    mujoco.mjtGeom.mjGEOM_SPHERE,
                    np.array([point_radius, 0, 0]),
                    np.asarray(p, dtype=float),
                    np.eye(3).flatten(),
                    np.asarray(point_rgba, dtype=np.float32),
                )
                sc.ngeom += 1
        return renderer.render().copy()
    finally:
        renderer.close()


def camera_view(scene: Scene, d: mujoco.MjData, width: int = 320, height: int = 240) -> np.ndarray:
    """What the fixed depth camera sees, in colour."""
    return render_rgb(scene, d, width=width, height=height, camera=CAMERA_NAME)


def depth_to_png(depth: np.ndarray, path: str | Path) -> None:
    """Save a depth image (metres, 0 = no hit) as an 8-bit PNG, near = bright."""
    valid = depth > 0
    img = np.zeros(depth.shape, dtype=np.uint8)
    if valid.any():
        lo, hi = float(depth[valid].min()), float(depth[valid].max())
        img[valid] = (255 * (1 - (depth[valid] - lo) / max(hi - lo, 1e-6)) * 0.85 + 38).astype(np.uint8)
    Image.fromarray(img).save(path)


def save_png(rgb: np.ndarray, path: str | Path) -> None:
    Image.fromarray(rgb).save(path)

"""Offscreen pictures of a scene (set ``MUJOCO_GL=egl`` on a headless machine).

`render_rgb` draws the scene from the fixed camera or from a free viewpoint, optionally with a
point cloud overlaid as small spheres; `depth_to_png` turns a depth image into a grey PNG.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from PIL import Image

from fpte.errors import FpteError
from fpte.scene.scene import CAMERA_NAME, Scene


class RenderError(FpteError):
    """Offscreen rendering is unavailable (no GL context)."""


@dataclass(frozen=True)
class Overlay:
    """Marker geometry drawn over a render (world frame, metres): spheres and line segments."""

    centers: np.ndarray  # [M, 3]
    radii: np.ndarray  # [M]
    rgba: np.ndarray  # [M, 4] in [0, 1]
    segments: np.ndarray | None = None  # [S, 2, 3] start and end points
    segment_rgba: np.ndarray | None = None  # [S, 4]
    segment_width: float = 0.0015

    def __post_init__(self) -> None:
        M = len(self.centers)
        if self.centers.shape != (M, 3) or self.radii.shape != (M,) or self.rgba.shape != (M, 4):
            raise FpteError(
                f"Overlay: centers [M, 3], radii [M], rgba [M, 4] expected, got "
                f"{self.centers.shape}, {self.radii.shape}, {self.rgba.shape}"
            )
        if self.segments is not None:
            S = len(self.segments)
            if (
                self.segments.shape != (S, 2, 3)
                or self.segment_rgba is None
                or self.segment_rgba.shape != (S, 4)
            ):
                raise FpteError("Overlay: segments [S, 2, 3] need segment_rgba [S, 4]")


def _draw_overlay(sc: mujoco.MjvScene, ov: Overlay) -> None:
    for c, r, col in zip(ov.centers, ov.radii, ov.rgba, strict=True):
        if sc.ngeom >= sc.maxgeom:
            return
        mujoco.mjv_initGeom(
            sc.geoms[sc.ngeom],
            mujoco.mjtGeom.mjGEOM_SPHERE,
            np.array([r, 0, 0], dtype=float),
            np.asarray(c, dtype=float),
            np.eye(3).flatten(),
            np.asarray(col, dtype=np.float32),
        )
        sc.ngeom += 1
    if ov.segments is None or ov.segment_rgba is None:
        return
    for (a, b), col in zip(ov.segments, ov.segment_rgba, strict=True):
        if sc.ngeom >= sc.maxgeom:
            return
        g = sc.geoms[sc.ngeom]
        mujoco.mjv_initGeom(
            g,
            mujoco.mjtGeom.mjGEOM_CAPSULE,
            np.zeros(3),
            np.zeros(3),
            np.eye(3).flatten(),
            np.asarray(col, dtype=np.float32),
        )
        mujoco.mjv_connector(
            g, mujoco.mjtGeom.mjGEOM_CAPSULE, ov.segment_width, a.astype(float), b.astype(float)
        )
        sc.ngeom += 1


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
    overlay: Overlay | None = None,
    renderer: mujoco.Renderer | None = None,
) -> np.ndarray:
    """An RGB image [H, W, 3] uint8. ``camera`` names a model camera (e.g. the depth camera);
    None uses a free camera at (distance, azimuth, elevation) = ``view`` around ``lookat``.
    ``overlay`` adds marker spheres and segments; pass a ``renderer`` (see `make_renderer`) to
    draw many frames with one GL context (it is then not closed here)."""
    own = renderer is None
    if renderer is None:
        renderer = make_renderer(scene, width, height)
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
        if overlay is not None:
            _draw_overlay(renderer.scene, overlay)
        return renderer.render().copy()
    finally:
        if own:
            renderer.close()


def make_renderer(scene: Scene, width: int = 640, height: int = 480) -> mujoco.Renderer:
    """An offscreen renderer for ``scene`` (close it when done)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    m = scene.model
    m.vis.global_.offwidth = max(m.vis.global_.offwidth, width)
    m.vis.global_.offheight = max(m.vis.global_.offheight, height)
    try:
        return mujoco.Renderer(m, height=height, width=width, max_geom=20000)
    except Exception as exc:  # GL errors come as several types
        raise RenderError(
            f"offscreen rendering failed ({exc}); set MUJOCO_GL=egl or MUJOCO_GL=osmesa"
        ) from exc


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

"""Scene nodes shared by the views: the scene (table, obstacles, object, cloud), batches of hands
(one batched mesh per hand geom, K instances each, whatever K is) and an animated robot."""

from __future__ import annotations

from typing import Any

import numpy as np

from fpte.grasp.frames import matrix_to_quat_wxyz
from fpte.pipeline.decision_file import BoxDescription, SceneDescription
from fpte.viewer.robot_geometry import RobotGeometry


def _wxyz(R: np.ndarray) -> np.ndarray:
    return matrix_to_quat_wxyz(R, atol=1e-4)


def draw_box(server: Any, name: str, box: BoxDescription, color: tuple[int, int, int]) -> Any:
    c, s = np.cos(box.yaw / 2), np.sin(box.yaw / 2)
    return server.scene.add_box(
        name,
        dimensions=tuple(2 * h for h in box.half_size),
        color=color,
        position=box.center,
        wxyz=(c, 0.0, 0.0, s),
    )


def draw_scene(server: Any, scene: SceneDescription, cloud_world: np.ndarray | None) -> None:
    server.scene.add_grid("/grid", width=3.0, height=3.0, cell_size=0.1, position=(0.5, 0.0, 0.0))
    draw_box(server, "/scene/table", scene.table, (160, 128, 98))
    for i, ob in enumerate(scene.obstacles):
        draw_box(server, f"/scene/obstacle{i}", ob, (102, 140, 178))
    if scene.object_vertices is not None and scene.object_faces is not None:
        server.scene.add_mesh_simple(
            "/scene/object", scene.object_vertices, scene.object_faces, color=(200, 200, 210), opacity=0.6
        )
    if cloud_world is not None and len(cloud_world):
        draw_cloud(server, "/scene/cloud", cloud_world, (30, 30, 30))


def draw_cloud(server: Any, name: str, points: np.ndarray, colors: Any, size: float = 0.004) -> Any:
    return server.scene.add_point_cloud(
        name, np.asarray(points, dtype=np.float32), colors, point_size=size, point_shape="circle"
    )


def draw_hands(
    server: Any,
    name: str,
    geometry: RobotGeometry,
    Ts_world_palm: np.ndarray,
    thetas_hand: np.ndarray,
    colors: np.ndarray,
    opacity: float | None = None,
) -> list[Any]:
    """K hands as one batched mesh per hand geom (instances carry pose and colour), coarse."""
    if len(Ts_world_palm) == 0:
        return []
    poses = geometry.hand_geom_poses(Ts_world_palm, thetas_hand)  # [K, Gh, 4, 4]
    handles = []
    for j, g in enumerate(geometry.hand_geoms):
        mesh = geometry.hand_meshes[int(g)]
        handles.append(
            server.scene.add_batched_meshes_simple(
                f"{name}/geom{int(g)}",
                mesh.vertices.astype(np.float32),
                mesh.faces.astype(np.uint32),
                batched_wxyzs=_wxyz(poses[:, j, :3, :3]),
                batched_positions=poses[:, j, :3, 3],
                batched_colors=np.asarray(colors, dtype=np.uint8),
                opacity=opacity,
                lod="off",
                cast_shadow=False,
                receive_shadow=False,
            )
        )
    return handles


def draw_markers(server: Any, name: str, positions: np.ndarray, colors: np.ndarray, radius: float) -> Any:
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=1, radius=radius)
    k = len(positions)
    return server.scene.add_batched_meshes_simple(
        name,
        np.asarray(ball.vertices, np.float32),
        np.asarray(ball.faces, np.uint32),
        batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (k, 1)),
        batched_positions=np.asarray(positions, dtype=float),
        batched_colors=np.asarray(colors, dtype=np.uint8),
        lod="off",
    )


class RobotNode:
    """The whole robot as one mesh node per geom, posed by `set_q`."""

    def __init__(
        self,
        server: Any,
        name: str,
        geometry: RobotGeometry,
        T_world_base: np.ndarray,
        tint: tuple[int, int, int] | None = None,
        opacity: float | None = None,
    ) -> None:
        self.geometry, self.T_world_base = geometry, np.asarray(T_world_base, dtype=float)
        self.handles = []
        for g in geometry.geoms:
            mesh = geometry.meshes[int(g)]
            rgb = geometry.rgb[int(g)]
            color = rgb if tint is None else tuple((np.array(rgb) + 2 * np.array(tint)) // 3)
            self.handles.append(
                server.scene.add_mesh_simple(
                    f"{name}/geom{int(g)}",
                    mesh.vertices.astype(np.float32),
                    mesh.faces.astype(np.uint32),
                    color=tuple(int(c) for c in color),
                    opacity=opacity,
                )
            )

    def set_q(self, q: np.ndarray) -> None:
        Ts = self.geometry.geom_poses(q, self.T_world_base)
        quats = _wxyz(Ts[:, :3, :3])
        for h, T, wxyz in zip(self.handles, Ts, quats, strict=True):
            h.position = T[:3, 3]
            h.wxyz = wxyz

    def set_visible(self, visible: bool) -> None:
        for h in self.handles:
            h.visible = visible

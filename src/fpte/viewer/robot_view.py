"""`fpte view robot`: the robot from its MJCF geometry, a slider per joint, its collision spheres."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh

from fpte.robot.robot_model import RobotModel
from fpte.viewer.drawing import RobotNode
from fpte.viewer.robot_geometry import RobotGeometry


@dataclass
class RobotView:
    n_joints: int
    n_spheres: int
    sliders: list[Any]
    robot: RobotNode


def show_robot(
    server: Any, robot: RobotModel | None = None, T_world_base: np.ndarray | None = None
) -> RobotView:
    robot = robot or RobotModel.lbr4_allegro()
    T_wb = np.eye(4) if T_world_base is None else np.asarray(T_world_base, dtype=float)
    geo = RobotGeometry(robot)
    server.scene.add_grid("/grid", width=2.0, height=2.0, cell_size=0.1)
    node = RobotNode(server, "/robot", geo, T_wb, opacity=0.45)
    ball = trimesh.creation.icosphere(subdivisions=1, radius=1.0)
    lo, hi = robot.joint_limits
    gui = server.gui
    n_spheres = len(robot.collision_spheres)
    gui.add_markdown(
        f"### {robot.name}\n\n{robot.n_arm} arm + {robot.n_hand} hand joints, "
        f"{len(geo.geoms)} geoms, **{n_spheres} collision spheres**"
    )
    show_spheres = gui.add_checkbox("collision spheres", True)
    home = gui.add_button("home")
    q = robot.q_home.copy()
    sliders: list[Any] = []
    folders = {"arm": gui.add_folder("arm"), "hand": gui.add_folder("hand", expand_by_default=False)}
    for j, name in enumerate(robot.joint_names):
        with folders["arm" if j < robot.n_arm else "hand"]:
            sliders.append(gui.add_slider(name, float(lo[j]), float(hi[j]), 0.01, float(q[j])))
    spheres: dict[str, Any] = {}

    def update(_: Any = None) -> None:
        qv = np.array([float(s.value) for s in sliders])
        node.set_q(qv)
        c, r = geo.sphere_centers(qv, T_wb)
        spheres["node"] = server.scene.add_batched_meshes_simple(
            "/spheres",
            np.asarray(ball.vertices, np.float32),
            np.asarray(ball.faces, np.uint32),
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(c), 1)),
            batched_positions=c,
            batched_scales=r,
            batched_colors=(30, 110, 250),
            opacity=0.6,
            lod="off",
            visible=bool(show_spheres.value),
        )

    def go_home(_: Any) -> None:
        for s, v in zip(sliders, robot.q_home, strict=True):
            s.value = float(v)
        update()

    for s in sliders:
        s.on_update(update)
    show_spheres.on_update(update)
    home.on_click(go_home)
    update()
    server.initial_camera.position = (1.25, -1.05, 1.05)
    server.initial_camera.look_at = (0.3, 0.0, 0.5)
    return RobotView(robot.n_joints, n_spheres, sliders, node)

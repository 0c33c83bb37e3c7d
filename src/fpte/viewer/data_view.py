"""`fpte view data DIR`: browse a grasp dataset by object, label and planner miss; a scene's cloud,
its BPS points and its attempts as hands (at the planned result poses) coloured by label."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fpte.bps import BasisPointSet
from fpte.data.dataset import open_dataset
from fpte.errors import ViewerError
from fpte.grasp.frames import compose, transform_points
from fpte.robot.robot_model import RobotModel
from fpte.viewer import colors
from fpte.viewer.drawing import draw_cloud, draw_hands
from fpte.viewer.robot_geometry import RobotGeometry

LABELS = ("all", "success", "failure")
MISSES = ("all", "reached", "planner missed")
_ATTEMPT_FIELDS = (
    "scene_row",
    "target_T_object_hand",
    "target_theta_pre",
    "result_T_object_hand",
    "result_theta_pre",
    "label",
    "reached",
    "planner_id",
)


@dataclass
class DataView:
    n_scenes: int
    shown: dict[str, int] = field(default_factory=dict)  # hands, scene_row of the shown scene
    gui: dict[str, Any] = field(default_factory=dict)
    select: Any = None  # select(object, label, miss, scene_index): redraw


def attempt_mask(att: dict[str, np.ndarray], label: str, miss: str) -> np.ndarray:
    """[A] bool: attempts that pass the label ('all' / 'success' / 'failure') and planner-miss
    ('all' / 'reached' / 'planner missed') filters."""
    m = np.ones(len(att["label"]), bool)
    if label != "all":
        m &= att["label"] == (label == "success")
    if miss != "all":
        m &= att["reached"] == (miss == "reached")
    return m


def show_data(server: Any, path: str | Path, robot: RobotModel | None = None) -> DataView:
    reader = open_dataset(path)
    if reader.n_scenes == 0 or reader.n_attempts == 0:
        raise ViewerError(
            f"{path}: the dataset holds {reader.n_scenes} scenes and {reader.n_attempts} attempts; "
            "nothing to show (generate some with fpte datagen)"
        )
    robot = robot or RobotModel.lbr4_allegro()
    if reader.meta.n_hand_joints != robot.n_hand:
        raise ViewerError(
            f"{path}: written for {reader.meta.n_hand_joints} hand joints, this robot has {robot.n_hand}"
        )
    geo = RobotGeometry(robot)
    scenes = reader.scenes(["scene_id", "object_id", "T_world_object", "cloud"])
    att = reader.attempts(list(_ATTEMPT_FIELDS))
    basis = BasisPointSet.from_config(reader.meta.bps).points
    objects = ["all", *reader.object_names]
    gui = server.gui
    gui.add_markdown(
        f"### Dataset {Path(path).name}\n\n{reader.n_scenes} scenes, {reader.n_attempts} attempts, "
        f"{len(reader.object_names)} objects, planners: {', '.join(reader.planner_names)}"
    )
    obj = gui.add_dropdown("object", objects, initial_value="all")
    lab = gui.add_dropdown("label", list(LABELS), initial_value="all")
    miss = gui.add_dropdown("planner", list(MISSES), initial_value="all")
    idx = gui.add_slider("scene", 0, max(reader.n_scenes - 1, 1), 1, 0)
    show_targets = gui.add_checkbox("targets (ghosted)", False)
    show_bps = gui.add_checkbox("BPS points", True)
    info = gui.add_markdown("")
    view = DataView(
        reader.n_scenes, gui={"object": obj, "label": lab, "planner": miss, "scene": idx, "info": info}
    )

    def draw(_: Any = None) -> None:
        m_att = attempt_mask(att, str(lab.value), str(miss.value))
        rows = np.unique(att["scene_row"][m_att])
        if obj.value != "all":
            rows = rows[scenes["object_id"][rows] == reader.object_names.index(str(obj.value))]
        server.scene.reset()
        if len(rows) == 0:
            view.shown = {"hands": 0, "scene_row": -1}
            info.content = "**no scene matches these filters** (hands: 0)"
            return
        idx.max = max(len(rows) - 1, 1)
        i = min(int(idx.value), len(rows) - 1)
        r = int(rows[i])
        sel = np.flatnonzero(m_att & (att["scene_row"] == r))
        T_wo = scenes["T_world_object"][r].astype(float)
        cloud = transform_points(T_wo, scenes["cloud"][r].astype(float))
        floor = (T_wo[0, 3], T_wo[1, 3], float(cloud[:, 2].min()))
        server.scene.add_grid("/grid", width=0.6, height=0.6, cell_size=0.05, position=floor)
        draw_cloud(server, "/cloud", cloud, (20, 20, 20))
        if show_bps.value:
            draw_cloud(server, "/bps", transform_points(T_wo, basis), (120, 160, 230), size=0.002)
        lbl = att["label"][sel].astype(bool)
        draw_hands(
            server,
            "/attempts",
            geo,
            compose(T_wo, att["result_T_object_hand"][sel].astype(float)),
            att["result_theta_pre"][sel].astype(float),
            colors.label_colors(lbl),
        )
        if show_targets.value:
            draw_hands(
                server,
                "/targets",
                geo,
                compose(T_wo, att["target_T_object_hand"][sel].astype(float)),
                att["target_theta_pre"][sel].astype(float),
                np.tile(np.array(colors.TARGET_GHOST, np.uint8), (len(sel), 1)),
                opacity=0.2,
            )
        view.shown = {"hands": len(sel), "scene_row": r}
        name = reader.object_names[int(scenes["object_id"][r])]
        info.content = (
            f"scene {int(scenes['scene_id'][r])} ({i + 1} of {len(rows)} matching), object {name}\n\n"
            f"**hands: {len(sel)}** ({int(lbl.sum())} success green, {int((~lbl).sum())} failure red; "
            f"{int((~att['reached'][sel]).sum())} planner missed)"
        )
        server.initial_camera.look_at = tuple(T_wo[:3, 3])
        server.initial_camera.position = tuple(T_wo[:3, 3] + np.array([0.45, -0.45, 0.35]))

    def select(
        object_name: str = "all", label: str = "all", planner: str = "all", scene_index: int = 0
    ) -> None:
        obj.value, lab.value, miss.value, idx.value = object_name, label, planner, scene_index
        draw()

    for h in (obj, lab, miss, idx, show_targets, show_bps):
        h.on_update(draw)
    view.select = select
    draw()
    return view

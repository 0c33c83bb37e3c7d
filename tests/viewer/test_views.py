"""The views on a live viser server (no browser): what they draw and list, and their errors."""

from __future__ import annotations

import socket
from pathlib import Path
from typing import Any

import pytest
from data_records import META, write_dataset
from decisions import write_synthetic
from ports import free_port

from fpte.cli.main import main
from fpte.data import ShardWriter
from fpte.errors import DataError, ViewerError
from fpte.pipeline.decision_file import load_decision_file
from fpte.robot import RobotModel

pytest.importorskip("viser", reason="the viewer extra (viser) is not installed")




def test_decision_view_lists_every_hand(server: Any, robot: RobotModel, tmp_path: Path) -> None:
    from fpte.viewer.decision_view import show_decision

    df = load_decision_file(write_synthetic(tmp_path / "d.npz", robot, 7))
    view = show_decision(server, df, robot)
    view.stop.set()
    assert view.hands == {"fpte": {"targets": 7, "terminal": 7}, "traditional": {"targets": 7, "terminal": 0}}
    assert "Hands (fpte): 7 targets, 7 terminal" in view.gui["hands"].content
    view.gui["shown"].value = "traditional"
    assert "Hands (traditional): 7 targets, 0 terminal" in view.gui["hands"].content
    assert set(view.robots) == {"fpte"}  # traditional chose nothing
    slider = view.gui["time"]
    assert slider.max == len(df.strategies["fpte"].trajectory) - 1  # type: ignore[arg-type]


def test_data_view_filters_by_object_label_and_miss(server: Any, robot: RobotModel, tmp_path: Path) -> None:
    from fpte.viewer.data_view import attempt_mask, show_data

    root = write_dataset(tmp_path / "ds", n_scenes=4, n_attempts=6)
    view = show_data(server, root, robot)
    assert view.n_scenes == 4 and view.shown["hands"] == 6
    from fpte.data.dataset import open_dataset

    att = open_dataset(root).attempts(["label", "reached", "scene_row"])
    view.select("all", "success", "all", 0)
    first = view.shown["scene_row"]
    expected = int((attempt_mask(att, "success", "all") & (att["scene_row"] == first)).sum())
    assert view.shown["hands"] == expected
    assert att["label"][att["scene_row"] == first].any()  # the shown scene has a success
    assert f"**hands: {expected}**" in view.gui["info"].content
    view.select("all", "all", "planner missed", 0)
    r = view.shown["scene_row"]
    assert view.shown["hands"] == int((~att["reached"][att["scene_row"] == r]).sum()) > 0


def test_robot_view_has_a_slider_per_joint(server: Any, robot: RobotModel) -> None:
    from fpte.viewer.robot_view import show_robot

    view = show_robot(server, robot)
    assert len(view.sliders) == robot.n_joints == view.n_joints
    assert view.n_spheres == len(robot.collision_spheres) > 0


def test_empty_dataset_is_a_clear_error(server: Any, robot: RobotModel, tmp_path: Path) -> None:
    from fpte.viewer.data_view import show_data

    with pytest.raises(DataError, match="no shards"):
        show_data(server, tmp_path, robot)
    with ShardWriter(tmp_path / "empty", 0, META):
        pass
    with pytest.raises(ViewerError, match="nothing to show"):
        show_data(server, tmp_path / "empty", robot)


def test_port_in_use_is_a_clear_error() -> None:
    from fpte.viewer.server import start_server

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ViewerError, match="in use"):
            start_server("127.0.0.1", port)


def test_cli_reports_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "x.npz").write_text("nope")
    assert main(["view", "decision", str(tmp_path / "x.npz"), "--port", str(free_port())]) == 2
    assert "not an fpte decision file" in capsys.readouterr().err
    assert main(["view", "data", str(tmp_path), "--port", str(free_port())]) == 2
    assert "no shards" in capsys.readouterr().err
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        assert main(["view", "robot", "--port", str(s.getsockname()[1])]) == 2
    assert "in use" in capsys.readouterr().err

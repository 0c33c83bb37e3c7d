"""The env study: its environments, their scenes, the eval flags for one of them, and the
document's table (success per strategy, the approach's contacts) from known rows."""

from __future__ import annotations

from pathlib import Path

import pytest

from fpte.errors import ConfigError
from fpte.experiments.compare import EpisodeRow
from fpte.experiments.evaluate import Environment, contact_counts
from fpte.experiments.report import ALL_STRATEGIES, ENV_CLUTTER, ENV_SHELVES, ENV_TABLE_HEIGHTS, ReportConfig
from fpte.scene.scene_config import SHELVES


def test_env_study_covers_heights_shelves_and_clutter() -> None:
    cells = ReportConfig(studies=("env",), generators=("heuristic",), planners=("teleport",)).cells()
    envs = [c.environment for c in cells.values()]
    assert sorted({e.table_height for e in envs if e.shelf is None and e.clutter == 1}) == list(
        ENV_TABLE_HEIGHTS
    )
    assert len(ENV_TABLE_HEIGHTS) >= 5 and min(ENV_TABLE_HEIGHTS) <= 0.45 and max(ENV_TABLE_HEIGHTS) >= 0.95
    assert {e.shelf for e in envs if e.shelf} == set(ENV_SHELVES) and len(ENV_SHELVES) >= 2
    assert sorted(e.clutter for e in envs if e.clutter > 1) == list(ENV_CLUTTER) == [2, 3, 4, 5, 6]
    assert all(c.strategies == ALL_STRATEGIES for c in cells.values())


def test_environment_scene_configs() -> None:
    names = ["box_01", "box_05", "bottle_04"]
    shelf = Environment.named(table_height=0.8, shelf="low-deep").scene_config(names, "box_01", 3)
    s = SHELVES["low-deep"]
    assert shelf.table.height == 0.8 and {o.name for o in shelf.obstacles} >= {"shelf_top", "shelf_back"}
    top = next(o for o in shelf.obstacles if o.name == "shelf_top")
    assert top.center[2] == pytest.approx(0.8 + s.board_height + s.board / 2)
    lo, hi = shelf.placement.x_range
    assert s.front_x < lo < hi < s.center_xy[0] + s.depth / 2  # the objects stand inside
    clutter = Environment.named(clutter=6, boxes=2).scene_config(names, "bottle_04", 3)
    assert len(clutter.objects) == 6 and clutter.objects[0].name == "bottle_04"
    assert Environment.named().name == "table 0.60 m"
    assert Environment.named(0.95, "tall", 3).name == "table 0.95 m, shelf tall, clutter 3"
    with pytest.raises(ConfigError, match="unknown shelf"):
        Environment(shelf="bookcase")
    with pytest.raises(ConfigError, match="clutter"):
        Environment(clutter=7)


def test_eval_flags_name_one_environment() -> None:
    from fpte.cli.main import build_parser

    args = build_parser().parse_args(
        [
            "eval",
            "--objects",
            "test",
            "--scenes",
            "2",
            "--table-height",
            "0.9",
            "--shelf",
            "tall",
            "--clutter",
            "3",
        ]
    )
    env = Environment.named(args.table_height, args.shelf, args.clutter, args.boxes)
    assert (env.table_height, env.shelf, env.clutter, env.boxes) == (0.9, "tall", 3, 0)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["eval", "--objects", "test", "--scenes", "2", "--shelf", "bookcase"])


def _row(scene: int, strategy: str, success: bool, **contacts: object) -> EpisodeRow:
    nan = float("nan")
    return EpisodeRow(
        scene, "box_01", 0, strategy, True, success, False, False, 0.9, True, 1, "", nan, nan, "", **contacts
    )  # type: ignore[arg-type]


def test_env_document_table_and_contacts(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from fpte.experiments.report import write_document

    cfg = ReportConfig(scenes_per_cell=2, studies=("env",), generators=("heuristic",), planners=("teleport",))
    episodes: dict[str, list[EpisodeRow]] = {}
    for key in cfg.cells():
        episodes[key] = [
            _row(0, "fpte", True, other_objects_touched=2, table_contact=True),
            _row(1, "fpte", True, target_contact=True),
            _row(0, "traditional", True),
            _row(1, "traditional", False),
            _row(0, "plan-all-reached", False),
            EpisodeRow.failed(1, "box_01", 0, "plan-all-reached", "SceneError: x"),
        ]
    c = contact_counts(episodes[next(iter(episodes))][:2])
    assert c == {
        "target_contacts": 1,
        "other_object_contacts": 1,
        "table_contacts": 1,
        "obstacle_contacts": 0,
    }
    written = write_document(cfg, episodes, tmp_path / "env.md")
    text = (tmp_path / "env.md").read_text()
    assert (tmp_path / "img" / "env" / "env.png") in written
    assert (
        "Command: `fpte experiment report --results RESULTS --scenes-per-cell 2" in text
        and "--studies env" in text
    )
    line = next(ln for ln in text.splitlines() if ln.startswith("| shelf tall |"))
    assert "2/2 (" in line and "1/2 (" in line and "0/2 (" in line
    assert "+50 points" in line and "1 / 1 / 1 / 0 of 2" in line and "SceneError" in line
    n = len(cfg.cells())
    assert f"fpte {2 * n}/{2 * n}" in text and f"touched another object in {n} of {2 * n} executions" in text


def test_env_document_of_a_study_not_finished(tmp_path: Path) -> None:
    """A cell without rows reads as not run (no 'nan'), and the cells short of their scenes are
    named."""
    pytest.importorskip("matplotlib")
    from fpte.experiments.report import write_document

    cfg = ReportConfig(scenes_per_cell=2, studies=("env",), generators=("heuristic",), planners=("teleport",))
    keys = list(cfg.cells())
    full = [_row(s, st, s == 0) for s in (0, 1) for st in ("fpte", "traditional", "plan-all-reached")]
    half = [_row(0, st, True) for st in ("fpte", "traditional", "plan-all-reached")]
    episodes = {keys[0]: full, keys[1]: half}
    write_document(cfg, episodes, tmp_path / "env.md")
    text = (tmp_path / "env.md").read_text()
    assert "nan" not in text
    names = [cfg.cells()[k].environment.name for k in keys]
    last = next(ln for ln in text.splitlines() if ln.startswith(f"| {names[-1]} |"))
    assert last.count("–") >= 5
    short = next(ln for ln in text.splitlines() if ln.startswith("Not yet at 2 scenes"))
    listed = short.split("): ", 1)[1].split(";")[0].split(", ")
    assert listed == names[1:]  # every cell but the full one

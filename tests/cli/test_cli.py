"""The thin CLI: the demo grasps in physics, errors come back as exit code 2 with a message."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fpte.cli.main import main


def test_demo_grasps_the_box(tmp_path: Path) -> None:
    out = tmp_path / "demo.json"
    assert main(["demo", "--no-render", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["success"] is True and not res["diverged"]
    assert res["object_rise_m"] >= 0.10


def test_scene_pictures_and_list(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scene", "--list"]) == 0
    text = capsys.readouterr().out
    assert "train:" in text and "test:" in text and "mug_01" in text
    try:
        code = main(["scene", "--out", str(tmp_path), "--objects", "can_01"])
    except Exception as exc:  # pragma: no cover - no offscreen GL here
        pytest.skip(f"no offscreen rendering: {exc}")
    assert code == 0
    for name in ("scene.png", "scene_with_cloud.png", "camera_depth.png"):
        assert (tmp_path / name).stat().st_size > 1000


def test_bad_input_exits_2_with_a_message(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--object", "no_such_object", "--no-render"]) == 2
    assert "no built-in object" in capsys.readouterr().err


def test_bench_datagen_reports_throughput_beside_the_step_bound(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    args = ["bench", "datagen", "--scenes", "1", "--grasps-per-scene", "2", "--workers", "1"]
    assert main([*args, "--planner", "teleport", "--json", str(out)]) == 0
    (row,) = json.loads(out.read_text())["rows"]
    assert row["attempts"] == 2 and row["steps_per_attempt"] > 0
    assert 0 < row["fraction_of_bound"] < 1  # nothing beats the physics it runs
    assert 0 < row["physics_share_of_scene_time"] < 1
    assert row["mj_step_us_in_attempts"] > 0


def test_bench_decision_config_rejects_bad_values() -> None:
    from fpte.errors import ConfigError
    from fpte.experiments.decision_bench import DecisionBenchConfig

    assert DecisionBenchConfig().proposers == ("cvae", "diffusion", "mdn", "heuristic")
    for kw in ({"ks": ()}, {"ks": (0,)}, {"proposers": ("nope",)}, {"repeat": 0}):
        with pytest.raises(ConfigError):
            DecisionBenchConfig(**kw)  # type: ignore[arg-type]


def test_bench_decision_times_every_stage(tmp_path: Path) -> None:
    out = tmp_path / "decision.json"
    args = ["bench", "decision", "--k", "1,2", "--proposers", "mdn", "--planner", "teleport"]
    assert main([*args, "--sample-k", "8", "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["weights"] == {"mdn": "fresh", "evaluator": "fresh"}
    assert [(r["proposer"], r["k"]) for r in rep["rows"]] == [("mdn", 1), ("mdn", 2)]
    for r in rep["rows"]:
        parts = r["propose_s"] + r["plan_s"] + r["evaluate_s"] + r["choose_s"]
        assert abs(parts - r["decision_s"]) < 1e-9 and min(r["propose_s"], r["plan_s"], r["choose_s"]) >= 0
        assert 0.0 <= r["collision_free_rate"] <= 1.0
    assert rep["sample_ms"]["mdn"] > 0 and rep["evaluate_sample_ms"] > 0

"""The FPTE-vs-traditional comparison: bookkeeping, intervals, CLI (a small run: heuristic
proposals, teleport planner, a small untrained evaluator)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from fpte.cli.main import main
from fpte.errors import ConfigError
from fpte.experiments import CompareConfig, format_summary, run_compare, wilson
from fpte.models import make_model, save_model
from fpte.pipeline import HeuristicProposer
from fpte.robot import RobotModel


def test_wilson_interval() -> None:
    lo, hi = wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    assert all(np.isnan(wilson(0, 0)))


@pytest.fixture(scope="module")
def evaluator_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    return save_model(
        make_model("evaluator", width=16, blocks=1, bps_blocks=1),
        tmp_path_factory.mktemp("m") / "ev.safetensors",
    )


def test_run_compare_bookkeeping(evaluator_file: Path) -> None:
    from fpte.models import load_model

    robot = RobotModel.lbr4_allegro()
    cfg = CompareConfig(objects="box_01,cylinder_01", n_scenes=2, k=6, planner="teleport", max_plans=2)
    rep = run_compare(cfg, HeuristicProposer(robot), load_model(evaluator_file), robot=robot)
    assert not rep.errors and len(rep.rows) == 4
    names = [r.object_name for r in rep.rows]
    assert sorted(names) == ["box_01", "box_01", "cylinder_01", "cylinder_01"] and names[0] == names[1]
    summ = rep.summary()
    for s in ("fpte", "traditional"):
        rows = [r for r in rep.rows if r.strategy == s]
        assert summ[s]["success_rate"] == np.mean([r.success for r in rows])
        assert summ[s]["success_ci95_lo"] <= summ[s]["success_rate"] <= summ[s]["success_ci95_hi"]
    assert all(r.plan_calls == 1 for r in rep.rows if r.strategy == "fpte")
    assert all(1 <= r.plan_calls <= 2 for r in rep.rows if r.strategy == "traditional")
    assert all(r.success <= r.executed for r in rep.rows)
    assert "fpte" in format_summary(summ)
    assert json.loads(rep.to_json())["summary"].keys() == summ.keys()
    with pytest.raises(ConfigError, match="unknown objects"):
        run_compare(CompareConfig(objects="teapot_99", n_scenes=1), HeuristicProposer(robot), None)


def test_cli_compare(evaluator_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "cmp.json"
    argv = [
        "experiment",
        "compare",
        "--generator",
        "heuristic",
        "--evaluator",
        str(evaluator_file),
        "--objects",
        "box_01",
        "--scenes",
        "1",
        "--k",
        "4",
        "--planner",
        "teleport",
        "--quiet",
        "--json",
        str(out),
    ]
    assert main(argv) == 0
    rep = json.loads(out.read_text())
    assert set(rep["summary"]) == {"fpte", "traditional"} and len(rep["rows"]) == 2
    bad = ["experiment", "compare", "--generator", str(evaluator_file), "--evaluator", str(evaluator_file)]
    assert main(bad) == 2  # an evaluator file where a generator belongs: a clear error

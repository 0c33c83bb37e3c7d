"""`fpte experiment report` at tiny scale: cells, resume (nothing rerun), the abstention
curve against hand counts, the document and its figures."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from fpte.errors import ConfigError
from fpte.experiments.compare import EpisodeRow
from fpte.experiments.report import ReportConfig, abstention_curve, load_episodes, run_report, write_document
from fpte.models import make_model, save_model


def _row(scene: int, executed: bool, success: bool, score: float) -> EpisodeRow:
    return EpisodeRow(
        scene, "box_01", 0, "fpte", executed, success, False, False, score, True, 1, "", 0.1, 0.2
    )


def test_abstention_curve_by_hand() -> None:
    rows = [
        _row(0, True, True, 0.9),
        _row(1, True, False, 0.2),
        _row(2, True, True, 0.5),
        _row(3, False, False, 0.0),
    ]
    c = abstention_curve(rows, (0.0, 0.3, 0.95))
    assert [x["coverage"] for x in c] == [0.75, 0.5, 0.0]
    assert [x["success"] for x in c] == [0.5, 0.5, 0.0]
    assert c[0]["success_when_covered"] == pytest.approx(2 / 3) and c[1]["success_when_covered"] == 1.0


def test_cells_follow_the_config() -> None:
    cfg = ReportConfig(scenes_per_cell=2, generators=("a.safetensors", "b"), planners=("teleport", "fabrics"))
    keys = list(cfg.cells())
    assert [k for k in keys if k.startswith("main/")] == [
        "main/a/teleport", "main/a/fabrics", "main/b/teleport", "main/b/fabrics",
    ]  # fmt: skip
    assert [cfg.cells()[k].reach_position_m for k in keys if k.startswith("reach/")] == [
        0.005,
        0.01,
        0.02,
        0.03,
        0.05,
    ]
    assert all(c.n_scenes == 2 for c in cfg.cells().values())
    with pytest.raises(ConfigError, match="unknown studies"):
        ReportConfig(studies=("main", "ablation"))


def test_tiny_report_resumes_and_writes_the_document(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    torch.manual_seed(0)
    ev = save_model(make_model("evaluator", width=16, blocks=1, bps_blocks=1), tmp_path / "ev.safetensors")
    cfg = ReportConfig(scenes_per_cell=1, generators=("heuristic",), planners=("teleport",),
                       evaluator=str(ev), objects="box_01", k=4, studies=("main", "abstain"),
                       oversample=1)  # fmt: skip
    res = tmp_path / "results"
    seen: list[str] = []
    run_report(cfg, res, on_scene=lambda key, rows: seen.append(key))
    assert seen == ["main/heuristic/teleport"]
    lines = (res / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 3 and {json.loads(x)["strategy"] for x in lines} == {
        "fpte",
        "traditional",
        "plan-all-reached",
    }
    again: list[str] = []
    episodes = run_report(cfg, res, on_scene=lambda key, rows: again.append(key))
    assert (
        again == [] and len((res / "episodes.jsonl").read_text().splitlines()) == 3
    )  # resumed: nothing rerun
    assert repr(episodes) == repr(load_episodes(res))  # repr: NaN scores compare equal
    with pytest.raises(ConfigError, match="other settings"):
        run_report(ReportConfig(scenes_per_cell=2, generators=("heuristic",), planners=("teleport",)), res)
    doc = tmp_path / "docs" / "results.md"
    files = write_document(cfg, episodes, doc)
    text = doc.read_text()
    assert "| heuristic | teleport |" in text and "## Abstention" in text
    # the paired comparison with plan-all-reached, from the episodes themselves
    from fpte.experiments.evaluate import mcnemar_exact

    row = next(x for x in text.splitlines() if x.startswith("| heuristic | teleport |"))
    by = {r.strategy: bool(r.success) for r in episodes["main/heuristic/teleport"]}
    a_only = int(by["fpte"] and not by["plan-all-reached"])
    b_only = int(by["plan-all-reached"] and not by["fpte"])
    assert row.count("|") == 8
    assert row.endswith(f"| {a_only} / {b_only}, {mcnemar_exact(a_only, b_only):.3f} |")
    pngs = [f for f in files if f.suffix == ".png"]
    assert {p.name for p in pngs} == {"main.png", "abstain.png"}
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    # a job grows: more scenes per cell run only the new scenes; the document of the smaller
    # count still reads only its own scenes
    more: list[int] = []
    grown = run_report(
        replace(cfg, scenes_per_cell=2), res, on_scene=lambda key, rows: more.append(rows[0].scene)
    )
    assert more == [1] and len((res / "episodes.jsonl").read_text().splitlines()) == 6
    write_document(cfg, grown, doc)
    assert doc.read_text() == text
    # a job grows by appended planners or generators; reordering them changes the reach and
    # env cells' meaning (they use the first of each) and is another job
    from fpte.experiments.report import _check_same_job

    _check_same_job(res, replace(cfg, planners=("teleport", "fabrics")))
    assert json.loads((res / "config.json").read_text())["planners"] == ["teleport", "fabrics"]
    with pytest.raises(ConfigError, match="planners"):
        _check_same_job(res, replace(cfg, planners=("fabrics", "teleport")))
    # a job may run another of its studies later: the stored cells keep their meaning
    _check_same_job(res, replace(cfg, planners=("teleport", "fabrics"), studies=("reach",)))
    assert json.loads((res / "config.json").read_text())["studies"] == ["reach"]
    # the same file name with other weights is another job
    torch.manual_seed(1)
    save_model(make_model("evaluator", width=16, blocks=1, bps_blocks=1), ev)
    with pytest.raises(ConfigError, match="model_digests"):
        run_report(replace(cfg, scenes_per_cell=3), res)


@pytest.mark.slow
def test_cli_report_every_study(tmp_path: Path) -> None:
    """All four studies through the CLI at one scene per cell (about 1.5 min here)."""
    pytest.importorskip("matplotlib")
    from fpte.cli.main import main

    torch.manual_seed(0)
    ev = save_model(make_model("evaluator", width=16, blocks=1, bps_blocks=1), tmp_path / "ev.safetensors")
    doc = tmp_path / "docs" / "results.md"
    argv = ["experiment", "report", "--results", str(tmp_path / "r"), "--scenes-per-cell", "1",
            "--generators", "heuristic", "--planners", "teleport", "--evaluator", str(ev), "--k", "4",
            "--reach-cm", "0.5,5", "--doc", str(doc), "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    text = doc.read_text()
    for head in ("generator x planner", "reach threshold", "Abstention", "Novel environments"):
        assert head in text
    assert text.count("| table ") == 5 and text.count("| shelf ") == 2 and text.count("| clutter ") == 5
    rows = [json.loads(x) for x in (tmp_path / "r" / "episodes.jsonl").read_text().splitlines()]
    assert len(rows) == 3 + 2 * 3 + 12 * 3  # main, reach x 2, env x 12 (every strategy)


def test_a_report_job_from_before_oversampling_keeps_its_meaning(tmp_path: Path) -> None:
    """Report jobs written before `ReportConfig.oversample` existed sampled K proposals (1);
    they resume as that and refuse the new default."""
    from fpte.experiments.report import _check_same_job, _job_identity, job_oversample

    assert job_oversample(tmp_path) == ReportConfig().oversample == 4  # no job yet: the default
    cfg = ReportConfig(scenes_per_cell=1, generators=("heuristic",), planners=("teleport",),
                       objects="box_01", k=4, studies=("main",), oversample=1)  # fmt: skip
    ident = _job_identity(cfg)
    ident.pop("oversample")
    (tmp_path / "config.json").write_text(json.dumps({**ident, "scenes_per_cell": 1}))
    assert job_oversample(tmp_path) == 1
    _check_same_job(tmp_path, cfg)
    with pytest.raises(ConfigError, match="oversample"):
        _check_same_job(tmp_path, replace(cfg, oversample=4))
    assert all(c.oversample == 1 for c in cfg.cells().values())


def test_the_document_reads_abstention_at_the_top_threshold_in_every_main_cell(tmp_path: Path) -> None:
    """Per cell: of FPTE's executed grasps scored >= 0.9, how many succeeded, and the coverage;
    counted from the rows themselves (an unexecuted or low-scored episode is not covered)."""
    pytest.importorskip("matplotlib")
    from fpte.experiments.compare import EpisodeRow

    def row(i: int, score: float, success: bool, executed: bool = True) -> EpisodeRow:
        return EpisodeRow(
            i, "box_01", i, "fpte", executed, success, False, False, score, True, 1, "", 0.1, 0.2
        )

    cfg = ReportConfig(scenes_per_cell=4, generators=("heuristic",), planners=("teleport", "fabrics"),
                       objects="box_01", k=4, studies=("main", "abstain"), oversample=1)  # fmt: skip
    episodes = {
        "main/heuristic/teleport": [
            row(0, 0.95, True),
            row(1, 0.92, False),
            row(2, 0.5, True),
            row(3, 0.99, True),
        ],
        "main/heuristic/fabrics": [
            row(0, 0.95, True),
            row(1, 0.2, False),
            row(2, 0.97, True, False),
            row(3, 0.3, True),
        ],
    }
    doc = tmp_path / "results.md"
    write_document(cfg, episodes, doc)
    text = doc.read_text()
    assert "| heuristic/teleport | 2/3 | 0.75 | 0.667 |" in text
    assert "| heuristic/fabrics | 1/1 | 0.25 | 1.000 |" in text

"""Evaluator sensitivity: the bins partition the attempts and the APs are those of the
evaluator's scores on targets and on results."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parents[1] / "data"))
from data_records import META, write_dataset  # noqa: E402

from fpte.cli.main import main  # noqa: E402
from fpte.data import GraspDataset  # noqa: E402
from fpte.errors import ConfigError  # noqa: E402
from fpte.experiments import evaluator_sensitivity  # noqa: E402
from fpte.models import GraspEvaluator, average_precision, make_model, save_model  # noqa: E402


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("sens"), 10, 20, p_label=0.5)


def test_bins_and_scores(dataset: Path) -> None:
    torch.manual_seed(0)
    ev = make_model("evaluator", n_bps=META.bps.n_points, width=16, blocks=1, bps_blocks=1)
    assert isinstance(ev, GraspEvaluator)
    edges = (0.0, 0.02, 0.04, math.inf)
    rows = evaluator_sensitivity(ev, str(dataset), edges)
    ds = GraspDataset(dataset, grasp="target")
    err = ds.reader.attempts(["position_error"])["position_error"]
    assert sum(r.attempts for r in rows) == len(ds) == len(err)
    y = ds.labels.numpy() > 0.5
    s_tgt = ev.predict(ds.bps[ds.scene_row], ds.grasps).numpy()
    for r in rows:
        m = (err >= r.lo) & ((err < r.hi) | np.isinf(r.hi))
        assert r.attempts == int(m.sum())
        if m.any() and y[m].any():
            assert r.ap_target == pytest.approx(average_precision(s_tgt[m], y[m]))
    with pytest.raises(ConfigError):
        evaluator_sensitivity(ev, str(dataset), (0.02, 0.01))


def test_cli(dataset: Path, tmp_path: Path) -> None:
    torch.manual_seed(0)
    ev = save_model(
        make_model("evaluator", n_bps=META.bps.n_points, width=16, blocks=1, bps_blocks=1),
        tmp_path / "e.safetensors",
    )
    out = tmp_path / "s.json"
    assert (
        main(
            ["experiment", "sensitivity", "--evaluator", str(ev), "--data", str(dataset), "--json", str(out)]
        )
        == 0
    )
    rows = json.loads(out.read_text())["rows"]
    assert len(rows) == 5 and np.isclose(sum(r["attempts"] for r in rows), 200)
    assert (
        main(["experiment", "sensitivity", "--evaluator", str(ev), "--data", str(dataset), "--edges", "a,b"])
        == 2
    )

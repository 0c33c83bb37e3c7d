"""fpte's version and commit, and the version rule for continuing a job another fpte wrote."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

import fpte
from fpte import _version
from fpte.data.generate import JOB_FILE, GenerationConfig, _check_same_job
from fpte.data.replay import job_config
from fpte.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
CFG = GenerationConfig(objects="train", n_scenes=1, grasps_per_scene=2, planner="teleport", seed=3)


def test_the_version_is_the_checkouts_and_the_commit_never_fails() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert fpte.__version__ == _version.package_version() == project["version"]
    commit = _version.git_commit()
    assert commit is None or len(commit.removesuffix("+dirty")) == 40
    assert set(_version.version_stamp()) == set(_version.VERSION_KEYS)


def test_a_job_file_records_the_version_and_resumes_across_commits_only(tmp_path: Path) -> None:
    _check_same_job(tmp_path, CFG)
    d = json.loads((tmp_path / JOB_FILE).read_text())
    assert d["fpte_version"] == fpte.__version__ and "fpte_commit" in d
    assert job_config(tmp_path) == CFG  # the stamp is not a setting
    d["fpte_commit"] = "0" * 40  # another commit of the same version: resumes
    (tmp_path / JOB_FILE).write_text(json.dumps(d))
    _check_same_job(tmp_path, CFG)
    major, minor = (int(x) for x in fpte.__version__.split(".")[:2])
    d["fpte_version"] = f"{major}.{minor + 1}.0"
    (tmp_path / JOB_FILE).write_text(json.dumps(d))
    with pytest.raises(ConfigError, match=f"written by fpte {major}.{minor + 1}.0"):
        _check_same_job(tmp_path, CFG)


def test_a_model_file_records_the_version_and_commit(tmp_path: Path) -> None:
    from fpte.models import make_model
    from fpte.models.weights import model_info, read_header, save_model

    path = save_model(make_model("evaluator", width=16, blocks=1, bps_blocks=1), tmp_path / "m.safetensors")
    header = read_header(path)
    assert header["fpte_version"] == fpte.__version__
    assert header["fpte_commit"] == (_version.git_commit() or "") == model_info(path)["fpte_commit"]

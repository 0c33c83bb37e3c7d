"""`fpte grasp` never writes a command from impossible input and never destroys an input: each
of the issue's bad inputs exits with its gate check's status and leaves no command; `--out`
naming an input or a directory is refused with the input intact; a property test over clouds
the gate must refuse writes 0 commands (the end-to-end grasp on a valid cloud is
test_robot_files.py::test_grasp_from_files)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from gate_helpers import OBSTACLES, bad_clouds, box_cloud, grasp_argv, write_request
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fpte.cli.main import main
from fpte.pipeline.sanity import BY_NAME


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    rc = main(argv)
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("name", list(bad_clouds(box_cloud())))
def test_impossible_clouds_exit_with_their_check_and_write_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    cloud, check = bad_clouds(box_cloud())[name]
    paths = write_request(tmp_path, cloud)
    out = tmp_path / "cmd.json"
    out.write_text('{"approach": "an older command"}')
    rc, err = _run(grasp_argv(paths, str(out)), capsys)
    assert rc == BY_NAME[check].exit_code and not out.exists()
    line = [ln for ln in err.splitlines() if "refused" in ln]
    assert len(line) == 1 and f"{check}:" in line[0] and "nothing written" in line[0]


def test_mirrored_base_and_a_vanishing_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mirrored = json.loads(json.dumps(OBSTACLES))
    mirrored["T_world_base"][2][2] = -1.0
    paths = write_request(tmp_path / "m", box_cloud(), mirrored)
    assert _run(grasp_argv(paths, str(tmp_path / "m.json")), capsys)[0] == 16
    high = json.loads(json.dumps(OBSTACLES))
    high["table"]["height"] = 1e308
    paths = write_request(tmp_path / "h", box_cloud(), high)
    rc, err = _run(grasp_argv(paths, str(tmp_path / "h.json")), capsys)
    assert rc == 18 and "workspace" in err and not (tmp_path / "h.json").exists()
    q = np.zeros(23)
    q[3] = 5.0
    paths = write_request(tmp_path / "q", box_cloud(), q=q)
    assert _run(grasp_argv(paths, str(tmp_path / "q.json")), capsys)[0] == 19


@pytest.mark.parametrize("which", ["cloud", "joints", "obstacles"])
def test_out_naming_an_input_is_refused_and_the_input_kept(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], which: str
) -> None:
    paths = write_request(tmp_path, box_cloud())
    before = Path(paths[which]).read_bytes()
    os.symlink(paths[which], tmp_path / "link")
    for out in (paths[which], str(tmp_path / "." / Path(paths[which]).name), str(tmp_path / "link")):
        rc, err = _run(grasp_argv(paths, out), capsys)
        assert rc == 2 and f"is the --{which} file" in err and len(err.strip().splitlines()) == 1
    assert Path(paths[which]).read_bytes() == before


def test_out_a_directory_and_unwaivable_checks(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    paths = write_request(tmp_path, box_cloud())
    (tmp_path / "d").mkdir()
    rc, err = _run(grasp_argv(paths, str(tmp_path / "d")), capsys)
    assert rc == 2 and "is a directory" in err
    rc, err = _run(grasp_argv(paths, str(tmp_path / "o.json"), waive=["start-joints"]), capsys)
    assert rc == 2 and "cannot be waived" in err


def test_a_waived_check_warns_and_the_next_check_still_refuses(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    paths = write_request(tmp_path, box_cloud() * 1000)
    rc, err = _run(grasp_argv(paths, str(tmp_path / "o.json"), waive=["cloud-extent"]), capsys)
    assert rc == BY_NAME["cloud-reach"].exit_code
    assert "fpte grasp: warning: gate check 'cloud-extent' waived: the cloud is" in err


def test_k_bounded_up_front(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    paths = write_request(tmp_path, box_cloud())
    with pytest.raises(SystemExit) as e:
        main(grasp_argv(paths, str(tmp_path / "o.json"), k="100000"))
    assert e.value.code == 2 and "must be in 1..1,024, got 100,000" in capsys.readouterr().err


@st.composite
def _refused_cloud(draw: st.DrawFn) -> np.ndarray:
    cloud = box_cloud(draw(st.integers(12, 200)), seed=draw(st.integers(0, 100)))
    kind = draw(st.sampled_from(["units", "far", "below", "line", "int"]))
    if kind == "units":
        return cloud * draw(st.floats(30, 3000))
    if kind == "far":
        return cloud + np.array([draw(st.floats(2.0, 100.0)), draw(st.floats(-3, 3)), 0.0])
    if kind == "below":
        return cloud - np.array([0, 0, draw(st.floats(0.15, 0.5))])
    if kind == "line":
        return cloud.mean(axis=0) + np.linspace(0, draw(st.floats(0.01, 0.5)), len(cloud))[:, None] * [
            0,
            1,
            0,
        ]
    return np.round(cloud * 1000).astype(np.int64)


def _no_command(tmp_path: Path, cloud: np.ndarray) -> None:
    import contextlib
    import io

    d = tmp_path / f"c{abs(hash(cloud.tobytes())) % 10**9}"
    paths = write_request(d, cloud)
    out = d / "cmd.json"
    with contextlib.redirect_stderr(io.StringIO()):
        rc = main(grasp_argv(paths, str(out)))
    assert rc in {c.exit_code for c in BY_NAME.values()} and not out.exists()


@settings(max_examples=15, deadline=None, suppress_health_check=list(HealthCheck))
@given(cloud=_refused_cloud())
def test_property_no_command_from_a_cloud_the_gate_must_refuse(tmp_path: Path, cloud: np.ndarray) -> None:
    _no_command(tmp_path, cloud)


@pytest.mark.slow
@settings(max_examples=1000, deadline=None, suppress_health_check=list(HealthCheck))
@given(cloud=_refused_cloud())
def test_property_no_command_slow(tmp_path: Path, cloud: np.ndarray) -> None:
    _no_command(tmp_path, cloud)

"""`fpte grasp --refine-table`: the clouds levelled against the table of the scene cloud before
planning; what it needs, and what it does where it cannot fit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gate_helpers import TABLE_Z, box_cloud, grasp_argv, write_request
from scipy.spatial.transform import Rotation

from fpte.cli.grasp import _refine_table
from fpte.cli.main import main
from fpte.errors import ConfigError

CAMERA = np.array([1.3, 0.0, 1.4])


def _table_points(n: int = 3000, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = rng.uniform([0.35, -0.35], [0.95, 0.35], (n, 2))
    keep = np.abs(xy - [0.62, 0.0]).max(axis=1) > 0.035  # not under the box
    return np.column_stack([xy[keep], np.full(keep.sum(), TABLE_Z) + rng.normal(0, 0.0005, keep.sum())])


def _miscalibrated(points: np.ndarray) -> np.ndarray:
    """``points`` as a camera with a 1.2 degree tilt error and 4 mm of height error puts them."""
    R = Rotation.from_rotvec(np.radians([0.0, 1.2, 0.3])).as_matrix()
    return (points - CAMERA) @ R.T + CAMERA + np.array([0.0, 0.0, 0.004])


def test_the_clouds_are_levelled_back() -> None:
    box, table = box_cloud(), _table_points()
    seen_box, seen_table = _miscalibrated(box), _miscalibrated(table)
    assert np.abs(seen_box - box).mean(axis=0)[2] > 0.003
    fixed_box, fixed_table = _refine_table(seen_box, seen_table, TABLE_Z, "1.3,0,1.4")
    assert np.abs(fixed_table[:, 2] - TABLE_Z).max() < 0.003  # the noise's, not a tilt's
    # what stays is the turn about the vertical the table cannot show (0.3 degrees here)
    err = np.linalg.norm((fixed_box - box).mean(axis=0))
    assert (
        err < 0.5 * np.linalg.norm((seen_box - box).mean(axis=0))
        and abs((fixed_box - box).mean(axis=0)[2]) < 5e-4
    )


def test_it_needs_a_scene_a_camera_and_a_table(capsys: pytest.CaptureFixture[str]) -> None:
    box = box_cloud()
    for rest, z, cam, flag in (
        (None, TABLE_Z, "1.3,0,1.4", "--scene-cloud"),
        (_table_points(), TABLE_Z, None, "--camera-pos"),
        (_table_points(), None, "1.3,0,1.4", "a table in --obstacles"),
    ):
        with pytest.raises(ConfigError, match=flag):
            _refine_table(box, rest, z, cam)
    # a scene cloud with no table near the object: a warning, and the clouds as given
    far = _table_points() + np.array([0.0, 0.0, 0.3])
    out, rest = _refine_table(box, far, TABLE_Z, "1.3,0,1.4")
    np.testing.assert_array_equal(out, box)
    np.testing.assert_array_equal(rest, far)
    assert "left the clouds as given" in capsys.readouterr().err


def test_fpte_grasp_plans_from_the_levelled_clouds(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    box, table = box_cloud(), _table_points()
    paths = write_request(tmp_path, _miscalibrated(box))
    np.save(tmp_path / "scene.npy", _miscalibrated(table))
    out = tmp_path / "cmd.json"
    argv = grasp_argv(
        paths, str(out), **{"scene-cloud": str(tmp_path / "scene.npy"), "camera-pos": "1.3,0,1.4"}
    )
    assert main([*argv, "--refine-table"]) == 0 and out.exists()
    said = capsys.readouterr().out
    assert "levelled the clouds against the table: tilt 1.2" in said
    no_cam = grasp_argv(paths, str(tmp_path / "x.json"), **{"scene-cloud": str(tmp_path / "scene.npy")})
    assert main([*no_cam, "--refine-table"]) == 2 and not (tmp_path / "x.json").exists()
    assert "--refine-table needs --camera-pos" in capsys.readouterr().err

"""A user's mesh stands on the table: kept as given when it stands, else turned onto a stable
face; a capsule saved standing on its round end is refused as given and placed at rest once
turned, in physics."""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import trimesh

from fpte.data.generate import GenerationConfig, config_from_json
from fpte.errors import ConfigError, SceneError
from fpte.experiments.evaluate import EvalConfig
from fpte.scene.objects import load_mesh_directory, load_mesh_object
from fpte.scene.objects import mesh_import as MI
from fpte.scene.objects.rest_pose import rest_rotation, tip_angle_deg
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(MI.CACHE_ENV, str(tmp_path / "cache"))


def _capsule(noise: float = 0.0) -> trimesh.Trimesh:
    """Along z, standing on a round end; ``noise`` (m) jitters the vertices as a scan would."""
    m = trimesh.creation.capsule(radius=0.025, height=0.09, count=[16, 16])
    m.vertices = m.vertices + np.random.default_rng(0).normal(0.0, noise, m.vertices.shape)
    return m


def test_tip_angle_of_a_box_and_a_point() -> None:
    box = trimesh.creation.box((0.04, 0.06, 0.2))
    # the nearest edge is 2 cm from the centre of mass, which is 10 cm up
    assert tip_angle_deg(box.vertices, box.center_mass) == pytest.approx(math.degrees(math.atan2(0.02, 0.1)))
    cap = _capsule()
    assert tip_angle_deg(cap.convex_hull.vertices, cap.center_mass) < 8.0  # less than the default reserve
    # centre of mass outside the footprint: it does not stand
    assert tip_angle_deg(box.vertices, box.center_mass + [0.05, 0.0, 0.0]) == 0.0


def test_rest_rotation_modes() -> None:
    box = trimesh.creation.box((0.04, 0.06, 0.2))
    hull = box.convex_hull
    np.testing.assert_allclose(rest_rotation(hull, box.center_mass, "auto"), np.eye(3))  # stands
    R = rest_rotation(hull, box.center_mass, "stable")  # the largest reserve: flat on 6 x 20 cm
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
    assert abs((R @ [0.0, 0.0, 1.0])[2]) < 1e-6  # the long axis now lies in the table plane
    assert abs((R @ [1.0, 0.0, 0.0])[2]) == pytest.approx(1.0, abs=1e-6)  # the 4 cm side is up
    cap = _capsule()
    R = rest_rotation(cap.convex_hull, cap.center_mass, "auto")
    assert abs((R @ [0.0, 0.0, 1.0])[2]) < 0.05  # the capsule lies down
    np.testing.assert_allclose(rest_rotation(cap.convex_hull, cap.center_mass, "as_given"), np.eye(3))
    with pytest.raises(ConfigError, match="rest_pose"):
        rest_rotation(hull, box.center_mass, "upright")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="rest_pose"):
        load_mesh_object(Path("unused.obj"), rest_pose="upright")  # type: ignore[arg-type]


@pytest.mark.parametrize("watertight", [True, False])
def test_capsule_is_placed_at_rest_once_turned(tmp_path: Path, watertight: bool) -> None:
    m = _capsule(noise=0.0005)
    if not watertight:  # drop a few faces, as a scan with holes would
        keep = np.ones(len(m.faces), bool)
        keep[:: max(1, len(m.faces) // 8)] = False
        m = trimesh.Trimesh(m.vertices, m.faces[keep], process=False)
        assert not m.is_watertight
    m.export(tmp_path / "capsule.stl")
    with pytest.warns(UserWarning) if not watertight else _nothing():
        given = load_mesh_directory(tmp_path, rest_pose="as_given")
    with pytest.warns(UserWarning) if not watertight else _nothing():
        turned = load_mesh_directory(tmp_path)
    cfg = SceneConfig(objects=(ObjectPlacement("capsule"),), seed=3)
    with pytest.raises(SceneError, match="not at rest"):
        build_scene(cfg, user_objects=given)
    scene = build_scene(cfg, user_objects=turned)
    assert scene.rest_tilt_deg[0] < 10.0 and scene.rest_drift[0] < 0.015
    # the same object, turned: 9 cm long and 5 cm wide, so 5 cm tall on the table
    ext = turned["capsule"].extents()
    assert ext[2] == pytest.approx(0.05, abs=0.003) and ext.max() == pytest.approx(0.14, abs=0.003)


class _nothing:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> None:
        return None


def test_configs_carry_the_rest_pose() -> None:
    assert GenerationConfig().mesh_rest_pose == "auto"
    from fpte._version import version_stamp

    job = json.loads(json.dumps({**asdict(GenerationConfig(mesh_rest_pose="as_given")), **version_stamp()}))
    del job["n_scenes"]
    assert config_from_json(job).mesh_rest_pose == "as_given"  # the job file's choice
    with pytest.raises(ConfigError, match="mesh_rest_pose"):
        GenerationConfig(mesh_rest_pose="sideways").validate()
    with pytest.raises(ConfigError, match="mesh_rest_pose"):
        EvalConfig(mesh_rest_pose="sideways")

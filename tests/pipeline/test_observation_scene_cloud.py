"""The real robot's scene cloud: its file format (round trip, bad inputs) and what the
observation makes of it (the table height read off it, the other objects as obstacles)."""

from __future__ import annotations

import numpy as np
import pytest

from fpte.bps import BasisPointSet, BpsConfig
from fpte.errors import DataError, FpteError, PerceptionError, ShapeError
from fpte.pipeline.observation import TABLE_BAND, estimate_table_z, observation_from_cloud, planning_world
from fpte.pipeline.scene_cloud import SceneCloud, read_scene_cloud, write_scene_cloud
from fpte.planning.world_model import WorldModel

TABLE_Z = 0.731


def _scene(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A labelled scene: a table top (-1), the target box (0), a neighbour box (1)."""
    table = np.column_stack(
        [rng.uniform(0.3, 1.0, 3000), rng.uniform(-0.4, 0.4, 3000), np.full(3000, TABLE_Z)]
    )
    table[:, 2] += rng.normal(0, 0.001, len(table))
    target = rng.uniform([0.55, -0.04, TABLE_Z], [0.61, 0.04, TABLE_Z + 0.12], (800, 3))
    other = rng.uniform([0.55, 0.15, TABLE_Z], [0.63, 0.23, TABLE_Z + 0.2], (600, 3))
    pts = np.concatenate([table, target, other])
    labels = np.concatenate([np.full(len(table), -1), np.zeros(len(target)), np.ones(len(other))]).astype(int)
    return pts, labels


@pytest.mark.parametrize("ext", [".npz", ".npy"])
@pytest.mark.parametrize("labelled", [True, False])
def test_scene_cloud_round_trip(tmp_path, ext: str, labelled: bool) -> None:
    pts, labels = _scene(np.random.default_rng(0))
    f = write_scene_cloud(tmp_path / f"scene{ext}", pts, labels if labelled else None)
    back = read_scene_cloud(f)
    np.testing.assert_array_equal(back.points_world, pts)
    if labelled:
        assert back.labels is not None
        np.testing.assert_array_equal(back.labels, labels)
        np.testing.assert_array_equal(back.target(), pts[labels == 0])
        np.testing.assert_array_equal(back.rest(), pts[labels != 0])
    else:
        assert back.labels is None
        np.testing.assert_array_equal(back.rest(), pts)
        with pytest.raises(PerceptionError, match="no labels"):
            back.target()


def test_scene_cloud_drops_non_finite_rows_with_their_labels(tmp_path) -> None:
    pts = np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0], [1.0, 1.0, 1.0]])
    back = read_scene_cloud(write_scene_cloud(tmp_path / "s.npz", pts, [0, 1, 2]))
    np.testing.assert_array_equal(back.points_world, pts[[0, 2]])
    assert back.labels is not None and back.labels.tolist() == [0, 2]


def test_scene_cloud_bad_inputs(tmp_path) -> None:
    with pytest.raises(DataError, match="does not exist"):
        read_scene_cloud(tmp_path / "missing.npz")
    (tmp_path / "s.txt").write_text("1 2 3\n")
    with pytest.raises(DataError, match="unsupported extension"):
        read_scene_cloud(tmp_path / "s.txt")
    np.savez(tmp_path / "nopoints.npz", xyz=np.zeros((5, 3)))
    with pytest.raises(DataError, match="needs 'points'"):
        read_scene_cloud(tmp_path / "nopoints.npz")
    np.savez(tmp_path / "extra.npz", points=np.zeros((5, 3)), colors=np.zeros((5, 3)))
    with pytest.raises(DataError, match="needs 'points'"):
        read_scene_cloud(tmp_path / "extra.npz")
    np.save(tmp_path / "wide.npy", np.zeros((5, 6)))
    with pytest.raises(ShapeError, match=r"\[M, 3\] or \[M, 4\]"):
        read_scene_cloud(tmp_path / "wide.npy")
    np.savez(tmp_path / "short.npz", points=np.zeros((5, 3)), labels=np.zeros(4, int))
    with pytest.raises(ShapeError, match="one per point"):
        read_scene_cloud(tmp_path / "short.npz")
    np.save(tmp_path / "frac.npy", np.column_stack([np.zeros((3, 3)), [0.0, 0.5, 1.0]]))
    with pytest.raises(DataError, match="fractional"):
        read_scene_cloud(tmp_path / "frac.npy")
    np.savez(tmp_path / "neg.npz", points=np.zeros((3, 3)), labels=np.array([0, -2, 1]))
    with pytest.raises(DataError, match=">= -1"):
        read_scene_cloud(tmp_path / "neg.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip file")
    with pytest.raises(DataError, match="cannot read"):
        read_scene_cloud(tmp_path / "bad.npz")
    with pytest.raises(PerceptionError, match="no point labelled 0"):
        SceneCloud.create(np.zeros((3, 3)), [1, 1, -1]).target()
    with pytest.raises(DataError, match="write .npz or .npy"):
        write_scene_cloud(tmp_path / "s.ply", np.zeros((3, 3)))
    with pytest.raises(FpteError):  # one error hierarchy for every bad input
        SceneCloud.create(np.zeros((3, 2)))


def test_table_height_and_obstacles_read_off_the_scene_cloud() -> None:
    pts, labels = _scene(np.random.default_rng(1))
    sc = SceneCloud.create(pts, labels)
    basis = BasisPointSet.from_config(BpsConfig())
    obs = observation_from_cloud(sc.target(), basis, scene_points_world=sc.rest())
    assert obs.table_z is not None and abs(obs.table_z - TABLE_Z) < 0.002
    # the obstacle cloud is the neighbour: no table point, no target point
    o = obs.obstacle_points_world
    assert len(o) > 0.9 * (labels == 1).sum() * (1 - 0.03)
    assert o[:, 2].min() > TABLE_Z + TABLE_BAND - 1e-9 and o[:, 1].min() > 0.14
    # a given table height wins, and without a scene cloud the target's lowest point is used
    assert observation_from_cloud(sc.target(), basis, table_z=0.7).table_z == 0.7
    assert estimate_table_z(sc.target()) == pytest.approx(sc.target()[:, 2].min())
    # both clouds become spheres on the same voxel grid, the neighbour's counted apart
    world = planning_world(obs, WorldModel.from_boxes([[0.65, 0, TABLE_Z - 0.02]], [[0.4, 0.5, 0.02]]))
    assert 0 < world.n_obstacle_spheres < world.n_object_spheres
    assert world.object_spheres_centers[-world.n_obstacle_spheres :, 1].min() > 0.14

"""The planner's fill of the target's unseen side: points pushed back along the camera's rays,
what they cover of a sphere's hidden half, the table cut, bad input, and the world it builds."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from fpte.bps import BasisPointSet, BpsConfig
from fpte.errors import ConfigError, ShapeError
from fpte.pipeline import observation_from_cloud
from fpte.pipeline.observation import occluded_fill, planning_world
from fpte.planning.world_model import WorldModel

CAMERA = np.array([1.0, 0.0, 0.5])
CENTRE = np.array([0.6, 0.0, 0.66])
RADIUS = 0.05


def _sphere(n: int = 4000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(seen, hidden) surface points of a 5 cm sphere: seen where the surface faces the camera."""
    v = np.random.default_rng(seed).normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    p = CENTRE + RADIUS * v
    facing = np.einsum("ij,ij->i", v, CAMERA - p) > 0
    return p[facing], p[~facing]


def test_fill_points_lie_on_the_rays_behind_each_seen_point() -> None:
    seen, _ = _sphere(200)
    fill = occluded_fill(seen, CAMERA, depth=0.03, step=0.01)
    assert fill.shape == (3 * len(seen), 3)
    back = fill.reshape(len(seen), 3, 3)
    for k in range(3):
        d = back[:, k] - seen
        np.testing.assert_allclose(np.linalg.norm(d, axis=1), 0.01 * (k + 1), atol=1e-12)
        ray = (seen - CAMERA) / np.linalg.norm(seen - CAMERA, axis=1, keepdims=True)
        np.testing.assert_allclose(d / np.linalg.norm(d, axis=1, keepdims=True), ray, atol=1e-12)


def test_a_deep_fill_covers_the_hidden_half_and_none_leaves_it_open() -> None:
    """Every hidden surface point of the sphere is within 1.2 cm of the seen cloud and its
    fill 10 cm deep; without the fill some are a diameter away from anything seen."""
    seen, hidden = _sphere()
    far_bare = cKDTree(seen).query(hidden)[0].max()
    filled = np.concatenate([seen, occluded_fill(seen, CAMERA, depth=2 * RADIUS, step=0.005)])
    far_filled = cKDTree(filled).query(hidden)[0].max()
    assert far_bare > 1.3 * RADIUS  # the back pole is r sqrt(2) from the limb
    assert far_filled < 0.012


def test_the_table_cuts_the_fill() -> None:
    seen, _ = _sphere(500)
    table_z = CENTRE[2] - 0.02
    fill = occluded_fill(seen, CAMERA, depth=0.1, table_z=table_z)
    assert len(fill) and fill[:, 2].min() > table_z
    assert len(fill) < len(occluded_fill(seen, CAMERA, depth=0.1))


def test_zero_depth_and_bad_input() -> None:
    seen, _ = _sphere(100)
    assert occluded_fill(seen, CAMERA, depth=0.0).shape == (0, 3)
    assert occluded_fill(seen, CAMERA, depth=0.009, step=0.01).shape == (0, 3)
    for depth, step in ((-0.01, 0.01), (float("nan"), 0.01), (0.03, 0.0), (0.03, float("inf"))):
        with pytest.raises(ConfigError, match="occluded_fill"):
            occluded_fill(seen, CAMERA, depth=depth, step=step)
    with pytest.raises(ShapeError):
        occluded_fill(seen[:, :2], CAMERA, depth=0.03)
    with pytest.raises(ShapeError):
        occluded_fill(seen, CAMERA[:2], depth=0.03)


def test_planning_world_fills_only_where_the_camera_is_known() -> None:
    seen, hidden = _sphere()
    basis = BasisPointSet.from_config(BpsConfig(n_points=256))
    static = WorldModel.from_boxes([[0.6, 0.0, 0.58]], [[0.4, 0.4, 0.02]])  # a table under it
    with_cam = observation_from_cloud(seen, basis, table_z=0.6, camera_pos_world=CAMERA)
    without = observation_from_cloud(seen, basis, table_z=0.6)
    assert without.camera_pos_world is None
    np.testing.assert_array_equal(with_cam.camera_pos_world, CAMERA)
    bare = planning_world(with_cam, static, occluded_depth=0.0)
    deep = planning_world(with_cam, static, occluded_depth=0.08)
    blind = planning_world(without, static, occluded_depth=0.08)
    assert len(deep.object_spheres_centers) > len(bare.object_spheres_centers)
    assert len(blind.object_spheres_centers) == len(bare.object_spheres_centers)

    def gap(w: WorldModel) -> float:  # farthest hidden point from the world's object spheres
        d = np.linalg.norm(hidden[:, None] - w.object_spheres_centers[None], axis=-1)
        return float((d - w.object_spheres_radii[None]).min(axis=1).max())

    assert gap(bare) > RADIUS and gap(deep) < 0.015  # 1 cm voxels of 1 cm spheres

"""Properties of the point-cloud helpers."""

from __future__ import annotations

import numpy as np
import pytest

from fpte.errors import ConfigError, NonFiniteError, PerceptionError, ShapeError
from fpte.scene.pointcloud import (
    add_depth_noise,
    drop_invalid,
    object_frame_from_cloud,
    resample_cloud,
    validate_cloud,
)


def test_resample_without_replacement_when_enough_points() -> None:
    rng = np.random.default_rng(0)
    pts = np.arange(30, dtype=float).reshape(10, 3)
    out = resample_cloud(pts, 6, rng)
    assert out.shape == (6, 3)
    rows = {tuple(r) for r in out}
    assert len(rows) == 6  # no repeats
    assert rows <= {tuple(r) for r in pts}
    assert {tuple(r) for r in resample_cloud(pts, 10, rng)} == {tuple(r) for r in pts}


def test_resample_with_replacement_when_too_few() -> None:
    rng = np.random.default_rng(1)
    pts = np.arange(9, dtype=float).reshape(3, 3)
    out = resample_cloud(pts, 50, rng)
    assert out.shape == (50, 3)
    assert {tuple(r) for r in out} <= {tuple(r) for r in pts}
    # Same seed -> same sample.
    np.testing.assert_array_equal(
        resample_cloud(pts, 50, np.random.default_rng(7)),
        resample_cloud(pts, 50, np.random.default_rng(7)),
    )


def test_resample_errors() -> None:
    rng = np.random.default_rng(2)
    with pytest.raises(PerceptionError, match="empty"):
        resample_cloud(np.zeros((0, 3)), 5, rng)
    with pytest.raises(ConfigError):
        resample_cloud(np.zeros((4, 3)), 0, rng)
    with pytest.raises(NonFiniteError):
        resample_cloud(np.full((4, 3), np.nan), 2, rng)
    with pytest.raises(ShapeError):
        resample_cloud(np.zeros((4, 2)), 2, rng)


def test_depth_noise_moves_points_along_rays_only() -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.5, 0.5, (2000, 3)) + [0.0, 0.0, 1.0]
    noisy = add_depth_noise(pts, 0.01, np.random.default_rng(4))
    assert noisy.shape == pts.shape
    r, r_noisy = np.linalg.norm(pts, axis=1), np.linalg.norm(noisy, axis=1)
    dirs, dirs_noisy = pts / r[:, None], noisy / r_noisy[:, None]
    np.testing.assert_allclose(dirs_noisy, dirs, atol=1e-12)
    dr = r_noisy - r
    assert abs(np.std(dr) - 0.01) < 0.001
    assert abs(np.mean(dr)) < 0.001
    np.testing.assert_array_equal(add_depth_noise(pts, 0.0, rng), pts)
    # A point at the camera centre stays there.
    np.testing.assert_array_equal(add_depth_noise(np.zeros((1, 3)), 0.1, rng), np.zeros((1, 3)))
    with pytest.raises(ConfigError, match="sigma"):
        add_depth_noise(pts, -0.1, rng)


def test_drop_invalid_and_validate() -> None:
    pts = np.array([[0.0, 0.0, 0.0], [np.nan, 1.0, 1.0], [1.0, np.inf, 0.0], [1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(drop_invalid(pts), pts[[0, 3]])
    assert drop_invalid(np.full((3, 3), np.nan)).shape == (0, 3)
    assert validate_cloud(pts).shape == (4, 3)  # NaN rows kept, but at least one finite
    with pytest.raises(PerceptionError, match="empty"):
        validate_cloud(np.zeros((0, 3)), "cam0")
    with pytest.raises(PerceptionError, match="cam0.*NaN"):
        validate_cloud(np.full((5, 3), np.nan), "cam0")
    with pytest.raises(ShapeError):
        validate_cloud(np.zeros((5, 4)))


def test_object_frame_centroid_z_up() -> None:
    rng = np.random.default_rng(5)
    pts = rng.standard_normal((100, 3)) * 0.05 + [0.3, -0.2, 0.8]
    pts_nan = np.concatenate([pts, np.full((4, 3), np.nan)])
    T = object_frame_from_cloud(pts_nan)
    np.testing.assert_allclose(T[:3, 3], pts.mean(axis=0), atol=1e-12)
    np.testing.assert_array_equal(T[:3, :3], np.eye(3))
    np.testing.assert_array_equal(T[3], [0.0, 0.0, 0.0, 1.0])
    # Object frame: cloud centred at the origin.
    local = pts - T[:3, 3]
    np.testing.assert_allclose(local.mean(axis=0), 0.0, atol=1e-12)
    with pytest.raises(PerceptionError):
        object_frame_from_cloud(np.full((3, 3), np.nan))
    with pytest.raises(PerceptionError):
        object_frame_from_cloud(np.zeros((0, 3)))


def test_statistical_outliers_are_removed_and_the_surface_kept() -> None:
    from fpte.scene.pointcloud import inlier_mask, remove_outliers

    rng = np.random.default_rng(0)
    plane = np.c_[rng.uniform(0, 0.1, size=(2000, 2)), np.zeros(2000)]
    far = rng.uniform(0, 0.1, size=(20, 3)) + np.array([0.0, 0.0, 0.05])
    keep = inlier_mask(np.vstack([plane, far]))
    assert not keep[2000:].any() and keep[:2000].mean() > 0.95
    assert remove_outliers(np.vstack([plane, far])).shape == (int(keep.sum()), 3)
    assert inlier_mask(plane[:5]).all()  # too few points to judge
    with pytest.raises(ConfigError):
        inlier_mask(plane, k=0)

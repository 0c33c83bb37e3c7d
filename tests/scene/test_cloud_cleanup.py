"""The robot's cleanup of a segmented cloud: outlier removal, then Euclidean clustering."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.spatial.distance import pdist

from fpte.errors import ConfigError
from fpte.scene.pointcloud import cleanup_mask, cluster_mask

SPACING = 0.003  # m, a 320 x 240 camera's pixel footprint at 0.8 m


def _patch(lo: tuple[float, float], size: tuple[float, float], z: float) -> np.ndarray:
    """A flat grid of points (a visible face) at depth z, SPACING apart."""
    xs = np.arange(lo[0], lo[0] + size[0], SPACING)
    ys = np.arange(lo[1], lo[1] + size[1], SPACING)
    x, y = np.meshgrid(xs, ys)
    return np.c_[x.ravel(), y.ravel(), np.full(x.size, z)]


def _flying_streak(rng: np.random.Generator, edge_x: float, n: int, near: float, far: float) -> np.ndarray:
    """Flying pixels along an object's edge: each pixel of the edge column gets a depth drawn
    between the object's and the background's (the mixed-pixel effect)."""
    y = np.arange(n) * SPACING
    z = rng.uniform(near, far, size=n)
    return np.c_[np.full(n, edge_x) * z / near, y * z / near, z]


def _leaked_far_patch(edge_x: float, n: int, near: float, far: float) -> np.ndarray:
    """Background pixels the mask leaked at the object's edge (2 x n pixels), seen at ``far``."""
    u, v = np.meshgrid(np.arange(2), np.arange(n))
    x = (edge_x + SPACING * (1 + u.ravel())) * far / near
    return np.c_[x, v.ravel() * SPACING * far / near, np.full(u.size, far)]


def test_a_streak_of_flying_pixels_is_cleaned_to_the_objects_extent() -> None:
    """The refused cloud of an evaluation scene, in miniature: an object's face, the flying pixels
    of its edge spread towards a background 1.9 m behind it, and a leaked patch of that
    background (dense enough there for the outlier removal to keep it)."""
    rng = np.random.default_rng(0)
    obj = _patch((0.0, 0.0), (0.05, 0.2), 0.8)
    cloud = np.vstack([obj, _flying_streak(rng, 0.05, 30, 0.8, 2.7), _leaked_far_patch(0.05, 6, 0.8, 2.7)])
    from fpte.scene.pointcloud import inlier_mask

    assert pdist(cloud[inlier_mask(cloud)]).max() > 1.5  # the outlier removal alone: 1.9 m across
    keep = cleanup_mask(cloud, min_points=16)
    assert pdist(cloud[keep]).max() <= float(np.linalg.norm([0.05, 0.2])) + 0.02
    assert keep[: len(obj)].mean() > 0.97  # the object itself is kept


def test_a_two_part_object_keeps_both_parts() -> None:
    """A body and a handle the view shows apart (3 cm gap): both survive, the streak does not."""
    rng = np.random.default_rng(1)
    body = _patch((0.0, 0.0), (0.06, 0.08), 0.8)
    handle = _patch((0.09, 0.01), (0.03, 0.06), 0.8)
    assert 0.2 < len(handle) / len(body) < 0.5
    streak = _flying_streak(rng, 0.06, 25, 0.8, 2.5)
    cloud = np.vstack([body, handle, streak])
    keep = cluster_mask(cloud, radius=0.01, keep_share=0.2)
    nb, nh = len(body), len(handle)
    assert keep[:nb].all() and keep[nb : nb + nh].all()
    assert keep[nb + nh :].mean() < 0.3
    assert pdist(cloud[keep]).max() < 0.2


def test_min_points_tops_up_with_the_next_largest_clusters() -> None:
    a = _patch((0.0, 0.0), (0.03, 0.03), 0.8)  # 100 points
    b = _patch((0.1, 0.0), (0.012, 0.012), 0.8)  # 16 points, far apart: a cluster of its own
    cloud = np.vstack([a, b])
    assert cluster_mask(cloud, 0.01, 0.5).sum() == len(a)
    assert cluster_mask(cloud, 0.01, 0.5, min_points=len(a) + 1).sum() == len(cloud)
    assert cluster_mask(cloud[:1], 0.01).all() and cluster_mask(np.zeros((0, 3)), 0.01).shape == (0,)
    for bad in ({"radius": 0.0}, {"radius": float("nan")}, {"keep_share": 0.0}, {"min_points": 0}):
        with pytest.raises(ConfigError):
            cluster_mask(cloud, **{"radius": 0.01, **bad})  # type: ignore[arg-type]


_clouds = hnp.arrays(
    np.float64,
    st.tuples(st.integers(0, 80), st.just(3)),
    elements=st.floats(-0.25, 0.25, allow_nan=False, width=32),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    cloud=_clouds,
    radius=st.floats(0.001, 0.1),
    share=st.floats(0.01, 1.0),
    min_points=st.integers(1, 100),
    std_ratio=st.floats(0.5, 5.0),
)
def test_the_cleanup_keeps_min_points_and_adds_none(
    cloud: np.ndarray, radius: float, share: float, min_points: int, std_ratio: float
) -> None:
    for keep in (
        cluster_mask(cloud, radius, share, min_points),
        cleanup_mask(cloud, 8, std_ratio, radius, share, min_points),
    ):
        assert keep.dtype == bool and keep.shape == (len(cloud),)  # a subset: no point added
        assert int(keep.sum()) >= min(min_points, len(cloud))

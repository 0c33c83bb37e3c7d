"""The object spheres' candidate grid: a search over a cell's candidates finds the sphere (and
the distance) that a search over every sphere finds, for points inside and outside the grid,
with one radius and with several, on a cloud and on ties; each cell's distance bound is below
every distance in the cell and within the cell's diagonal of it."""

from __future__ import annotations

import numpy as np
import pytest

from fpte.planning.object_grid import candidate_range, cell_lower_bound, object_grid
from fpte.robot.numba_kinematics import HAVE_NUMBA

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")


def _nearest_all(x: np.ndarray, c: np.ndarray, r: np.ndarray) -> tuple[int, float]:
    d = np.linalg.norm(c - x, axis=1) - r
    return int(np.argmin(d)), float(d.min())  # argmin: the first of ties, as the kernels


def _nearest_grid(
    x: np.ndarray, c: np.ndarray, r: np.ndarray, gf: np.ndarray, gi: np.ndarray
) -> tuple[int, float, bool]:
    first, end, listed = candidate_range(float(x[0]), float(x[1]), float(x[2]), gf, gi, len(c))
    idx = gi[first:end] if listed else np.arange(first, end)
    assert len(idx) > 0
    d = np.linalg.norm(c[idx] - x, axis=1) - r[idx]
    best = int(np.argmin(d))
    return int(idx[best]), float(d[best]), bool(listed)


def _surface_cloud(rng: np.random.Generator, n: int) -> np.ndarray:
    """Points on a box-like surface 12 x 8 x 6 cm around (0.5, 0.1, 0.8), voxel centroids."""
    p = rng.uniform(-1, 1, size=(n, 3)) * [0.06, 0.04, 0.03]
    face = rng.integers(3, size=n)
    p[np.arange(n), face] = np.sign(rng.uniform(-1, 1, n)) * np.array([0.06, 0.04, 0.03])[face]
    keys = np.unique(np.floor(p / 0.01), axis=0)
    return (keys + 0.5) * 0.01 + [0.5, 0.1, 0.8]


@pytest.mark.parametrize("radii", ["equal", "several"])
def test_grid_search_finds_the_nearest_sphere_of_a_full_search(radii: str) -> None:
    rng = np.random.default_rng(3)
    c = _surface_cloud(rng, 3000)
    r = np.full(len(c), 0.01) if radii == "equal" else rng.uniform(0.004, 0.02, len(c))
    gf, gi = object_grid(c, r, pad=0.05)
    n_cells = int(gi[0] * gi[1] * gi[2])
    n_listed = len(gi) - 5 - n_cells
    assert n_cells > 1000 and 0 < n_listed < n_cells * len(c) / 4  # far fewer than all
    mid = c.mean(0)
    pts = np.concatenate(
        [
            mid + rng.uniform(-1, 1, size=(1500, 3)) * 0.14,  # in the grid and around it
            c[rng.integers(len(c), size=300)] + rng.normal(scale=0.004, size=(300, 3)),  # on the surface
            mid + rng.uniform(-1, 1, size=(200, 3)) * 0.5,  # mostly outside the grid
        ]
    )
    outside = 0
    for x in pts:
        i_all, d_all = _nearest_all(x, c, r)
        i_g, d_g, listed = _nearest_grid(x, c, r, gf, gi)
        outside += not listed
        assert i_g == i_all and d_g == d_all
    assert 100 < outside < len(pts) - 500  # both branches were exercised (off the grid or its ball)


def test_ties_resolve_to_the_first_sphere_as_the_full_search() -> None:
    # a regular lattice: points on the lattice's symmetry planes are equidistant to several
    g = np.arange(-2, 3) * 0.01
    c = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    r = np.full(len(c), 0.005)
    gf, gi = object_grid(c, r, pad=0.03)
    pts = np.stack(np.meshgrid(*[np.arange(-7, 8) * 0.005] * 3, indexing="ij"), -1).reshape(-1, 3)
    for x in pts:
        i_all, d_all = _nearest_all(x, c, r)
        i_g, d_g, _ = _nearest_grid(x, c, r, gf, gi)
        assert (i_g, d_g) == (i_all, d_all)


def test_no_object_gives_an_empty_grid_and_the_cache_keys_on_the_array() -> None:
    gf, gi = object_grid(np.zeros((0, 3)), np.zeros(0), pad=0.05)
    assert gi[0] == 0 and candidate_range(0.0, 0.0, 0.0, gf, gi, 0) == (0, 0, False)
    c = _surface_cloud(np.random.default_rng(0), 500)
    r = np.full(len(c), 0.01)
    a = object_grid(c, r, 0.05, key=c)
    assert object_grid(c, r, 0.05, key=c) is a  # cached
    assert object_grid(c.copy(), r, 0.05, key=c.copy()) is not a  # another array: built anew


@pytest.mark.parametrize("radii", ["equal", "several"])
def test_cell_bound_is_below_the_distance_and_within_a_cell_diagonal(radii: str) -> None:
    rng = np.random.default_rng(5)
    c = _surface_cloud(rng, 2000)
    r = np.full(len(c), 0.008) if radii == "equal" else rng.uniform(0.004, 0.015, len(c))
    gf, gi = object_grid(c, r, pad=0.05)
    diagonal = np.sqrt(3.0) / gf[3]
    mid = c.mean(0)
    pts = np.concatenate(
        [
            mid + rng.uniform(-1, 1, size=(3000, 3)) * 0.16,  # in the grid's ball and beyond it
            c[rng.integers(len(c), size=500)] + rng.normal(scale=0.003, size=(500, 3)),  # inside, near
            mid + rng.uniform(-1, 1, size=(300, 3)) * 0.6,  # mostly outside the grid
        ]
    )
    ball = float(np.max(np.linalg.norm(c - mid, axis=1) + r)) + 0.05  # the grid's ball (pad 0.05)
    n_in, n_far = 0, 0
    for x in pts:
        d = float(np.min(np.linalg.norm(c - x, axis=1) - r))
        lb = cell_lower_bound(float(x[0]), float(x[1]), float(x[2]), gf, gi)
        assert lb <= d
        if np.isfinite(lb):
            n_in += 1
            n_far += lb > 0.03
            if np.linalg.norm(x - mid) < ball - diagonal:  # a cell of the ball: the bound is the cell's
                assert lb >= d - diagonal - 1e-9
    assert n_in > 2000 and n_far > 100  # the bound is informative away from the object
    e_f, e_i = object_grid(np.zeros((0, 3)), np.zeros(0), pad=0.05)
    assert cell_lower_bound(0.0, 0.0, 0.0, e_f, e_i) == -np.inf

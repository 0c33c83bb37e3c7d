"""Properties of the basis point set encoder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fpte.bps import BasisPointSet, BpsConfig
from fpte.errors import ConfigError, DataError, PerceptionError, ShapeError

SMALL = BpsConfig(n_points=256, radius=0.15, seed=3)


def brute_force(basis: np.ndarray, cloud: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(basis[:, None, :] - cloud[None, :, :], axis=-1)
    return np.asarray(d.min(axis=1))


def test_default_config() -> None:
    cfg = BpsConfig()
    assert (cfg.n_points, cfg.radius, cfg.seed) == (4096, 0.15, 0)
    bps = BasisPointSet.from_config(cfg)
    assert bps.points.shape == (4096, 3)


def test_points_uniform_in_ball() -> None:
    bps = BasisPointSet.from_config(BpsConfig(n_points=4096, radius=0.2, seed=1))
    r = np.linalg.norm(bps.points, axis=1)
    assert np.all(r <= 0.2)
    # Uniform in volume: P(r < R/2) = 1/8, and the mean is near the centre.
    assert abs(np.mean(r < 0.1) - 0.125) < 0.02
    assert np.all(np.abs(bps.points.mean(axis=0)) < 0.01)
    assert abs(np.mean(r**3) / 0.2**3 - 0.5) < 0.02  # (r/R)^3 ~ U(0, 1)


def test_same_seed_same_basis_different_seed_different() -> None:
    a = BasisPointSet.from_config(SMALL)
    b = BasisPointSet.from_config(BpsConfig(n_points=256, radius=0.15, seed=3))
    c = BasisPointSet.from_config(BpsConfig(n_points=256, radius=0.15, seed=4))
    np.testing.assert_array_equal(a.points, b.points)
    assert not np.allclose(a.points, c.points)


@pytest.mark.parametrize("n", [1, 5, 300])
def test_encode_matches_brute_force(n: int) -> None:
    rng = np.random.default_rng(n)
    bps = BasisPointSet.from_config(SMALL)
    cloud = rng.uniform(-0.1, 0.1, (n, 3))
    enc = bps.encode(cloud)
    assert enc.shape == (256,) and enc.dtype == np.float32
    np.testing.assert_allclose(enc, brute_force(bps.points, cloud), atol=1e-6, rtol=0)


def test_encode_zero_where_basis_point_is_in_cloud() -> None:
    bps = BasisPointSet.from_config(SMALL)
    cloud = np.concatenate([bps.points[:10], np.full((1, 3), 5.0)])
    enc = bps.encode(cloud)
    np.testing.assert_array_equal(enc[:10], 0.0)
    assert np.all(enc[10:] > 0.0)


def test_encode_drops_nan_rows() -> None:
    rng = np.random.default_rng(10)
    bps = BasisPointSet.from_config(SMALL)
    cloud = rng.uniform(-0.1, 0.1, (50, 3))
    with_nan = np.concatenate([cloud, np.full((5, 3), np.nan), [[np.inf, 0.0, 0.0]]])
    with_nan[[3, 7]] = np.nan
    kept = np.delete(cloud, [3, 7], axis=0)
    np.testing.assert_array_equal(bps.encode(with_nan), bps.encode(kept))


@pytest.mark.parametrize("workers", [None, 1, 2])
def test_encode_batch_equals_per_cloud(workers: int | None) -> None:
    rng = np.random.default_rng(11)
    bps = BasisPointSet.from_config(SMALL)
    clouds = rng.uniform(-0.1, 0.1, (5, 64, 3))
    out = bps.encode_batch(clouds, workers=workers)
    assert out.shape == (5, 256) and out.dtype == np.float32
    ref = np.stack([bps.encode(c) for c in clouds])
    np.testing.assert_array_equal(out, ref)
    # Ragged list of clouds also works.
    ragged = [clouds[0], clouds[1, :10], clouds[2, :1]]
    np.testing.assert_array_equal(
        bps.encode_batch(ragged, workers=workers), np.stack([bps.encode(c) for c in ragged])
    )
    assert bps.encode_batch(np.zeros((0, 4, 3))).shape == (0, 256)


def test_save_load_round_trip(tmp_path: Path) -> None:
    bps = BasisPointSet.from_config(SMALL)
    path = tmp_path / "bps.npz"
    bps.save(path)
    loaded = BasisPointSet.load(path)
    assert loaded.config == bps.config
    np.testing.assert_array_equal(loaded.points, bps.points)
    cloud = np.random.default_rng(0).uniform(-0.1, 0.1, (40, 3))
    np.testing.assert_array_equal(loaded.encode(cloud), bps.encode(cloud))


def test_load_errors(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="does not exist"):
        BasisPointSet.load(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"this is not an npz file at all")
    with pytest.raises(DataError, match="corrupt"):
        BasisPointSet.load(junk)
    # Truncated real file.
    good = tmp_path / "good.npz"
    BasisPointSet.from_config(SMALL).save(good)
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[:200])
    with pytest.raises(DataError):
        BasisPointSet.load(truncated)
    # Points that do not match the stored config.
    bps = BasisPointSet.from_config(SMALL)
    tampered = tmp_path / "tampered.npz"
    np.savez(tampered, points=bps.points + 1e-3, n_points=256, radius=0.15, seed=3, format_version=1)
    with pytest.raises(DataError, match="do not match"):
        BasisPointSet.load(tampered)
    incomplete = tmp_path / "incomplete.npz"
    np.savez(incomplete, points=bps.points)
    with pytest.raises(DataError, match="lacks fields"):
        BasisPointSet.load(incomplete)


def test_encode_errors() -> None:
    bps = BasisPointSet.from_config(SMALL)
    with pytest.raises(PerceptionError, match="empty"):
        bps.encode(np.zeros((0, 3)))
    with pytest.raises(PerceptionError, match="NaN"):
        bps.encode(np.full((10, 3), np.nan))
    with pytest.raises(ShapeError, match="expected shape"):
        bps.encode(np.zeros((10, 2)))
    with pytest.raises(ShapeError, match="B, N, 3"):
        bps.encode_batch(np.zeros((2, 10, 2)))
    clouds = np.random.default_rng(0).uniform(size=(3, 8, 3))
    clouds[1] = np.nan
    with pytest.raises(PerceptionError, match=r"clouds\[1\]"):
        bps.encode_batch(clouds)
    with pytest.raises(ConfigError, match="workers"):
        bps.encode_batch(clouds, workers=0)


@pytest.mark.parametrize(
    "kwargs",
    [{"n_points": 0}, {"radius": 0.0}, {"radius": float("nan")}, {"seed": -1}, {"n_points": 2.5}],
)
def test_config_validation(kwargs: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        BpsConfig(**kwargs)  # type: ignore[arg-type]


def test_points_must_match_config() -> None:
    with pytest.raises(ShapeError):
        BasisPointSet(config=SMALL, points=np.zeros((10, 3)))

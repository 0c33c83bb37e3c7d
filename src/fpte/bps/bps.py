"""Basis Point Set (BPS) encoding of point clouds.

A fixed set of ``P`` basis points is sampled once inside a ball; a cloud is encoded as the
vector of distances from each basis point to its nearest cloud point. Clouds are expected in
the object frame (centroid at the origin), so ``radius`` should cover the object.
"""

from __future__ import annotations

import math
import os
import zipfile
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from fpte._validate import as_array
from fpte.errors import ConfigError, DataError, PerceptionError, ShapeError

__all__ = ["BasisPointSet", "BpsConfig", "sample_ball"]

_FORMAT_VERSION = 1


@dataclass(frozen=True)
class BpsConfig:
    """How the basis is sampled.

    Attributes:
        n_points: ``P``, the number of basis points (= encoding length).
        radius: radius of the ball the points are sampled in, metres.
        seed: seed of ``np.random.default_rng`` that draws the points.
    """

    n_points: int = 4096
    radius: float = 0.15
    seed: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.n_points, bool) or not isinstance(self.n_points, int | np.integer):
            raise ConfigError(f"BpsConfig.n_points must be an int, got {self.n_points!r}")
        if self.n_points < 1:
            raise ConfigError(f"BpsConfig.n_points must be >= 1, got {self.n_points}")
        if not isinstance(self.radius, int | float | np.floating) or not (
            math.isfinite(self.radius) and self.radius > 0
        ):
            raise ConfigError(f"BpsConfig.radius must be a finite float > 0, got {self.radius!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer):
            raise ConfigError(f"BpsConfig.seed must be an int, got {self.seed!r}")
        if self.seed < 0:
            raise ConfigError(f"BpsConfig.seed must be >= 0, got {self.seed}")


def sample_ball(n_points: int, radius: float, rng: np.random.Generator) -> np.ndarray:
    """``[n_points, 3]`` points uniform in volume inside the ball of ``radius`` at the origin.

    Sampling: first a ``[n, 3]`` standard normal draw whose rows are normalized to unit
    directions (uniform on the sphere), then one ``[n]`` uniform draw ``u`` in ``[0, 1)``;
    the point is ``radius * u**(1/3) * direction`` (the cube root makes the density uniform
    in volume). Draws are made in exactly this order, so a seed fixes the basis.
    """
    g = rng.standard_normal((n_points, 3))
    norms = np.linalg.norm(g, axis=1, keepdims=True)
    # A zero normal draw has probability 0; guard anyway so no NaN can appear.
    g = np.where(norms > 0.0, g / np.where(norms > 0.0, norms, 1.0), np.array([1.0, 0.0, 0.0]))
    u = rng.random(n_points)
    return np.asarray(radius * np.cbrt(u)[:, None] * g)


def _clean_cloud(cloud: npt.ArrayLike, name: str) -> np.ndarray:
    """``[N, 3]`` finite rows of ``cloud``; PerceptionError if none remain."""
    arr = as_array(cloud, (None, 3), name, finite=False)
    if arr.shape[0] == 0:
        raise PerceptionError(f"{name}: the point cloud is empty; the object may not be visible")
    keep = np.all(np.isfinite(arr), axis=1)
    if not np.any(keep):
        raise PerceptionError(
            f"{name}: all {arr.shape[0]} points are NaN or infinite; the object may not be visible"
        )
    return arr if bool(np.all(keep)) else arr[keep]


@dataclass(frozen=True, eq=False)
class BasisPointSet:
    """A fixed basis and the config it was drawn from.

    Attributes:
        config: the sampling config.
        points: ``[P, 3]`` float64 basis points, ``P = config.n_points``.
    """

    config: BpsConfig
    points: np.ndarray

    def __post_init__(self) -> None:
        as_array(self.points, (self.config.n_points, 3), "BasisPointSet.points")

    @property
    def n_points(self) -> int:
        """``P``."""
        return self.config.n_points

    @classmethod
    def from_config(cls, config: BpsConfig) -> BasisPointSet:
        """Draw the basis with ``np.random.default_rng(config.seed)`` (see :func:`sample_ball`)."""
        rng = np.random.default_rng(config.seed)
        pts = sample_ball(config.n_points, config.radius, rng)
        pts.setflags(write=False)
        return cls(config=config, points=pts)

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write an ``.npz`` with the points and the config (``np.savez`` adds ``.npz``)."""
        np.savez(
            Path(path),
            points=np.asarray(self.points, dtype=np.float64),
            n_points=np.int64(self.config.n_points),
            radius=np.float64(self.config.radius),
            seed=np.int64(self.config.seed),
            format_version=np.int64(_FORMAT_VERSION),
        )

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> BasisPointSet:
        """Read a file written by :meth:`save` and check the points match its config.

        Raises :class:`DataError` if the file is missing, unreadable, lacks a field, has
        another format version, or its points differ from those its config draws.
        """
        p = Path(path)
        if not p.is_file():
            raise DataError(f"BPS file {p} does not exist")
        try:
            with np.load(p, allow_pickle=False) as data:
                fields = {k: np.asarray(data[k]) for k in data.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
            raise DataError(f"BPS file {p} is corrupt or not an .npz written by fpte ({exc})") from exc
        needed = ("points", "n_points", "radius", "seed", "format_version")
        missing = [k for k in needed if k not in fields]
        if missing:
            raise DataError(f"BPS file {p} lacks fields {missing}; re-create it with save()")
        version = int(fields["format_version"])
        if version != _FORMAT_VERSION:
            raise DataError(f"BPS file {p} has format version {version}, this fpte reads {_FORMAT_VERSION}")
        try:
            config = BpsConfig(
                n_points=int(fields["n_points"]),
                radius=float(fields["radius"]),
                seed=int(fields["seed"]),
            )
        except (ConfigError, TypeError, ValueError) as exc:
            raise DataError(f"BPS file {p} holds an invalid config ({exc})") from exc
        expected = cls.from_config(config)
        points = fields["points"]
        if points.shape != expected.points.shape or not np.array_equal(points, expected.points):
            raise DataError(
                f"BPS file {p}: stored points do not match those drawn from its config {config} "
                "(file edited, or written by a different sampler); re-create it"
            )
        return expected

    def encode(self, cloud: npt.ArrayLike) -> np.ndarray:
        """``[P]`` float32: distance from each basis point to its nearest point of ``cloud[N, 3]``.

        Rows with NaN/inf are dropped first. Raises :class:`PerceptionError` for an empty or
        all-invalid cloud and :class:`ShapeError` for a wrong shape.
        """
        pts = _clean_cloud(cloud, "cloud")
        return self._encode_clean(pts)

    def encode_batch(
        self,
        clouds: npt.ArrayLike | Sequence[npt.ArrayLike],
        workers: int | None = None,
    ) -> np.ndarray:
        """``[B, P]`` float32 encodings of ``clouds[B, N, 3]`` (or a list of ``[N_b, 3]``).

        Each cloud gets its own KD-tree; clouds are processed in a ``ThreadPoolExecutor`` with
        ``workers`` threads (``None``: ``os.cpu_count()``; ``1``: serial, no pool). Same errors
        as :meth:`encode`, naming the offending cloud.
        """
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
            raise ConfigError(f"workers must be None or an int >= 1, got {workers!r}")
        if isinstance(clouds, np.ndarray) or not isinstance(clouds, Sequence):
            arr = np.asarray(clouds, dtype=np.float64)
            if arr.ndim != 3 or arr.shape[2] != 3:
                raise ShapeError(f"clouds: expected shape (B, N, 3), got {arr.shape}")
            items: list[npt.ArrayLike] = list(arr)
        else:
            items = list(clouds)
        cleaned = [_clean_cloud(c, f"clouds[{b}]") for b, c in enumerate(items)]
        if not cleaned:
            return np.zeros((0, self.n_points), dtype=np.float32)
        n_workers = min(len(cleaned), workers if workers is not None else (os.cpu_count() or 1))
        if n_workers <= 1:
            rows = [self._encode_clean(c) for c in cleaned]
        else:
            with ThreadPoolExecutor(max_workers=n_workers) as pool:
                rows = list(pool.map(self._encode_clean, cleaned))
        return np.stack(rows, axis=0)

    def _encode_clean(self, pts: np.ndarray) -> np.ndarray:
        tree = cKDTree(pts)
        dist, _ = tree.query(self.points, k=1)
        return np.asarray(dist, dtype=np.float32)

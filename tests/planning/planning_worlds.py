"""Worlds and targets shared by the planning tests (fpte's default scene geometry)."""

from __future__ import annotations

import numpy as np

from fpte.planning.world_model import WorldModel

OBJECT = np.array([0.62, 0.0, 0.65])


def _T_base() -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = 0.6
    return T


def table_world() -> WorldModel:
    """Table top at z = 0.6 over x in [0.25, 1.05], y in [-0.5, 0.5] (fpte's default scene)."""
    return WorldModel.from_boxes([[0.65, 0.0, 0.3]], [[0.4, 0.5, 0.3]], names=("table",))


def bad_targets() -> np.ndarray:
    """A palm under the table top and one 3 m away."""
    T = np.tile(np.eye(4), (2, 1, 1))
    T[0, :3, :3] = np.diag([1.0, -1.0, -1.0])
    T[0, :3, 3] = [0.6, 0.0, 0.45]
    T[1, :3, 3] = [3.0, 0.0, 0.8]
    return T

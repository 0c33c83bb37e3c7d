"""Fixtures every test package shares: the one robot description, built once per session."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RAY_AUTH_MODE", "disabled")

import pytest  # noqa: E402

from fpte.robot import RobotModel  # noqa: E402


@pytest.fixture(scope="session")
def robot() -> RobotModel:
    """The LBR4 + Allegro model (read-only: tests must not mutate it)."""
    return RobotModel.lbr4_allegro()

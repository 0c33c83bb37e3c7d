"""Fixtures shared by the grasp tests: the robot and its hand kinematics, built once."""

from __future__ import annotations

import pytest

from fpte.grasp import HandKinematics
from fpte.robot import RobotModel


@pytest.fixture(scope="module")
def hand(robot: RobotModel) -> HandKinematics:
    return HandKinematics(robot)

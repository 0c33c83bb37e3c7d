"""`fpte view`: a browser viewer (viser) for saved decisions, datasets and the robot.

Needs the optional extra: ``pip install 'fpte[viewer]'``. Importing this package does not import
viser; the functions that serve a page do.
"""

from fpte.viewer.robot_geometry import RobotGeometry as RobotGeometry
from fpte.viewer.server import start_server as start_server

__all__ = ["RobotGeometry", "start_server"]

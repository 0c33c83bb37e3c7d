"""fpte: First Plan, Then Evaluate — learning-based multi-finger grasping in MuJoCo.

Pipeline stages are subpackages: robot, scene, bps, grasp, planning, sim, data, models,
pipeline, experiments, cli.
"""

import os as _os

# Offscreen rendering needs the GL platform chosen before mujoco is first imported.
_os.environ.setdefault("MUJOCO_GL", "egl")

from fpte._version import __version__ as __version__  # noqa: E402
from fpte.errors import FpteError as FpteError  # noqa: E402

"""fpte: First Plan, Then Evaluate — learning-based multi-finger grasping in MuJoCo.

Pipeline stages are subpackages: robot, scene, bps, grasp, planning, sim, data, models,
pipeline, experiments, cli.
"""

import os as _os

# Offscreen rendering needs the GL platform chosen before mujoco is first imported.
_os.environ.setdefault("MUJOCO_GL", "egl")

# numba compiles fpte's kernels for x86-64-v3 where the CPU runs it, so the kernels the package
# ships load instead of compiling (`fpte._kernel_cache`); before numba is first imported.
from fpte._kernel_cache import choose_cpu_target as _choose_cpu_target  # noqa: E402

_choose_cpu_target()

from fpte._version import __version__ as __version__  # noqa: E402
from fpte.errors import FpteError as FpteError  # noqa: E402

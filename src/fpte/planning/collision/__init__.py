"""The collision core: the robot's spheres against the planning world and against itself.

One `CollisionChecker` per (robot, world, margin, rules) answers every planner's questions
(yes/no verdicts of configurations and dense paths, signed distances, the certified
free-space prefix). Its two backends, chosen by the rule of `fpte.planning.backend`:

* ``cpu.py``: the compiled numba kernels (float64, exact body-level bounds); numpy callers on
  a CPU get their verdicts from here, and the fabrics and trajopt CPU kernels read their
  distances from its pieces (`sphere_world`, `nearest_partner`);
* ``torch.py``: the tensor distances with surface normals the torch planners steer by
  (`world_distances`, `SelfPairs`), on the checker's own tensors (``checker.py``), which also
  answer tensor callers and CUDA.
"""

from fpte.planning.collision.checker import PATH_RESOLUTION_RAD as PATH_RESOLUTION_RAD
from fpte.planning.collision.checker import CollisionChecker as CollisionChecker
from fpte.planning.collision.checker import SignedDistances as SignedDistances
from fpte.planning.collision.checker import box_signed_distance as box_signed_distance
from fpte.planning.collision.checker import check_tensor as check_tensor
from fpte.planning.collision.checker import sphere_lever_arms as sphere_lever_arms
from fpte.planning.collision.cpu import FusedChecker as FusedChecker
from fpte.planning.collision.cpu import PackedWorld as PackedWorld
from fpte.planning.collision.torch import SelfPairs as SelfPairs
from fpte.planning.collision.torch import planning_checker as planning_checker
from fpte.planning.collision.torch import world_distances as world_distances

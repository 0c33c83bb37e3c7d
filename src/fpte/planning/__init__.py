"""Planning: the Planner interface, its registry, and the built-in planners.

Importing this package registers every built-in planner (``available_planners()``):
teleport, fabrics, trajopt, rrt and ompl-one-by-one. Layout: ``planner.py`` (the interface,
retiming, the hold before a collision), ``backend.py`` (the one rule for which backend runs
where), ``collision/`` (the collision core), ``fabrics/`` and ``trajopt/`` (each with its
``config``, ``cpu`` and ``torch`` backends and ``planner``), ``goal_ik.py``, ``teleport.py``,
``rrt.py``, ``world_model.py`` (the planning world) and ``problems.py`` (seeded problems).
"""

from fpte.planning import fabrics as fabrics  # noqa: F401  (registers "fabrics")
from fpte.planning import rrt as rrt  # noqa: F401  (registers "rrt", "ompl-one-by-one")
from fpte.planning import teleport as teleport  # noqa: F401  (registers "teleport")
from fpte.planning import trajopt as trajopt  # noqa: F401  (registers "trajopt")
from fpte.planning.backend import resolve_backend as resolve_backend
from fpte.planning.collision import CollisionChecker as CollisionChecker
from fpte.planning.fabrics import FabricsConfig as FabricsConfig
from fpte.planning.goal_ik import GoalIkConfig as GoalIkConfig
from fpte.planning.goal_ik import GoalIkResult as GoalIkResult
from fpte.planning.goal_ik import solve_goal_ik as solve_goal_ik
from fpte.planning.planner import Planner as Planner
from fpte.planning.planner import PlanResult as PlanResult
from fpte.planning.planner import PlanTargets as PlanTargets
from fpte.planning.planner import ReachThreshold as ReachThreshold
from fpte.planning.planner import available_planners as available_planners
from fpte.planning.planner import make_planner as make_planner
from fpte.planning.planner import planner_config as planner_config
from fpte.planning.planner import register_planner as register_planner
from fpte.planning.rrt import RrtConfig as RrtConfig
from fpte.planning.teleport import TeleportConfig as TeleportConfig
from fpte.planning.trajopt import TrajOptConfig as TrajOptConfig
from fpte.planning.world_model import WorldModel as WorldModel

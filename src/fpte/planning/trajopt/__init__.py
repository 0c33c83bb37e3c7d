"""Trajopt: batched trajectory optimization to K targets at once (cuRobo-style).

1. **Seeds.** Collision-aware IK (`fpte.planning.goal_ik`) gives each target a goal
   configuration (the hand at ``theta_p``); the first seed trajectory is the straight line in
   joint space from ``q_start`` to it, further seeds bend that line by a random smooth bump
   ``sin(pi s) * delta`` on the arm joints (``seed_noise``).
2. **Optimization.** All K x S trajectories of ``n_waypoints`` waypoints (the first fixed at
   ``q_start``) are optimized together by Adam on the sum of

   * the terminal palm pose error (squared position, ``3 - tr(R_goal^T R)`` for rotation) and
     the terminal hand joints' distance to ``theta_p``;
   * smoothness: squared joint velocities and accelerations (finite differences, with the
     trajectory at rest at both ends);
   * collision: ``sum max(0, eta - d)^2`` over every robot sphere at every waypoint and at the
     midpoint of the sphere's motion between waypoints, ``d`` its signed distance to the world
     (boxes, object spheres) and, for arm spheres, to the nearest allowed self-collision
     partner. Distances and their gradients (the surface normals) come in closed form from
     the collision core (`fpte.planning.collision`);
   * joint limits: squared excess beyond the limits shrunk by ``limit_margin`` (and the
     waypoints are projected onto the limits after every step).

   Adam keeps per-path moments, so paths can drop out of the batch: every ``check_every``
   iterations each path's state is recorded, and a goal's paths stop once one of them is
   collision-free (by the same closed-form distances) and within the reach threshold (or, for
   a goal IK could not solve, just collision-free), and a path stops when its cost fell by
   less than ``stall_tolerance`` since the last check (after ``min_iterations``). Paths whose
   straight-line seed is already good are never optimized.
3. **Selection and timing.** Per goal the best recorded seed: collision-free first, then the
   lowest terminal error. The waypoint path is then ``retime``-d to the velocity limits. With
   ``hold_before_collision`` (the default) every retimed path the dense path check
   (`CollisionChecker.in_collision_path`, the result's own) calls in collision is cut at its
   last collision-free waypoint and held there (it stops short, FPTE evaluates where it
   ends), so every returned trajectory is collision-free at every K, as with the other
   planners.

Two backends run this optimization, chosen by the rule of `fpte.planning.backend`
(``TrajOptConfig.backend`` and ``device``; the CPU by default on every machine): ``cpu.py``,
the compiled loop (numba, float64, gradients in closed form, each goal's seeds in a loop of
their own), and ``torch.py``, the batched autograd loop (CUDA). The two agree to round-off.
`PlanResult.backend` records which one ran.
"""

from fpte.planning.trajopt.config import TrajOptConfig as TrajOptConfig
from fpte.planning.trajopt.planner import TrajOptPlanner as TrajOptPlanner

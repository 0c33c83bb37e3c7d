"""Fabrics: a reactive, second-order planner in the spirit of geometric fabrics, rolled out
for K targets.

Every target gets its own copy of the robot, and all K copies are integrated together. At
each step the joint acceleration is the metric-weighted blend of a few leaf policies (Ratliff
et al.'s RMPs / Van Wyk et al.'s geometric fabrics, simplified):

* **palm attractor** (task space, 6-D: position and the rotation vector of
  ``R_target R_palm^T``): a soft-saturated spring with task-space damping, pulled back through
  the analytic palm Jacobian with metric ``J^T W J``;
* **obstacles**: one 1-D leaf per robot collision sphere, ``x = signed distance - margin``
  (the `CollisionChecker`'s world, its margin included; distances and surface normals in
  closed form by `world_distances`), with a barrier push ``k (1/x - 1/r)`` inside
  ``push_range`` and a
  braking term ``k xdot^2 / x`` that acts only while the sphere approaches; the leaf's metric
  grows near contact and while approaching, so it dominates the blend there and vanishes when
  the sphere moves away or rests far off;
* **self collision**: the same leaf for every arm sphere and its nearest allowed partner
  (the checker's self-collision pair list), so the wrist does not fold the hand into the arm;
* **joint-limit barriers** (the same shape of leaf in joint space);
* **hand** joints driven to ``theta_p`` by a joint-space spring, and a weak arm posture
  regularizer toward ``q_start`` (resolves the redundant 7th DoF, keeps the blend invertible);

Then ``qdd = (sum_i M_i)^-1 sum_i M_i a_i - beta qd`` with a speed-dependent damping ``beta``
(extra braking above ``speed_fraction`` of the joint speed limits),
semi-implicit Euler with ``dt``, and the joint velocities scaled into ``velocity_scale`` times
``RobotModel.velocity_limits`` (as `retime` does for the other planners, so a position-controlled
arm tracks the result to millimetres). A copy that has come to rest (all joints still, or its palm
and hand still while only the redundant arm posture drifts) is frozen and no longer computed; the
rollout ends when every copy rests (or at ``horizon_s``). Copies that stop short of their target
are kept: FPTE evaluates the terminal configuration. With ``hold_before_collision`` a trajectory that still
touched something is cut at its last collision-free waypoint and holds there, so returned
trajectories are executable.

Two backends run this policy, chosen by the rule of `fpte.planning.backend`
(``FabricsConfig.backend`` and ``device``): ``cpu.py``, the compiled rollout (numba, each copy
in a loop of its own, float64), and ``torch.py``, the batched tensor rollout (CUDA), which
equals it step for step to round-off. ``config.py`` holds the gains, ``planner.py`` the
`FabricsPlanner` that runs either and finishes the trajectories.
"""

from fpte.planning.fabrics.config import FabricsConfig as FabricsConfig
from fpte.planning.fabrics.planner import FabricsPlanner as FabricsPlanner

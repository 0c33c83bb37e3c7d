"""What a checker derives from its robot alone is made once per robot, and the arm-sphere runs
that let fabrics skip a body's self search are exact."""

from __future__ import annotations

import numpy as np
import torch
from planning_worlds import T_base, scene_world

from fpte.planning.collision import CollisionChecker
from fpte.planning.collision.cpu import PackedWorld, arm_run_near, nearest_partner
from fpte.planning.collision.per_robot import per_robot
from fpte.planning.collision.torch import SelfPairs
from fpte.robot import RobotModel


def test_per_robot_makes_a_value_once_per_robot_and_key() -> None:
    calls: list[int] = []

    class Robot:  # weakly referenced, like a RobotModel
        pass

    a, b = Robot(), Robot()
    make = lambda: calls.append(1) or len(calls)  # noqa: E731
    assert per_robot(a, "k", make) == 1 and per_robot(a, "k", make) == 1
    assert per_robot(a, ("k", 2), make) == 2 and per_robot(b, "k", make) == 3
    assert len(calls) == 3


def test_checkers_of_one_robot_share_its_tables_and_keep_their_verdicts(robot: RobotModel) -> None:
    """Two checkers in different worlds share the robot's self-pair tables (one object each),
    a checker without self collision gets its own, and each checker's verdicts are its world's."""
    w1 = scene_world()
    w2 = scene_world([([0.55, 0.2, 0.75], [0.1, 0.1, 0.15])])  # a box beside the object
    c1 = CollisionChecker(robot, w1, margin=0.005, T_world_base=T_base(), dtype=torch.float64)
    c2 = CollisionChecker(robot, w2, margin=0.005, T_world_base=T_base(), dtype=torch.float64)
    c3 = CollisionChecker(robot, w1, margin=0.005, self_collision=False, T_world_base=T_base())
    assert c1._pair_table is c2._pair_table and c3._pair_table is not c1._pair_table
    assert c3._pair_table.n_pairs == 0 < c1._pair_table.n_pairs
    f1, f2 = c1.fused, c2.fused
    assert f1 is not None and f2 is not None
    assert f1.pairs is f2.pairs and f1.pair_lever is f2.pair_lever
    cpu = torch.device("cpu")
    assert SelfPairs.from_checker(c1, torch.float64, cpu) is SelfPairs.from_checker(c2, torch.float64, cpu)
    assert SelfPairs.from_checker(c3, torch.float64, cpu) is None
    q = robot.q_home + np.random.default_rng(0).normal(0.0, 0.5, (256, robot.n_joints))
    q = np.clip(q, *robot.joint_limits)
    v1, v2 = c1.in_collision(q), c2.in_collision(q)
    assert v1.any() and not np.array_equal(v1, v2)  # the worlds differ, and so do their verdicts
    np.testing.assert_array_equal(
        v1, CollisionChecker(robot, w1, margin=0.005, T_world_base=T_base()).in_collision(q)
    )


def test_an_arm_run_far_from_its_partners_has_no_sphere_near_them(robot: RobotModel) -> None:
    """`arm_run_near` false for a run means `nearest_partner` finds no partner for any of its
    spheres within the cut; and the runs cover the arm spheres body by body."""
    chk = CollisionChecker(robot, scene_world(), margin=0.005, T_world_base=T_base(), dtype=torch.float64)
    pw = PackedWorld.from_checker(
        chk, chk.core.packed, SelfPairs.from_checker(chk, torch.float64, torch.device("cpu"))
    )
    tree = chk.core.packed
    runs = pw.arm_run_start
    assert runs[0] == 0 and runs[-1] == len(pw.arm) > 0
    for r in range(len(runs) - 1):
        bodies = tree.sphere_body[pw.arm[runs[r] : runs[r + 1]]]
        assert np.all(bodies == bodies[0])
        partners = set(pw.run_partner[pw.run_partner_start[r] : pw.run_partner_start[r + 1]])
        for i in range(runs[r], runs[r + 1]):
            assert set(pw.seg_body[pw.arm_seg_start[i] : pw.arm_seg_start[i + 1]]) <= partners
    rng = np.random.default_rng(1)
    skipped = 0
    for q in np.clip(robot.q_home + rng.normal(0.0, 0.8, (64, robot.n_joints)), *robot.joint_limits):
        R, p, x = tree.forward(q[None])
        cb = np.einsum("bij,bj->bi", R[0], pw.body_center) + p[0]
        for cut in (0.005, 0.031, 0.1):
            for r in range(len(runs) - 1):
                body = tree.sphere_body[pw.arm[runs[r]]]
                if arm_run_near(r, cb, pw.body_radius, body, pw.run_partner_start, pw.run_partner, cut):
                    continue
                skipped += 1
                for i in range(runs[r], runs[r + 1]):
                    best, partner = nearest_partner(
                        i, x[0], cb, pw.body_radius, tree.sphere_radius, pw.arm, pw.arm_seg_start,
                        pw.seg_body, pw.seg_start, pw.seg_sph, pw.seg_off, cut,
                    )  # fmt: skip
                    assert partner < 0 and best == np.inf
    assert skipped > 0  # the test saw runs skipped

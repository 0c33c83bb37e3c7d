"""The body-level pruning of self-collision pairs (`fpte.robot.self_pairs`) against brute force."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fpte.planning.collision import CollisionChecker
from fpte.planning.world_model import WorldModel
from fpte.robot import RobotModel


@pytest.fixture(scope="module")
def checker() -> CollisionChecker:
    robot = RobotModel.lbr4_allegro()
    return CollisionChecker(robot, WorldModel.from_boxes([[0.65, 0.0, 0.58]], [[0.4, 0.5, 0.02]]))


def _configs(checker: CollisionChecker, n: int, seed: int) -> np.ndarray:
    """Random configurations, half of them near home with the fingers curled (many close and
    self-colliding finger pairs), half anywhere in the limits."""
    robot = checker.robot
    rng = np.random.default_rng(seed)
    lo, hi = robot.joint_limits
    near = np.clip(robot.q_home + rng.normal(0, 0.6, (n // 2, robot.n_joints)), lo, hi)
    anywhere = rng.uniform(lo, hi, (n - n // 2, robot.n_joints))
    return np.concatenate([near, anywhere])


def _brute(checker: CollisionChecker, x: torch.Tensor) -> torch.Tensor:
    """[B, P] every allowed pair's signed distance, the slow way (float64)."""
    x = x.double()
    p = checker.self_pairs
    r = checker.sphere_radii.double()
    return (x[:, p[:, 0]] - x[:, p[:, 1]]).norm(dim=-1) - r[p[:, 0]] - r[p[:, 1]]


def _spheres(checker: CollisionChecker, q: np.ndarray) -> torch.Tensor:
    with torch.no_grad():
        return checker.kinematics.forward(torch.as_tensor(q, dtype=checker.dtype)).spheres


def test_body_bounds_are_lower_bounds_of_every_sphere_pair(checker: CollisionChecker) -> None:
    """One anchor distance per body pair minus both enclosing radii must not exceed any of the
    body pair's sphere-pair distances (rigid bodies), and must not be vacuous."""
    table = checker._pair_table
    x = _spheres(checker, _configs(checker, 400, 0))
    lb = table.bounds(x).double()  # [B, BP]
    exact = _brute(checker, x)  # [B, P]
    per_bp = torch.full_like(lb, float("inf")).scatter_reduce(
        1, table.pair_body_pair.expand_as(exact), exact, "amin"
    )
    assert bool((lb <= per_bp + 1e-5).all())
    assert table.n_body_pairs < checker.self_pairs.shape[0] / 20  # the grouping is coarse
    assert float((per_bp - lb).median()) < 0.2  # and the bound is not vacuous


@pytest.mark.parametrize("tau", [-0.005, 0.0, 0.003])  # the closest pair at rest is 3.2 mm apart
def test_min_below_is_exact_below_tau_and_a_bound_above(checker: CollisionChecker, tau: float) -> None:
    x = _spheres(checker, _configs(checker, 600, 1))
    exact = _brute(checker, x).amin(-1)
    got = checker._pair_table.min_below(x, tau).double()
    below = exact < tau
    assert 20 < int(below.sum()) < len(exact)  # both cases occur
    np.testing.assert_allclose(got[below].numpy(), exact[below].numpy(), atol=2e-6)
    assert bool((got[~below] >= tau - 1e-6).all())
    assert bool((got <= exact + 2e-6).all())  # a lower bound everywhere


def test_verdicts_match_the_exact_self_table(checker: CollisionChecker) -> None:
    """`in_collision` uses the pruned minimum; its verdicts equal those of the dense table."""
    q = _configs(checker, 600, 2)
    x = _spheres(checker, q)
    world_hit = checker._sphere_world(x, prefilter=False).amin(-1) < 0
    dense = (world_hit | (checker._self_min(x) < 0)).numpy()
    np.testing.assert_array_equal(checker.in_collision(q), dense)
    assert 0 < dense.sum() < len(q)


def test_certified_segments_never_touch_along_dense_samples(checker: CollisionChecker) -> None:
    """A segment `segments_free` certifies must have every allowed pair apart at 40 samples
    along it; and the certificate must accept a fair share of short segments."""
    robot = checker.robot
    rng = np.random.default_rng(3)
    lo, hi = robot.joint_limits
    a = np.clip(robot.q_home + rng.normal(0, 0.5, (150, robot.n_joints)), lo, hi)
    b = np.clip(a + rng.normal(0, 0.08, a.shape), lo, hi)
    ends = _spheres(checker, np.concatenate([a, b]))
    rows = torch.arange(150)
    free = checker._pair_table.segments_free(ends, rows, rows + 150, torch.as_tensor(b - a), 0.0)
    u = np.linspace(0, 1, 40)
    dense = a[:, None] + u[:, None] * (b - a)[:, None]  # [150, 40, J]
    x = _spheres(checker, dense.reshape(-1, robot.n_joints))
    d = torch.cat([_brute(checker, x[k : k + 500]).amin(-1) for k in range(0, len(x), 500)]).view(150, 40)
    touching = (d < 0).any(-1)
    assert not bool((free & touching).any())
    assert 0.2 < float(free.double().mean()) and int(touching.sum()) > 0

"""The grasp heuristic's compiled kernels against their numpy references
(``stages_reference.py``): the fingertip IK, the self clearance, the cloud and wall contacts,
line clipping, the occupancies' checks, the part cuts, and whole proposals with every kernel
replaced by its reference."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import stages_reference as ref
from grasp_helpers import scene_cloud
from scipy.spatial.transform import Rotation

from fpte.grasp import HandKinematics, HeuristicConfig, kernels, parts, rim
from fpte.grasp.geometry import ConvexRegion, estimate_normals
from fpte.grasp.heuristic import HeuristicProposals, propose_grasps_detailed
from fpte.grasp.shape import HAND_SELF_MARGIN, ProposalContext, Shape, estimate_shape, preshape
from fpte.grasp.surface import candidates
from fpte.robot import RobotModel
from fpte.robot.hand import fingertip_ik
from fpte.robot.hand_kernels import HandKernels
from fpte.scene.scene_config import CameraConfig


def _spheres_around(rng: np.random.Generator, centre: np.ndarray, half: float, M: int, S: int) -> np.ndarray:
    """M rows of S sphere centres, each row within 2 cm of a point within ``half`` of ``centre``
    (as a hand's spheres)."""
    rows = centre + rng.uniform(-half, half, size=(M, 1, 3))
    return rows + rng.uniform(-0.02, 0.02, size=(M, S, 3))


def _sphere_cloud(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    d = rng.normal(size=(1500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = 0.04 * d + rng.normal(0.0, 0.001, size=d.shape)
    return pts, estimate_normals(pts, 16, np.zeros(3))


# ---------------------------------------------------------------------- the hand
@pytest.mark.parametrize("rest", [False, True])
def test_compiled_fingertip_ik_equals_the_numpy_iteration(
    robot: RobotModel, hand: HandKinematics, rest: bool
) -> None:
    """Same problems, same iterations: thetas and residuals agree to round-off, inactive
    fingers keep their start joints, the null-space pull included, and the spheres the kernel
    returns are the hand's at its solution."""
    rng = np.random.default_rng(1)
    A, B = robot.n_arm, 96
    lo, hi = robot.joint_limits[0][A:], robot.joint_limits[1][A:]
    mid = 0.5 * (lo + hi)
    goal = np.clip(mid + rng.uniform(-0.6, 0.6, size=(B, robot.n_hand)), lo, hi)
    targets, _ = hand.forward(goal)
    targets = targets + rng.normal(0.0, 0.01, size=targets.shape)  # some out of reach
    start = np.clip(mid + rng.uniform(-0.3, 0.3, size=(B, robot.n_hand)), lo, hi)
    active = rng.random((B, hand.n_tips)) < 0.8
    kw = dict(iterations=40, theta_rest=mid if rest else None)
    th_n, r_n = ref.fingertip_ik(hand, start, targets, active, **kw)
    th_c, r_c = fingertip_ik(hand, start, targets, active, **kw)
    np.testing.assert_allclose(th_c, th_n, atol=1e-9)
    np.testing.assert_allclose(r_c, r_n, atol=1e-9)
    assert np.all(r_c[~active] == 0.0)
    idle = ~(hand.tip_joint_mask[None] & active[:, :, None]).any(axis=1)
    np.testing.assert_array_equal(th_c[idle], start[idle])
    assert np.median(r_c[active]) < 0.02  # the problems are mostly solvable
    th, r, sph = hand.kernels.ik(
        start, targets, active, 40, 0.01, 0.25, mid if rest else None, 0.2, lo, hi, True
    )
    np.testing.assert_array_equal(th, th_c)
    np.testing.assert_allclose(sph, hand.forward(th)[1], atol=1e-12)


def test_compiled_self_clearance_agrees_below_the_margin(robot: RobotModel, hand: HandKinematics) -> None:
    """Random hand configurations, many of them with fingers crossed: the same verdict at the
    margin as the planners' `SelfPairTable`, and the same (exact) clearance below it."""
    rng = np.random.default_rng(5)
    A = robot.n_arm
    lo, hi = robot.joint_limits[0][A:], robot.joint_limits[1][A:]
    _, sph = hand.forward(rng.uniform(lo, hi, size=(600, robot.n_hand)))
    tau = HAND_SELF_MARGIN
    want = ref.hand_self_clearance(hand, sph, tau)
    got = hand.kernels.self_clearance(sph, tau)
    assert 0.1 < np.mean(want <= tau) < 0.9
    np.testing.assert_array_equal(got > tau, want > tau)
    low = want < tau
    np.testing.assert_allclose(got[low], want[low], atol=1e-12)
    assert np.all(got[~low] >= tau)


# ---------------------------------------------------------------------- contacts and lines
def test_compiled_cloud_contacts_equal_the_numpy_tables() -> None:
    """Random lines through a noisy sphere cloud, thumb first or last: the same points are
    found, at the same t, and lines without a point keep the given contacts."""
    rng = np.random.default_rng(2)
    pts, nrm = _sphere_cloud(rng)
    M, F = 300, 4
    z = rng.normal(size=(M, 3))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    a = rng.uniform(-0.05, 0.05, size=(M, F, 3)) - 0.1 * z[:, None, :]
    c0, n0 = rng.normal(size=(M, F, 3)), rng.normal(size=(M, F, 3))
    for side in (np.array([-1.0, 1.0, 1.0, 1.0]), np.array([1.0, 1.0, 1.0, -1.0])):
        want = ref.cloud_contacts(pts, nrm, a, z, side, 0.006, c0, n0)
        got = kernels.cloud_contacts(pts, nrm, a, z, side, 0.006, c0, n0)
        assert 0.1 < want[2].mean() < 0.9  # lines that hit and lines that miss
        np.testing.assert_array_equal(got[2], want[2])
        np.testing.assert_allclose(got[0], want[0], atol=1e-12)
        np.testing.assert_allclose(got[1], want[1], atol=1e-12)


def test_compiled_clip_lines_equal_the_numpy_tables() -> None:
    """Random lines against a random convex hull, in any batch shape: the same hits, entry
    and exit parameters and facet normals."""
    rng = np.random.default_rng(3)
    region = ConvexRegion.from_points(rng.normal(0.0, 0.03, size=(300, 3)))
    a = rng.uniform(-0.08, 0.08, size=(40, 5, 3))
    d = rng.normal(size=(40, 5, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    want = ref.clip_lines(region, a, d)
    got = region.clip_lines(a, d)
    assert 0.1 < want[0].mean() < 0.9
    np.testing.assert_array_equal(got[0], want[0])
    for g, w in zip(got[1:], want[1:], strict=True):
        assert g.shape == w.shape
        np.testing.assert_allclose(g[want[0]], w[want[0]], atol=1e-12)


def test_rigid_is_the_einsum() -> None:
    rng = np.random.default_rng(10)
    R = Rotation.from_quat(rng.normal(size=(50, 4))).as_matrix()
    p, x = rng.normal(size=(50, 3)), rng.normal(size=(50, 7, 3))
    np.testing.assert_allclose(
        kernels.rigid(R, p, x), np.einsum("mij,msj->msi", R, x) + p[:, None], atol=1e-12
    )


# ---------------------------------------------------------------------- occupancies
def test_compiled_region_checks_equal_the_signed_distance() -> None:
    """Spheres in, on and around a random hull, radii from 0 to 2 cm: per sphere and per row
    the same answers as ``signed_distance > r``."""
    rng = np.random.default_rng(6)
    region = ConvexRegion.from_points(rng.normal(0.0, 0.03, size=(400, 3)))
    x = _spheres_around(rng, region.center, 0.12, 400, 12)
    r = rng.uniform(0.0, 0.02, size=(400, 12))
    want = ref.region_clear_of(region, x, r)
    assert 0.2 < want.mean() < 0.95
    np.testing.assert_array_equal(region.clear_of(x, r), want)
    np.testing.assert_array_equal(region.clear_of(x.reshape(-1, 3), r.reshape(-1)), want.reshape(-1))
    rows = want.all(axis=1)
    assert 0.1 < rows.mean() < 0.9
    np.testing.assert_array_equal(region.all_clear(x, r), rows)
    one = rng.uniform(0.0, 0.02, size=12)  # radii broadcast over the rows
    np.testing.assert_array_equal(region.all_clear(x, one), ref.region_clear_of(region, x, one).all(axis=1))


@pytest.fixture(scope="module")
def bowl(robot: RobotModel) -> tuple[rim.OpenTop, Shape]:
    pts, _, table_z = scene_cloud("bowl_03", robot)
    shape = estimate_shape(pts, HeuristicConfig(), table_z)
    top = rim.detect_open_top(shape, len(pts), CameraConfig().pos)
    assert top is not None
    return top, shape


def test_compiled_concave_occupancy_equals_the_reference(bowl: tuple[rim.OpenTop, Shape]) -> None:
    """Rows of spheres over a bowl, some in its cavity, some in its wall."""
    top, _ = bowl
    occ = top.occupancy
    rng = np.random.default_rng(7)
    centre = np.array([*top.axis_xy, top.z_top - 0.02])
    x = _spheres_around(rng, centre, 0.07, 300, 4)
    r = rng.uniform(0.002, 0.012, size=4)
    want = ref.concave_clear_of(occ, x, r)
    rows = want.all(axis=1)
    assert 0.1 < rows.mean() < 0.9
    assert np.any(occ.in_cavity(x) & want)  # spheres that only the cavity lets through
    np.testing.assert_array_equal(occ.all_clear(x, r), rows)


def test_compiled_wall_contacts_equal_the_numpy_tables(bowl: tuple[rim.OpenTop, Shape]) -> None:
    """Lines across the bowl's wall from its rim, both faces: the same points found."""
    top, _ = bowl
    rng = np.random.default_rng(8)
    M, F = 200, 4
    rp = top.rim[rng.integers(len(top.rim), size=M)]
    radial = np.zeros((M, 3))
    radial[:, :2] = rp[:, :2] - top.axis_xy
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    s = np.where(rng.random(M) < 0.5, 1.0, -1.0)
    z = s[:, None] * radial
    a = (rp - [0.0, 0.0, 0.012])[:, None, :] + rng.normal(0.0, 0.01, size=(M, F, 3))
    side = np.array([1.0, 1.0, 1.0, -1.0])
    digit_inner = (side[None, :] < 0) == (s[:, None] > 0)
    want = ref.rim_wall_contacts(top, a, z, s, side, digit_inner, 0.006)
    got = kernels.wall_contacts(
        top.points,
        top.normals,
        top.inner,
        top.outer,
        a,
        z,
        s,
        side,
        digit_inner,
        0.006,
        rim.WINDOW,
        rim.MIN_FACING,
    )
    assert 0.1 < want[2].mean() < 0.95
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)


def _blocks(rng: np.random.Generator, boxes: list[tuple[tuple[float, ...], tuple[float, ...]]]) -> np.ndarray:
    """A cloud on the tops and sides of axis-aligned boxes (lo, hi) standing on z = 0."""
    out = []
    for lo, hi in boxes:
        p = rng.uniform(lo, hi, size=(400, 3))
        face = rng.integers(0, 3, size=400)
        p[face == 0, 2] = hi[2]
        p[face == 1, 0] = lo[0]
        p[face == 2, 1] = lo[1]
        out.append(p)
    return np.concatenate(out)


@pytest.mark.parametrize(
    "boxes",
    [
        [((0.0, 0.0, 0.0), (0.06, 0.06, 0.08))],  # one box: no cut pays
        [((0.0, 0.0, 0.0), (0.05, 0.05, 0.08)), ((0.05, 0.0, 0.0), (0.2, 0.02, 0.015))],  # a mallet
        [((0.0, 0.0, 0.0), (0.04, 0.04, 0.1)), ((0.04, 0.0, 0.0), (0.16, 0.04, 0.03))],  # an L
    ],
)
def test_bounded_cuts_are_the_exhaustive_search_where_it_pays(
    boxes: list[tuple[tuple[float, ...], tuple[float, ...]]],
) -> None:
    """`_paying_cut` is the exhaustive search where that pays (the same mask and ratio, bit for
    bit), and None where it does not; `split_parts` cuts exactly the boxes with parts."""
    pts = _blocks(np.random.default_rng(11), boxes)
    cfg = parts.SplitConfig()
    want, got = ref.best_cut(pts, 0.0, cfg), parts._paying_cut(pts, 0.0, cfg)
    assert want is not None
    if want[1] <= cfg.gain:
        assert got is not None and got[1] == want[1]
        np.testing.assert_array_equal(got[0], want[0])
    else:
        assert got is None
    assert (parts.split_parts(pts, HeuristicConfig(), 0.0) is None) == (len(boxes) == 1)


def test_compiled_parts_occupancy_equals_the_reference() -> None:
    pts = _blocks(
        np.random.default_rng(12),
        [((0.0, 0.0, 0.0), (0.05, 0.05, 0.08)), ((0.05, 0.0, 0.0), (0.2, 0.02, 0.015))],
    )
    cut = parts.split_parts(pts, HeuristicConfig(), 0.0)
    assert cut is not None and len(cut.shapes) >= 2
    rng = np.random.default_rng(13)
    x = _spheres_around(rng, np.array([0.1, 0.02, 0.04]), 0.12, 400, 6)
    r = rng.uniform(0.002, 0.015, size=6)
    rows = ref.parts_clear_of(cut, x, r).all(axis=1)
    assert 0.1 < rows.mean() < 0.9
    np.testing.assert_array_equal(cut.all_clear(x, r), rows)


# ---------------------------------------------------------------------- whole proposals
def _with_references(monkeypatch: pytest.MonkeyPatch, hand: HandKinematics) -> Counter[str]:
    """Every compiled kernel the heuristic calls replaced by its numpy reference; returns how
    often each reference was called."""
    calls: Counter[str] = Counter()

    def counted(name: str, f: Callable[..., Any]) -> Callable[..., Any]:
        def g(*a: Any, **k: Any) -> Any:
            calls[name] += 1
            return f(*a, **k)

        return g

    def ik(self: HandKernels, start, targets, act, it, lam, step, rest, gain, lo, hi, spheres=False):  # type: ignore[no-untyped-def]
        th, res = ref.fingertip_ik(hand, start, targets, act, it, lam, step, rest, gain)
        return th, res, hand.forward(th)[1] if spheres else None

    def self_clearance(self: HandKernels, sph: np.ndarray, tau: float) -> np.ndarray:
        return ref.hand_self_clearance(hand, sph, tau)

    def all_clear(self: ConvexRegion, x: np.ndarray, r: Any) -> np.ndarray:
        return ref.region_clear_of(self, x, r).all(axis=-1)

    def paying_cut(p: np.ndarray, z: float, c: parts.SplitConfig) -> tuple[np.ndarray, float] | None:
        cut = ref.best_cut(p, z, c)
        return cut if cut is not None and cut[1] <= c.gain else None

    def rigid(R: np.ndarray, p: np.ndarray, x: np.ndarray) -> np.ndarray:
        return np.einsum("mij,msj->msi", R, x) + p[:, None, :]

    for owner, name, f in (
        (HandKernels, "ik", ik),
        (HandKernels, "self_clearance", self_clearance),
        (kernels, "cloud_contacts", ref.cloud_contacts),
        (kernels, "wall_contacts", ref.wall_contacts),
        (kernels, "rigid", rigid),
        (ConvexRegion, "clip_lines", ref.clip_lines),
        (ConvexRegion, "clear_of", ref.region_clear_of),
        (ConvexRegion, "all_clear", all_clear),
        (parts, "_paying_cut", paying_cut),
    ):
        monkeypatch.setattr(owner, name, counted(name, f))
    return calls


@pytest.mark.parametrize(
    ("name", "seed"),
    [("box_01", 0), ("mug_02", 2), ("bowl_03", 3), pytest.param("mallet_01", 4, marks=pytest.mark.slow)],
)
def test_proposals_equal_those_of_the_numpy_references(
    robot: RobotModel, hand: HandKinematics, monkeypatch: pytest.MonkeyPatch, name: str, seed: int
) -> None:
    """Whole proposals (convex, rim and part families), once through the compiled kernels and
    once with every kernel replaced by its numpy reference: the same candidates pass, and the
    grasps agree to round-off."""
    pts, T_wo, table_z = scene_cloud(name, robot)
    cfg = HeuristicConfig(n_grasps=24, seed=seed)
    a = propose_grasps_detailed(pts, T_wo, robot, cfg, table_z, hand=hand)
    with monkeypatch.context() as m:
        calls = _with_references(m, hand)
        b = propose_grasps_detailed(pts, T_wo, robot, cfg, table_z, hand=hand)
    always = {"ik", "self_clearance", "cloud_contacts", "rigid", "clip_lines", "all_clear", "_paying_cut"}
    assert always <= set(calls), calls  # the references ran, not the kernels
    assert ("wall_contacts" in calls) == (name == "bowl_03")
    _assert_same_proposals(a, b)
    assert a.n_distinct > 0
    assert a.is_rim.any() == (name == "bowl_03") and a.is_part.any() == (name == "mallet_01")


def _assert_same_proposals(a: HeuristicProposals, b: HeuristicProposals) -> None:
    assert (a.n_candidates, a.n_valid, a.n_distinct, a.rejected) == (
        b.n_candidates,
        b.n_valid,
        b.n_distinct,
        b.rejected,
    )
    for k in ("Ts_world_hand", "contacts_world", "thetas_touch", "touch_residual"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), atol=1e-9, err_msg=k)
    for k in ("contact_active", "is_top_down", "is_rim", "is_part", "is_pinch"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    np.testing.assert_allclose(a.grasps.thetas_pre, b.grasps.thetas_pre, atol=1e-9)
    np.testing.assert_allclose(a.grasps.thetas_grasp, b.grasps.thetas_grasp, atol=1e-9)


def test_a_stage_entered_with_no_candidates_returns_none(robot: RobotModel, hand: HandKinematics) -> None:
    """A part can be allotted candidates that all fail the first checks (a data job hit it
    after 113k attempts: "cannot reshape array of size 0"); every later stage must take an
    empty batch and return no candidates, not raise."""
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(400, 3))
    pts = 0.04 * pts / np.linalg.norm(pts, axis=1, keepdims=True) + np.array([0.6, 0.0, 0.7])
    cfg = HeuristicConfig(n_grasps=4, seed=0)
    shape = estimate_shape(pts, cfg, 0.6)
    ctx = ProposalContext(pts, shape, hand, preshape(robot, cfg), cfg, 0.6)
    for m in (0, 3):
        c, rejected = candidates(ctx, shape, m, np.random.default_rng(1))
        assert len(c["valid"]) == m and sum(rejected.values()) + int(c["valid"].sum()) == m

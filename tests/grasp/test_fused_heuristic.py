"""The heuristic's compiled kernels against its numpy stages: the fingertip IK, the cloud
contacts, and whole proposals; and the second round (``compiled_stages2``) against the first:
the IK, contacts, self clearance, the occupancies' checks, the part cuts and whole proposals."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fpte.grasp import HandKinematics, HeuristicConfig, fused_stages, parts, propose_grasps, rim
from fpte.grasp.fused import cloud_contacts
from fpte.grasp.fused_hand import kernels_of
from fpte.grasp.geometry import ConvexRegion, estimate_normals
from fpte.grasp.heuristic import propose_grasps_detailed
from fpte.grasp.stages import (
    HAND_SELF_MARGIN,
    _cloud_contacts,
    _estimate_shape,
    _Shape,
    fingertip_ik,
    hand_self_clearance,
)
from fpte.robot import RobotModel
from fpte.robot.numba_kinematics import HAVE_NUMBA
from fpte.scene.camera import DepthCamera
from fpte.scene.pointcloud import object_frame_from_cloud
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import CameraConfig, ObjectPlacement, SceneConfig

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")


@pytest.mark.parametrize("rest", [False, True])
def test_compiled_fingertip_ik_equals_the_numpy_iteration(
    robot: RobotModel, hand: HandKinematics, rest: bool
) -> None:
    """Same problems, same iterations: thetas and residuals agree to round-off, inactive
    fingers keep their start joints, the null-space pull included."""
    rng = np.random.default_rng(1)
    A, B = robot.n_arm, 96
    lo, hi = robot.joint_limits[0][A:], robot.joint_limits[1][A:]
    mid = 0.5 * (lo + hi)
    goal = np.clip(mid + rng.uniform(-0.6, 0.6, size=(B, robot.n_hand)), lo, hi)
    targets, _ = hand.forward(goal)
    targets = targets + rng.normal(0.0, 0.01, size=targets.shape)  # some out of reach
    start = np.tile(np.clip(robot.theta_open, lo, hi), (B, 1))
    active = rng.random((B, hand.n_tips)) < 0.8
    kw = dict(iterations=40, theta_rest=mid if rest else None)
    th_n, r_n = fingertip_ik(hand, start, targets, active, **kw)
    th_c, r_c = fingertip_ik(hand, start, targets, active, compiled=True, **kw)
    np.testing.assert_allclose(th_c, th_n, atol=1e-9)
    np.testing.assert_allclose(r_c, r_n, atol=1e-9)
    assert np.all(r_c[~active] == 0.0)
    assert np.median(r_c[active]) < 0.02  # the problems are mostly solvable


def test_compiled_cloud_contacts_equal_the_numpy_tables() -> None:
    """Random lines through a noisy sphere cloud: the same points are found, at the same t."""
    rng = np.random.default_rng(2)
    d = rng.normal(size=(1500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = 0.04 * d + rng.normal(0.0, 0.001, size=d.shape)
    nrm = estimate_normals(pts, 16, np.zeros(3))
    shape = _Shape(points=pts, normals=nrm, region=ConvexRegion.from_points(pts))
    M, F = 300, 4
    z = rng.normal(size=(M, 3))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    a = rng.uniform(-0.05, 0.05, size=(M, F, 3)) - 0.1 * z[:, None, :]
    side = np.array([-1.0, 1.0, 1.0, 1.0])
    c0, n0 = np.zeros((M, F, 3)), np.zeros((M, F, 3))
    ref = _cloud_contacts(shape, a, z, side, 0.006, c0, n0)
    got = cloud_contacts(pts, nrm, a, z, side, 0.006, c0, n0)
    assert 0.1 < ref[2].mean() < 0.9  # lines that hit and lines that miss
    np.testing.assert_array_equal(got[2], ref[2])
    np.testing.assert_allclose(got[0], ref[0], atol=1e-12)
    np.testing.assert_allclose(got[1], ref[1], atol=1e-12)


@pytest.mark.parametrize("name", ["box_01", "mug_02"])
def test_compiled_proposals_equal_the_numpy_proposals(robot: RobotModel, name: str) -> None:
    scene = build_scene(SceneConfig(objects=(ObjectPlacement(name, xy=(0.62, 0.0), yaw=0.3),)))
    pts = DepthCamera(scene).observe(scene.new_data()).points_world
    T_wo = object_frame_from_cloud(pts)
    out = [
        propose_grasps(pts, T_wo, robot, HeuristicConfig(n_grasps=24, seed=3, compiled=c), scene.table_top_z)
        for c in (True, False)
    ]
    assert len(out[0]) == len(out[1]) > 0
    np.testing.assert_allclose(out[0].Ts_object_hand, out[1].Ts_object_hand, atol=1e-9)
    np.testing.assert_allclose(out[0].thetas_pre, out[1].thetas_pre, atol=1e-9)
    np.testing.assert_allclose(out[0].thetas_grasp, out[1].thetas_grasp, atol=1e-9)


def test_compiled_clip_lines_equal_the_numpy_tables() -> None:
    """Random lines against a random convex hull, in any batch shape: the same hits, entry
    and exit parameters and facet normals."""
    rng = np.random.default_rng(3)
    region = ConvexRegion.from_points(rng.normal(0.0, 0.03, size=(300, 3)))
    a = rng.uniform(-0.08, 0.08, size=(40, 5, 3))
    d = rng.normal(size=(40, 5, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    ref = region.clip_lines(a, d)
    got = region.clip_lines(a, d, compiled=True)
    assert 0.1 < ref[0].mean() < 0.9
    np.testing.assert_array_equal(got[0], ref[0])
    for g, r in zip(got[1:], ref[1:], strict=True):
        assert g.shape == r.shape
        np.testing.assert_allclose(g[ref[0]], r[ref[0]], atol=1e-12)


# ---------------------------------------------------------------------- second round (compiled_stages2)
def _scene_cloud(name: str, robot: RobotModel, yaw: float = 0.3) -> tuple[np.ndarray, np.ndarray, float]:
    scene = build_scene(SceneConfig(objects=(ObjectPlacement(name, xy=(0.62, 0.0), yaw=yaw),)), robot=robot)
    pts = DepthCamera(scene).observe(scene.new_data()).points_world
    return pts, object_frame_from_cloud(pts), float(scene.table_top_z)


def _spheres_around(rng: np.random.Generator, centre: np.ndarray, half: float, M: int, S: int) -> np.ndarray:
    """M rows of S sphere centres, each row within 2 cm of a point within ``half`` of ``centre``
    (as a hand's spheres)."""
    rows = centre + rng.uniform(-half, half, size=(M, 1, 3))
    return rows + rng.uniform(-0.02, 0.02, size=(M, S, 3))


@pytest.mark.parametrize("rest", [False, True])
def test_fast_ik_is_the_compiled_ik_bit_for_bit(robot: RobotModel, hand: HandKinematics, rest: bool) -> None:
    """`HandKernels.ik` skips work, not arithmetic: the same thetas and residuals to the last
    bit as `HandChain.ik` (fingers out of contact included), and its spheres are the hand's."""
    rng = np.random.default_rng(4)
    A, B = robot.n_arm, 64
    lo, hi = robot.joint_limits[0][A:], robot.joint_limits[1][A:]
    mid = 0.5 * (lo + hi)
    targets, _ = hand.forward(np.clip(mid + rng.uniform(-0.6, 0.6, size=(B, robot.n_hand)), lo, hi))
    targets = targets + rng.normal(0.0, 0.01, size=targets.shape)
    start = np.clip(mid + rng.uniform(-0.3, 0.3, size=(B, robot.n_hand)), lo, hi)
    active = rng.random((B, hand.n_tips)) < 0.7
    args = (start, targets, active, 40, 0.01, 0.25, mid if rest else None, 0.2, lo, hi)
    th_ref, r_ref = hand.compiled.ik(*args)  # type: ignore[attr-defined]
    th, r, sph = kernels_of(hand).ik(*args, spheres=True)
    np.testing.assert_array_equal(th, th_ref)
    np.testing.assert_array_equal(r, r_ref)
    assert not np.array_equal(th, start)  # it moved
    np.testing.assert_allclose(sph, hand.forward(th)[1], atol=1e-12)
    assert kernels_of(hand).ik(*args)[2] is None


def test_compiled_self_clearance_agrees_below_the_margin(robot: RobotModel, hand: HandKinematics) -> None:
    """Random hand configurations, many of them with fingers crossed: the same verdict at the
    margin as `hand_self_clearance`, and the same (exact) clearance wherever it is below it."""
    rng = np.random.default_rng(5)
    A = robot.n_arm
    lo, hi = robot.joint_limits[0][A:], robot.joint_limits[1][A:]
    _, sph = hand.forward(rng.uniform(lo, hi, size=(600, robot.n_hand)))
    tau = HAND_SELF_MARGIN
    ref = hand_self_clearance(hand, sph)
    got = kernels_of(hand).self_clearance(sph, tau)
    assert 0.1 < np.mean(ref <= tau) < 0.9
    np.testing.assert_array_equal(got > tau, ref > tau)
    low = ref < tau
    np.testing.assert_allclose(got[low], ref[low], atol=1e-12)
    assert np.all(got[~low] >= tau)


def test_compiled_region_checks_equal_clear_of() -> None:
    """Spheres in, on and around a random hull, radii from 0 to 2 cm: per sphere and per row
    the same answers as `ConvexRegion.clear_of`."""
    rng = np.random.default_rng(6)
    region = ConvexRegion.from_points(rng.normal(0.0, 0.03, size=(400, 3)))
    x = _spheres_around(rng, region.center, 0.12, 400, 12)
    r = rng.uniform(0.0, 0.02, size=(400, 12))
    ref = region.clear_of(x, r)
    assert 0.2 < ref.mean() < 0.95
    np.testing.assert_array_equal(region.sphere_clear(x, r), ref)
    rows = ref.all(axis=1)
    assert 0.1 < rows.mean() < 0.9
    np.testing.assert_array_equal(region.all_clear(x, r), rows)
    one = rng.uniform(0.0, 0.02, size=12)  # radii broadcast over the rows
    np.testing.assert_array_equal(region.all_clear(x, one), region.clear_of(x, one).all(axis=1))


@pytest.fixture(scope="module")
def bowl(robot: RobotModel) -> tuple[rim.OpenTop, _Shape]:
    pts, _, table_z = _scene_cloud("bowl_03", robot)
    shape = _estimate_shape(pts, HeuristicConfig(), table_z)
    top = rim.detect_open_top(shape, len(pts), CameraConfig().pos)
    assert top is not None
    return top, shape


def test_compiled_concave_occupancy_equals_clear_of(bowl: tuple[rim.OpenTop, _Shape]) -> None:
    """Rows of spheres over a bowl, some in its cavity, some in its wall: as `clear_of`."""
    top, _ = bowl
    occ = top.occupancy
    rng = np.random.default_rng(7)
    centre = np.array([*top.axis_xy, top.z_top - 0.02])
    x = _spheres_around(rng, centre, 0.07, 300, 4)
    r = rng.uniform(0.002, 0.012, size=4)
    ref = occ.clear_of(x, r)
    rows = ref.all(axis=1)
    assert 0.1 < rows.mean() < 0.9
    assert np.any(occ.in_cavity(x) & ref)  # spheres that only the cavity lets through
    np.testing.assert_array_equal(occ.all_clear(x, r), rows)


def test_compiled_wall_contacts_equal_the_numpy_tables(bowl: tuple[rim.OpenTop, _Shape]) -> None:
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
    ref = rim._wall_contacts(top, a, z, s, side, digit_inner, 0.006)
    got = fused_stages.wall_contacts(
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
    assert 0.1 < ref[2].mean() < 0.95
    for g, w in zip(got, ref, strict=True):
        np.testing.assert_array_equal(g, w)


def test_fast_cloud_contacts_are_the_compiled_ones_bit_for_bit() -> None:
    rng = np.random.default_rng(9)
    d = rng.normal(size=(1500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = 0.04 * d + rng.normal(0.0, 0.001, size=d.shape)
    nrm = estimate_normals(pts, 16, np.zeros(3))
    M, F = 300, 4
    z = rng.normal(size=(M, 3))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    a = rng.uniform(-0.05, 0.05, size=(M, F, 3)) - 0.1 * z[:, None, :]
    c0, n0 = rng.normal(size=(M, F, 3)), rng.normal(size=(M, F, 3))
    for side in (np.array([-1.0, 1.0, 1.0, 1.0]), np.array([1.0, 1.0, 1.0, -1.0])):
        ref = cloud_contacts(pts, nrm, a, z, side, 0.006, c0, n0)
        got = fused_stages.cloud_contacts(pts, nrm, a, z, side, 0.006, c0, n0)
        assert 0.1 < ref[2].mean() < 0.9
        for g, w in zip(got, ref, strict=True):
            np.testing.assert_array_equal(g, w)


def test_rigid_is_the_einsum() -> None:
    rng = np.random.default_rng(10)
    q = rng.normal(size=(50, 4))
    R = Rotation.from_quat(q).as_matrix()
    p, x = rng.normal(size=(50, 3)), rng.normal(size=(50, 7, 3))
    np.testing.assert_allclose(
        fused_stages.rigid(R, p, x), np.einsum("mij,msj->msi", R, x) + p[:, None], atol=1e-12
    )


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
def test_bounded_cuts_give_the_same_parts(boxes: list[tuple[tuple[float, ...], tuple[float, ...]]]) -> None:
    """`_paying_cut` is `_best_cut` where that pays (the same mask and ratio, bit for bit), and
    `split_parts` cuts the same parts either way."""
    pts = _blocks(np.random.default_rng(11), boxes)
    cfg = parts.SplitConfig()
    ref, got = parts._best_cut(pts, 0.0, cfg), parts._paying_cut(pts, 0.0, cfg)
    assert ref is not None
    if ref[1] <= cfg.gain:
        assert got is not None and got[1] == ref[1]
        np.testing.assert_array_equal(got[0], ref[0])
    else:
        assert got is None
    split = [parts.split_parts(pts, HeuristicConfig(compiled_stages2=s), 0.0) for s in (False, True)]
    assert (split[0] is None) == (split[1] is None) == (len(boxes) == 1)
    if split[0] is not None and split[1] is not None:
        for i, j in zip(split[0].indices, split[1].indices, strict=True):
            np.testing.assert_array_equal(i, j)


def test_compiled_parts_occupancy_equals_clear_of() -> None:
    pts = _blocks(
        np.random.default_rng(12),
        [((0.0, 0.0, 0.0), (0.05, 0.05, 0.08)), ((0.05, 0.0, 0.0), (0.2, 0.02, 0.015))],
    )
    cut = parts.split_parts(pts, HeuristicConfig(), 0.0)
    assert cut is not None and len(cut.shapes) >= 2
    rng = np.random.default_rng(13)
    x = _spheres_around(rng, np.array([0.1, 0.02, 0.04]), 0.12, 400, 6)
    r = rng.uniform(0.002, 0.015, size=6)
    rows = cut.clear_of(x, r).all(axis=1)
    assert 0.1 < rows.mean() < 0.9
    np.testing.assert_array_equal(cut.all_clear(x, r), rows)


@pytest.mark.parametrize(
    ("name", "seed"), [("box_01", 0), ("sphere_06", 1), ("mug_02", 2), ("bowl_03", 3), ("mallet_01", 4)]
)
def test_second_round_proposals_equal_the_first(
    robot: RobotModel, hand: HandKinematics, name: str, seed: int
) -> None:
    """Whole proposals with ``compiled_stages2`` on and off (convex, rim and part families): the
    same grasps, contacts and counts."""
    pts, T_wo, table_z = _scene_cloud(name, robot)
    out = [
        propose_grasps_detailed(
            pts, T_wo, robot, HeuristicConfig(n_grasps=24, seed=seed, compiled_stages2=s), table_z, hand=hand
        )
        for s in (True, False)
    ]
    a, b = out
    assert (a.n_candidates, a.n_valid, a.n_distinct, a.rejected) == (
        b.n_candidates,
        b.n_valid,
        b.n_distinct,
        b.rejected,
    )
    assert a.n_distinct > 0
    for k in ("Ts_world_hand", "contacts_world", "thetas_touch", "touch_residual"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), atol=1e-12, err_msg=k)
    for k in ("contact_active", "is_top_down", "is_rim", "is_part"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    np.testing.assert_allclose(a.grasps.thetas_pre, b.grasps.thetas_pre, atol=1e-12)
    np.testing.assert_allclose(a.grasps.thetas_grasp, b.grasps.thetas_grasp, atol=1e-12)
    assert a.is_rim.any() == (name == "bowl_03") and a.is_part.any() == (name == "mallet_01")


@pytest.mark.parametrize("stages2", [False, True])
def test_a_stage_entered_with_no_candidates_returns_none(
    robot: RobotModel, hand: HandKinematics, stages2: bool
) -> None:
    """A part can be allotted candidates that all fail the first checks (a data job hit it
    after 113k attempts: "cannot reshape array of size 0"); every later stage must take an
    empty batch and return no candidates, not raise."""
    from fpte.grasp.heuristic import _preshape
    from fpte.grasp.stages import _candidates

    rng = np.random.default_rng(0)
    pts = rng.normal(size=(400, 3))
    pts = 0.04 * pts / np.linalg.norm(pts, axis=1, keepdims=True) + np.array([0.6, 0.0, 0.7])
    cfg = HeuristicConfig(n_grasps=4, seed=0, compiled_stages2=stages2)
    shape = _estimate_shape(pts, cfg, 0.6)
    theta0 = _preshape(robot, cfg)
    for m in (0, 3):
        c, rejected = _candidates(shape, hand, theta0, cfg, 0.6, m, np.random.default_rng(1))
        assert len(c["valid"]) == m and sum(rejected.values()) + int(c["valid"].sum()) == m

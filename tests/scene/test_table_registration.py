"""The believed camera pose refined against the table: what it corrects, what it leaves, when it
declines (`fpte.scene.table_registration`)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fpte.errors import ConfigError
from fpte.scene.camera import DepthCamera
from fpte.scene.randomization import NO_NOISE, draw_camera
from fpte.scene.scene import Scene, build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig
from fpte.scene.sensor_model import calibration_offset
from fpte.scene.table_registration import (
    TableRegistration,
    fit_table_plane,
    register_to_table,
    tilt_correction,
)

TABLE_Z = 0.6


@pytest.fixture(scope="module")
def scene() -> Scene:
    return build_scene(SceneConfig(objects=(ObjectPlacement("mug_01", xy=(0.62, 0.0)),), seed=3))


def _camera_looking_down() -> np.ndarray:
    """[4, 4] an OpenCV camera 0.6 m over the table at (0.2, 0), looking 45 degrees down along +x."""
    a = math.radians(45.0)
    z_cam = np.array([math.cos(a), 0.0, -math.sin(a)])  # optical axis
    x_cam = np.array([0.0, -1.0, 0.0])
    y_cam = np.cross(z_cam, x_cam)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x_cam, y_cam, z_cam])
    T[:3, 3] = (0.2, 0.0, TABLE_Z + 0.6)
    return T


def _to_camera(T: np.ndarray, pts_world: np.ndarray) -> np.ndarray:
    return (pts_world - T[:3, 3]) @ T[:3, :3]


def _table_patch(n: int = 40) -> np.ndarray:
    g = np.linspace(-0.3, 0.3, n)
    x, y = np.meshgrid(0.8 + g, g)
    return np.column_stack([x.ravel(), y.ravel(), np.full(x.size, TABLE_Z)])


def _object() -> np.ndarray:
    rng = np.random.default_rng(0)
    return np.array([0.8, 0.0, TABLE_Z + 0.05]) + 0.02 * rng.standard_normal((200, 3))


def _yaw_only(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """How far R_a R_b^T is from a rotation about the vertical: the angle its z axis makes with z."""
    z = (R_a @ R_b.T)[:, 2]
    return math.degrees(math.atan2(float(np.linalg.norm(z[:2])), float(z[2])))


@settings(max_examples=40, deadline=None)
@given(
    r=st.tuples(*[st.floats(-math.radians(1.5), math.radians(1.5)) for _ in range(3)]),
    t=st.tuples(*[st.floats(-0.008, 0.008) for _ in range(3)]),
)
def test_the_table_levels_the_believed_pose(
    r: tuple[float, float, float], t: tuple[float, float, float]
) -> None:
    """For any calibration error of up to 1.5 degrees per axis and 8 mm: after the refinement
    the table lies at its height and the pose differs from the true one only by a turn about the
    vertical (and a horizontal shift), the part a horizontal table cannot show."""
    T_true = _camera_looking_down()
    T_bel = T_true @ calibration_offset(np.asarray(t), np.asarray(r))
    table_cam, obj_cam = _to_camera(T_true, _table_patch()), _to_camera(T_true, _object())
    T_fix, fit = register_to_table(T_bel, table_cam, obj_cam, TABLE_Z, TableRegistration(min_points=100))
    seen = table_cam @ T_fix[:3, :3].T + T_fix[:3, 3]
    if fit.applied:
        assert _yaw_only(T_fix[:3, :3], T_true[:3, :3]) < 1e-6
        np.testing.assert_allclose(seen[:, 2], TABLE_Z, atol=1e-7)
    else:  # only an error too small to resolve is left alone
        assert fit.reason == "below the fit's resolution"
        np.testing.assert_array_equal(T_fix, T_bel)
        assert np.abs(seen[:, 2] - TABLE_Z).max() < 1e-3


def test_outliers_in_the_band_do_not_tilt_the_fit() -> None:
    """A neighbour's footprint and scattered leaked pixels within the band: the trimmed fit
    still levels the table to 0.01 degrees."""
    T_true = _camera_looking_down()
    T_bel = T_true @ calibration_offset(np.array([0.0, 0.0, 0.004]), np.radians([1.0, -0.7, 0.0]))
    rng = np.random.default_rng(1)
    box = np.column_stack(
        [rng.uniform(0.9, 1.0, 600), rng.uniform(0.05, 0.15, 600), TABLE_Z + rng.uniform(0.005, 0.03, 600)]
    )
    table = _table_patch()
    table[:, 2] += 0.0005 * rng.standard_normal(len(table))  # sensor noise
    pts = _to_camera(T_true, np.concatenate([table, box]))
    T_fix, fit = register_to_table(T_bel, pts, _to_camera(T_true, _object()), TABLE_Z)
    assert fit.applied and fit.n_points < len(pts)  # the box's points were trimmed away
    assert _yaw_only(T_fix[:3, :3], T_true[:3, :3]) < 0.01


def test_it_declines_without_a_table() -> None:
    T = _camera_looking_down()
    obj = _to_camera(T, _object())
    few = _to_camera(T, _table_patch(5))  # 25 pixels
    T_fix, fit = register_to_table(T, few, obj, TABLE_Z)
    assert not fit.applied and "table pixels" in fit.reason
    np.testing.assert_array_equal(T_fix, T)
    # a steep plane within the band is no table (a wall, a board seen edge-on)
    p = _table_patch()
    p[:, 2] = TABLE_Z + math.tan(math.radians(10.0)) * (p[:, 0] - 0.8)
    fit = fit_table_plane(p, np.array([0.8, 0.0]), TableRegistration())
    assert not fit.applied and "tilts" in fit.reason and fit.tilt_deg == pytest.approx(10.0, abs=1e-6)


def test_tilt_correction_is_the_smallest_rotation() -> None:
    n = np.array([0.02, -0.01, 1.0])
    T = tilt_correction(n, np.array([1.0, 2.0, 3.0]), dz=0.01)
    np.testing.assert_allclose(T[:3, :3] @ (n / np.linalg.norm(n)), [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    # the axis is horizontal (no turn about the vertical), the pivot stays, lifted by dz
    axis = np.cross(n, [0.0, 0.0, 1.0])
    np.testing.assert_allclose(T[:3, :3] @ axis, axis, atol=1e-12)
    np.testing.assert_allclose(T[:3, :3] @ [1.0, 2.0, 3.0] + T[:3, 3], [1.0, 2.0, 3.01], atol=1e-12)
    np.testing.assert_array_equal(tilt_correction(np.array([0.0, 0.0, 2.0]), np.zeros(3)), np.eye(4))


@pytest.mark.parametrize(
    "bad",
    [{"band_m": 0.0}, {"radius_m": 3.0}, {"min_points": 2}, {"iterations": 0}, {"max_tilt_deg": 20.0},
     {"min_tilt_deg": -1.0}, {"max_points": 10}],
)  # fmt: skip
def test_bad_registration_settings_raise(bad: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        TableRegistration(**bad)  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        register_to_table(np.eye(4), np.zeros((0, 3)), np.zeros((0, 3)), float("nan"))


def test_the_camera_refines_its_pose_on_the_scene(scene: Scene) -> None:
    """Through `DepthCamera.observe` with every sensor error: a 1.5 degree pitch error moves the
    mug's cloud by centimetres; refined against the table, the cloud's vertical error goes and
    its mean error at least halves. An exact camera keeps its pose bit for bit."""
    cam, d = DepthCamera(scene), scene.new_data()
    noise = replace(
        draw_camera(np.random.default_rng(5)),
        calibration_rotation=(math.radians(1.5), 0.0, 0.0),
        calibration_translation=(0.0, 0.0, 0.003),
    )
    kw = {"n_points": None, "rng": np.random.default_rng(2), "noise": noise}
    raw = cam.observe(d, **kw)  # type: ignore[arg-type]
    kw["rng"] = np.random.default_rng(2)
    reg = cam.observe(d, table_registration=TableRegistration(), **kw)  # type: ignore[arg-type]
    assert raw.table_fit is None and reg.table_fit is not None and reg.table_fit.applied
    np.testing.assert_array_equal(raw.points_camera, reg.points_camera)  # the same pixels

    def error(o: object) -> np.ndarray:
        T, Tt, p = o.T_world_camera, o.T_world_camera_true, o.points_camera  # type: ignore[attr-defined]
        return (p @ T[:3, :3].T + T[:3, 3]) - (p @ Tt[:3, :3].T + Tt[:3, 3])

    e_raw, e_reg = error(raw).mean(axis=0), error(reg).mean(axis=0)
    assert np.linalg.norm(e_raw) > 0.01
    assert abs(e_reg[2]) < 0.001 and np.linalg.norm(e_reg) < 0.5 * np.linalg.norm(e_raw)
    assert reg.table_fit.tilt_deg == pytest.approx(
        _yaw_only(raw.T_world_camera[:3, :3], raw.T_world_camera_true[:3, :3]), abs=0.05
    )
    exact = cam.observe(d, n_points=None, noise=NO_NOISE, table_registration=TableRegistration())
    np.testing.assert_array_equal(exact.T_world_camera, exact.T_world_camera_true)
    assert exact.table_fit is not None and not exact.table_fit.applied


def test_the_pipeline_puts_every_cloud_in_the_refined_frame() -> None:
    """`observe_scene` with the refinement: the target's and the neighbour's clouds move by the
    same rigid correction, and the evaluation takes it as a setting (`EvalConfig.camera_refine`)."""
    from fpte.bps import BasisPointSet, BpsConfig
    from fpte.experiments.evaluate import EvalConfig
    from fpte.pipeline.observation import observe_scene

    objs = (ObjectPlacement("mug_01", xy=(0.62, 0.0)), ObjectPlacement("box_02", xy=(0.62, 0.2)))
    sc = build_scene(SceneConfig(objects=objs, seed=3))
    basis = BasisPointSet.from_config(BpsConfig(n_points=64))
    noise = replace(draw_camera(np.random.default_rng(5)), calibration_rotation=(0.02, -0.01, 0.0))
    a = observe_scene(sc, sc.new_data(), basis, rng=np.random.default_rng(1), noise=noise)
    b = observe_scene(
        sc, sc.new_data(), basis, rng=np.random.default_rng(1), noise=noise, camera_refine="table"
    )
    assert len(a.obstacle_points_world) == len(b.obstacle_points_world) > 0
    # one rigid transform maps both clouds: fitted on the target's, it carries the neighbour's
    src, dst = a.points_world, b.points_world
    ca, cb = src.mean(axis=0), dst.mean(axis=0)
    U, _, Vt = np.linalg.svd((src - ca).T @ (dst - cb))
    R = Vt.T @ np.diag([1.0, 1.0, np.linalg.det(Vt.T @ U.T)]) @ U.T
    moved = (a.obstacle_points_world - ca) @ R.T + cb
    np.testing.assert_allclose(moved, b.obstacle_points_world, atol=1e-6)
    assert np.abs(dst - src).max() > 0.002  # it did move them
    assert EvalConfig(camera_refine="table").camera_refine == "table"
    with pytest.raises(ConfigError):
        EvalConfig(camera_refine="icp")

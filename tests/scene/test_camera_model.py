"""The real-camera model: what each error does to a cloud, measured against the true surface."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist

from fpte.errors import ConfigError
from fpte.scene.camera import DepthCamera
from fpte.scene.randomization import (
    CAMERA_NOISE_SIZE,
    NO_NOISE,
    CameraNoise,
    RandomizationConfig,
    draw_camera,
    draw_randomization,
)
from fpte.scene.scene import Scene, build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig
from fpte.scene.sensor_model import corrupt_depth, depth_edges, leak_mask, smooth_field

NO_CALIB = CameraNoise()  # the nominal sensor, exact extrinsics


@pytest.fixture(scope="module")
def scene() -> Scene:
    # the target and a neighbour behind it (seen from the camera), so the mask can leak onto it
    objs = (ObjectPlacement("mug_01", xy=(0.62, 0.0)), ObjectPlacement("box_02", xy=(0.50, 0.0)))
    return build_scene(SceneConfig(objects=objs, seed=3))


def _truth(scene: Scene) -> np.ndarray:
    return DepthCamera(scene).observe(scene.new_data(), n_points=None, noise=NO_NOISE).points_world


def test_a_perfect_camera_is_the_noise_free_path(scene: Scene) -> None:
    cam, d = DepthCamera(scene), scene.new_data()
    a = cam.observe(d, n_points=None, noise=NO_NOISE)
    b = cam.observe(d, n_points=None, depth_noise_std=0.0)
    np.testing.assert_array_equal(a.points_world, b.points_world)
    assert a.n_leaked == 0 and a.n_flying == 0 and len(a.points_world) == a.n_visible
    np.testing.assert_array_equal(a.T_world_camera, a.T_world_camera_true)


def test_the_nominal_camera_against_the_true_surface(scene: Scene) -> None:
    """Chamfer (cloud -> true visible surface): the bulk within the noise, the tail from flying
    and leaked pixels; a few percent of the points are not the object's; holes lose points."""
    truth = cKDTree(_truth(scene))
    obs = DepthCamera(scene).observe(
        scene.new_data(), n_points=None, rng=np.random.default_rng(4), noise=NO_CALIB
    )
    dist, _ = truth.query(obs.points_world)
    n = len(obs.points_world)
    leaked, flying = obs.n_leaked / n, obs.n_flying / n
    assert 0.0002 < float(np.median(dist)) < 0.003  # ~1 mm at 0.8 m: 1.5 mm x 0.8^2 white + field
    # flying / leaked points off the surface that the cleanup keeps (next to it: leaked table
    # pixels at the base, flying pixels within a cluster radius of the edge)
    assert float(np.percentile(dist, 99)) > 0.004
    assert 0.005 < leaked < 0.2 and 0.005 < flying < 0.2
    assert n < obs.n_visible + obs.n_leaked  # holes
    perfect = DepthCamera(scene).observe(scene.new_data(), n_points=None, noise=NO_NOISE)
    assert float(np.max(truth.query(perfect.points_world)[0])) < 1e-9


def test_the_outlier_removal_takes_off_the_far_tail(scene: Scene) -> None:
    """The robot's cleanup (statistical outlier removal) removes most far points (flying pixels,
    leaked background) and few surface points."""
    truth = cKDTree(_truth(scene))
    cam, d = DepthCamera(scene), scene.new_data()
    raw = cam.observe(
        d, n_points=None, rng=np.random.default_rng(4), noise=replace(NO_CALIB, outlier_std_ratio=0.0)
    )
    clean = cam.observe(d, n_points=None, rng=np.random.default_rng(4), noise=NO_CALIB)
    far_raw = truth.query(raw.points_world)[0] > 0.01
    far_clean = truth.query(clean.points_world)[0] > 0.01
    assert far_clean.sum() < 0.5 * far_raw.sum()
    assert len(clean.points_world) > 0.85 * len(raw.points_world)


def test_the_mask_leaks_onto_the_table_and_the_neighbour(scene: Scene) -> None:
    """The mask leaks onto the table and the box behind; the clustering takes off the box's
    leaked pixels (12 cm behind the mug: another cluster) and keeps the table's at the base."""
    cam = DepthCamera(scene)
    leaky = replace(NO_CALIB, mask_leak=0.9)
    for clusters in (False, True):
        obs = cam.observe(
            scene.new_data(), n_points=None, rng=np.random.default_rng(5), noise=leaky, clusters=clusters
        )
        assert obs.mask is not None
        hit = obs.geom_ids[obs.mask & ~np.isin(obs.geom_ids, scene.object_geoms[0])]
        assert np.isin(hit, scene.table_geoms).any()
        assert np.isin(hit, scene.object_geoms[1]).any() == (not clusters)
    none = cam.observe(
        scene.new_data(), n_points=None, rng=np.random.default_rng(5), noise=replace(NO_CALIB, mask_leak=0.0)
    )
    assert none.n_leaked == 0


def test_the_calibration_error_moves_the_cloud_rigidly(scene: Scene) -> None:
    cam, d = DepthCamera(scene), scene.new_data()
    # the error model alone, without the robot's refinement against the table
    # (tests/scene/test_table_registration.py)
    base = cam.observe(d, n_points=None, noise=NO_NOISE, table_registration=None)
    t = (0.003, -0.004, 0.0)
    moved = cam.observe(
        d, n_points=None, noise=replace(NO_NOISE, calibration_translation=t), table_registration=None
    )
    np.testing.assert_allclose(
        moved.points_world - base.points_world,
        np.tile(base.T_world_camera[:3, :3] @ t, (len(base.points_world), 1)),
        atol=1e-9,
    )
    rot = cam.observe(
        d,
        n_points=None,
        noise=replace(NO_NOISE, calibration_rotation=(math.radians(1.0), 0.0, 0.0)),
        table_registration=None,
    )
    shift = np.linalg.norm(rot.points_world - base.points_world, axis=1)
    depth = base.points_camera[:, 2]
    # a 1 degree tilt moves a point at depth z by about z * 1.75 cm / m (the lever arm)
    np.testing.assert_allclose(
        shift, np.linalg.norm(base.points_camera[:, 1:], axis=1) * math.radians(1.0), rtol=0.02
    )
    assert 0.012 < float(np.median(shift)) < 0.016 and float(depth.mean()) > 0.7
    np.testing.assert_allclose(rot.T_world_camera_true, base.T_world_camera)


def test_observations_are_seeded(scene: Scene) -> None:
    cam, d = DepthCamera(scene), scene.new_data()
    noise = draw_camera(np.random.default_rng(9))
    a = cam.observe(d, n_points=512, rng=np.random.default_rng(1), noise=noise)
    b = cam.observe(d, n_points=512, rng=np.random.default_rng(1), noise=noise)
    c = cam.observe(d, n_points=512, rng=np.random.default_rng(2), noise=noise)
    np.testing.assert_array_equal(a.points_world, b.points_world)
    assert not np.allclose(a.points_world, c.points_world)


# ----------------------------------------------------------------------------- the image model


def _plane(
    depth_m: float, h: int = 120, w: int = 160, tilt_deg: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    f = 150.0
    u, v = np.meshgrid(np.arange(w) - (w - 1) / 2, np.arange(h) - (h - 1) / 2)
    rays = np.stack([u / f, v / f, np.ones_like(u, dtype=float)], -1)
    # plane through (0, 0, depth) with normal tilted about the camera's y axis
    n = np.array([math.sin(math.radians(tilt_deg)), 0.0, -math.cos(math.radians(tilt_deg))])
    depth = (n @ np.array([0.0, 0.0, depth_m])) / (rays @ n)
    return depth, rays


def test_depth_noise_grows_with_depth_squared_and_the_field_is_correlated() -> None:
    white = replace(NO_NOISE, depth_noise_std=0.002)
    stds = []
    for z in (0.5, 1.0):
        depth, rays = _plane(z)
        out = corrupt_depth(depth, rays, white, np.random.default_rng(0)).depth
        stds.append(float(np.std(out - depth)))
    assert stds[1] / stds[0] == pytest.approx(4.0, rel=0.1)
    assert stds[1] == pytest.approx(0.002, rel=0.05)
    depth, rays = _plane(1.0)

    def neighbour_corr(noise: CameraNoise) -> float:
        e = corrupt_depth(depth, rays, noise, np.random.default_rng(1)).depth - depth
        return float(np.corrcoef(e[:, :-1].ravel(), e[:, 1:].ravel())[0, 1])

    assert abs(neighbour_corr(white)) < 0.05
    assert neighbour_corr(replace(NO_NOISE, correlated_noise_std=0.002, correlated_scale_px=20.0)) > 0.9
    f = smooth_field((120, 160), 20.0, np.random.default_rng(0))
    assert abs(float(f.mean())) < 1e-9 and float(f.std()) == pytest.approx(1.0)


def test_holes_are_more_at_grazing_incidence() -> None:
    noise = replace(NO_NOISE, dropout=0.01, grazing_dropout=0.8)
    lost = []
    for tilt in (0.0, 75.0):
        depth, rays = _plane(0.8, tilt_deg=tilt)
        depth = np.where((depth > 0) & (depth < 3.0), depth, 0.0)
        out = corrupt_depth(depth, rays, noise, np.random.default_rng(0))
        lost.append(float(out.holes.sum()) / float((depth > 0).sum()))
    assert lost[0] == pytest.approx(0.01, abs=0.005)
    assert lost[1] > 0.25


def test_flying_pixels_lie_between_the_two_sides_of_an_edge() -> None:
    depth, rays = _plane(0.8)
    depth[:, 80:] = 1.0  # a step: near on the left, far on the right
    noise = replace(NO_NOISE, flying_pixel_prob=0.9)
    out = corrupt_depth(depth, rays, noise, np.random.default_rng(0))
    edge, far = depth_edges(depth, 0.01)
    assert edge[:, 79:81].all() and edge.sum() == 2 * depth.shape[0]
    np.testing.assert_allclose(far[:, 79], 1.0)
    z = out.depth[out.flying]
    assert out.flying.sum() > 0.8 * edge.sum() and np.all((z >= 0.8) & (z <= 1.0))
    assert np.array_equal(out.depth[~edge], depth[~edge])


def test_the_mask_leaks_only_into_its_border_band() -> None:
    mask = np.zeros((60, 60), bool)
    mask[20:40, 20:40] = True
    grown = leak_mask(
        mask, np.ones_like(mask), replace(NO_NOISE, mask_leak_px=2, mask_leak=0.5), np.random.default_rng(0)
    )
    assert (grown & mask).sum() == mask.sum()
    added = grown & ~mask
    band = np.zeros_like(mask)
    band[18:42, 18:42] = True
    assert added.any() and not (added & ~band).any()
    assert 0.2 < added.sum() / (band & ~mask).sum() < 0.8


# ----------------------------------------------------------------------------- the parameters


def test_the_draw_is_stored_and_spans_the_calibration_error() -> None:
    draws = [draw_camera(np.random.default_rng([3, i])) for i in range(2000)]
    t = np.array([d.calibration_translation for d in draws])
    r = np.array([d.calibration_rotation for d in draws])
    assert float(np.sqrt((t**2).sum(1).mean())) == pytest.approx(0.005, rel=0.05)
    assert math.degrees(float(np.sqrt((r**2).sum(1).mean()))) == pytest.approx(1.0, rel=0.05)
    for d in draws[:50]:
        v = d.to_vector()
        assert v.shape == (CAMERA_NOISE_SIZE,)
        back = CameraNoise.from_vector(v)
        np.testing.assert_allclose(back.to_vector(), v)
    # data generation draws the same model inside the scene's randomization
    rand = draw_randomization(RandomizationConfig(), np.random.default_rng(0))
    assert isinstance(rand.camera, CameraNoise) and rand.camera != NO_CALIB
    assert draw_randomization(RandomizationConfig(enabled=False), np.random.default_rng(0)).camera == NO_NOISE


@pytest.mark.parametrize(
    "bad",
    [
        {"depth_noise_std": -0.001},
        {"dropout": 1.0},
        {"mask_leak_px": 2.5},
        {"calibration_translation": (0.2, 0.0, 0.0)},
        {"correlated_scale_px": 0.0},
    ],
)
def test_bad_camera_parameters_raise(bad: dict[str, object]) -> None:
    with pytest.raises(ConfigError):
        CameraNoise(**bad)  # type: ignore[arg-type]


def test_the_clustering_cuts_a_flying_streak_to_a_far_background() -> None:
    """An evaluation scene (the `fpte eval --objects test` scene 0) whose cloud the outlier
    removal alone left 2.6 m across (flying pixels and leaked floor pixels 1.9 m behind the
    bottle): with the clustering it is within the object's extent, and keeps the object."""
    from fpte.scene.scene_config import CameraConfig, TableConfig

    cfg = SceneConfig(
        table=TableConfig(height=0.6),
        objects=(ObjectPlacement("bottle_04"),),
        camera=CameraConfig(pos=(1.25, 0.0, 1.15), lookat=(0.62, 0.0, 0.62)),
        seed=1006001719,
    )
    scene = build_scene(cfg)
    cam, d = DepthCamera(scene), scene.new_data()
    diag = float(np.linalg.norm(scene.objects[0].extents()))
    truth = np.isin(cam.depth_and_segmentation(d)[1], scene.object_geoms[0])

    def width(obs: object) -> float:
        return float(pdist(np.unique(obs.points_world, axis=0)).max())  # type: ignore[attr-defined]

    kw = {"n_points": None, "noise": CameraNoise()}
    raw = cam.observe(d, rng=np.random.default_rng(1006001719), clusters=False, **kw)  # type: ignore[arg-type]
    clean = cam.observe(d, rng=np.random.default_rng(1006001719), **kw)  # type: ignore[arg-type]
    assert width(raw) > diag + 1.0
    assert width(clean) <= diag + 0.02
    assert raw.mask is not None and clean.mask is not None
    assert (clean.mask & truth).sum() >= 0.95 * (raw.mask & truth).sum()

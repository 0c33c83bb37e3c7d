"""Domain randomization: seeded draws inside their ranges, applied to the compiled scene, and
the camera noise model."""

from __future__ import annotations

import numpy as np
import pytest

from fpte.errors import ConfigError
from fpte.scene import CameraNoise, RandomizationConfig, apply_camera_noise, draw_randomization
from fpte.scene.objects import get_object
from fpte.scene.randomization import randomize_object, randomize_table, randomized_mass
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig, TableConfig


def test_draws_are_seeded_and_inside_the_ranges() -> None:
    cfg = RandomizationConfig()
    a = [draw_randomization(cfg, np.random.default_rng([7, i])) for i in range(2000)]
    b = [draw_randomization(cfg, np.random.default_rng([7, i])) for i in range(3)]
    assert a[:3] == b
    scale = np.array([r.density_scale for r in a])
    assert scale.min() >= 0.7 and scale.max() <= 1.4
    assert scale.max() > 1.35 and scale.min() < 0.72  # the whole range is used
    # log-uniform: the median is the geometric mean of the bounds
    assert np.median(scale) == pytest.approx(np.sqrt(0.7 * 1.4), rel=0.05)
    # the mass is the object's own (density x volume) times the scale, clipped to the range
    mug = get_object("mug_01")
    masses = np.array([randomized_mass(mug, r) for r in a])
    np.testing.assert_allclose(masses, np.clip(mug.mass() * scale, 0.03, 0.5))
    tiny = get_object("coin_01")
    assert tiny.mass() < 0.03 and randomized_mass(tiny, a[0]) == pytest.approx(0.03)
    for name, (lo, hi) in (("object_friction", (0.3, 0.9)), ("table_friction", (0.3, 0.8))):
        v = np.array([getattr(r, name) for r in a])
        assert v.min() >= lo and v.max() <= hi and v.max() - v.min() > 0.9 * (hi - lo)
    drop = np.array([r.camera.dropout for r in a])
    assert 0.0 <= drop.min() and drop.max() <= 0.04
    leak_px = {r.camera.mask_leak_px for r in a}
    assert leak_px == {1, 2}
    with pytest.raises(ConfigError):
        RandomizationConfig(mass_range=(0.5, 0.1))


def test_randomized_scene_compiles_with_the_drawn_values() -> None:
    r = draw_randomization(RandomizationConfig(), np.random.default_rng(3))
    spec = randomize_object(get_object("mug_01"), r)
    cfg = SceneConfig(table=randomize_table(TableConfig(), r), objects=(ObjectPlacement("mug_01"),))
    scene = build_scene(cfg, user_objects={"mug_01": spec})
    m = scene.model
    assert m.body_mass[scene.object_body_ids[0]] == pytest.approx(
        randomized_mass(get_object("mug_01"), r), rel=1e-6
    )
    np.testing.assert_allclose(m.geom_friction[scene.object_geoms[0], 0], r.object_friction)
    np.testing.assert_allclose(m.geom_friction[scene.table_geoms[0], 0], r.table_friction)
    # priorities make those the coefficients MuJoCo uses: the table's against the object, the
    # hand's (fpte.sim.materials) against the object and the table (hand > table > object)
    assert m.geom_priority[scene.table_geoms[0]] > m.geom_priority[scene.object_geoms[0][0]]
    assert m.geom_priority[scene.hand_geoms].min() > m.geom_priority[scene.table_geoms[0]]


def test_camera_noise_moves_points_along_rays_and_drops_a_fraction() -> None:
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(20000, 3))
    dirs[:, 2] = np.abs(dirs[:, 2]) + 1.0
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    pts = dirs * 0.8
    out = apply_camera_noise(pts, CameraNoise(depth_noise_std=0.0, dropout=0.2), np.random.default_rng(1))
    assert len(out) / len(pts) == pytest.approx(0.8, abs=0.01)
    noisy = apply_camera_noise(pts, CameraNoise(depth_noise_std=0.003, dropout=0.0), np.random.default_rng(1))
    r = np.linalg.norm(noisy, axis=1)
    assert np.std(r - 0.8) == pytest.approx(0.003 * 0.8**2, rel=0.05)  # std at 1 m x range^2
    np.testing.assert_allclose(noisy / r[:, None], dirs, atol=1e-12)  # directions kept
    few = apply_camera_noise(pts[:20], CameraNoise(dropout=0.89, min_points=16), np.random.default_rng(2))
    assert len(few) >= 16
    with pytest.raises(ConfigError):
        CameraNoise(dropout=1.0)

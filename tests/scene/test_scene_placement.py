"""Placing several objects: footprints apart, the first placement drawn as before, a crowded
one drawn again deterministically from the seed (largest footprint first), an impossible one a
one-line `SceneError`."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fpte.errors import SceneError
from fpte.robot import RobotModel
from fpte.scene import scene as scene_module
from fpte.scene.objects import get_object
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, PlacementConfig, SceneConfig

# three objects the in-order draw of this seed cannot place (the hammer finds no room last)
CROWDED = ("capsule_03", "bottle_04", "hammer_02")
CROWDED_SEED = 1874860573


def _cfg(names: tuple[str, ...], seed: int, **placement: object) -> SceneConfig:
    return SceneConfig(
        objects=tuple(ObjectPlacement(n) for n in names),
        placement=replace(PlacementConfig(), **placement),  # type: ignore[arg-type]
        seed=seed,
        settle_time=0.1,
    )


def _radii(cfg: SceneConfig) -> list[float]:
    return [float(get_object(o.name).footprint_radius()) for o in cfg.objects]


def _apart(cfg: SceneConfig, poses: list[tuple[tuple[float, float], float]], radii: list[float]) -> bool:
    sep = cfg.placement.min_separation
    for i in range(len(poses)):
        for j in range(i):
            (xi, yi), (xj, yj) = poses[i][0], poses[j][0]
            if np.hypot(xi - xj, yi - yj) <= radii[i] + radii[j] + sep:
                return False
    return True


def test_crowded_placement_is_drawn_again_from_the_seed() -> None:
    cfg = _cfg(CROWDED, CROWDED_SEED)
    radii = _radii(cfg)
    with pytest.raises(scene_module._Crowded):  # the first, in-order placement fails
        scene_module._place_in_order(cfg, radii, [0, 1, 2], np.random.default_rng(cfg.seed))
    poses = scene_module._place_objects(cfg, radii, np.random.default_rng(cfg.seed))
    assert _apart(cfg, poses, radii)
    p = cfg.placement
    for (x, y), yaw in poses:
        assert p.x_range[0] <= x <= p.x_range[1] and p.y_range[0] <= y <= p.y_range[1]
        assert -np.pi <= yaw <= np.pi
    # a deterministic function of the seed
    assert poses == scene_module._place_objects(cfg, radii, np.random.default_rng(cfg.seed))


def test_a_placement_that_fits_is_the_in_order_draw() -> None:
    """One object: its xy, then its yaw, are the seed's first three draws (the default table's
    scenes are placed as before)."""
    cfg = _cfg(("box_01",), 7)
    ((xy, yaw),) = scene_module._place_objects(cfg, _radii(cfg), np.random.default_rng(7))
    rng = np.random.default_rng(7)
    p = cfg.placement
    assert xy == (rng.uniform(*p.x_range), rng.uniform(*p.y_range))
    assert yaw == rng.uniform(-np.pi, np.pi)


def test_fixed_objects_are_avoided_whatever_their_order() -> None:
    cfg = SceneConfig(
        objects=(ObjectPlacement("box_01"), ObjectPlacement("box_02", xy=(0.61, 0.0), yaw=0.0)),
        placement=PlacementConfig(x_range=(0.55, 0.67), y_range=(-0.12, 0.12)),
        seed=3,
    )
    radii = _radii(cfg)
    for seed in range(20):
        poses = scene_module._place_objects(cfg, radii, np.random.default_rng(seed))
        assert poses[1] == ((0.61, 0.0), 0.0)
        assert _apart(cfg, poses, radii)


def test_impossible_placement_is_one_scene_error() -> None:
    cfg = _cfg(("hammer_02",) * 4, 0, x_range=(0.6, 0.62), y_range=(-0.02, 0.02))
    with pytest.raises(SceneError, match="could not place 4 objects apart") as e:
        scene_module._place_objects(cfg, _radii(cfg), np.random.default_rng(0))
    assert "\n" not in str(e.value)


def test_crowded_scene_builds(robot: RobotModel) -> None:
    sc = build_scene(_cfg(CROWDED, CROWDED_SEED), robot=robot)
    assert sc.n_objects == 3
    radii = _radii(_cfg(CROWDED, CROWDED_SEED))
    d = sc.new_data()
    xy = [sc.object_pose(d, i)[:2, 3] for i in range(3)]
    for i in range(3):
        for j in range(i):
            assert np.linalg.norm(xy[i] - xy[j]) > radii[i] + radii[j]

"""Data generation in other environments (`GenerationConfig.environments`): each scene stands
in an environment drawn from its seed, built as `fpte eval` builds it, planned from the start
posture chosen for it; the names parse and round-trip."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fpte.data.generate import GenerationConfig, SceneGenerator, scene_environment
from fpte.errors import ConfigError
from fpte.scene.environment import Environment
from fpte.scene.scene_config import SHELVES, get_shelf

ENVS = ("shelf:tall", "table:0.9", "shelf:0.30x0.40")


def test_each_scene_stands_in_its_drawn_environment_and_plans_from_its_start() -> None:
    cfg = GenerationConfig(objects="train", grasps_per_scene=4, planner="teleport", seed=3, environments=ENVS)
    gen = SceneGenerator(cfg)
    drawn = [scene_environment(cfg, i) for i in range(12)]
    assert {e.spec for e in drawn} == {Environment.parse(e).spec for e in ENVS}  # every one is drawn
    assert drawn == [scene_environment(cfg, i) for i in range(12)]  # a function of the seed
    for i in (0, 1, 2, 3):
        env = drawn[i]
        p = gen.prepare(i)
        scene = p.scene
        assert scene.table_top_z == pytest.approx(env.table_height)
        assert scene.config.camera == env.scene_config([p.name], p.name, 0).camera
        if env.shelf is not None:
            assert {scene.model.geom(int(g)).name for g in scene.obstacle_geoms} >= {
                "obstacle_shelf_top",
                "obstacle_shelf_back",
            }
            x0, x1 = get_shelf(env.shelf).placement().x_range
            assert x0 - 0.02 <= p.obs.points_world[:, 0].mean() <= x1 + 0.06  # the object is inside
        # the plans start where the scene's robot starts (chosen for the table and shelf)
        np.testing.assert_array_equal(
            p.plan.trajectories[:, 0], np.broadcast_to(scene.start, p.plan.trajectories[:, 0].shape)
        )


def test_without_environments_every_scene_is_the_plain_table() -> None:
    cfg = GenerationConfig(objects="train", grasps_per_scene=4, planner="teleport", seed=3)
    assert scene_environment(cfg, 0) is None
    p = SceneGenerator(cfg).prepare(0)
    assert p.scene.table_top_z == pytest.approx(0.6) and len(p.scene.obstacle_geoms) == 0
    np.testing.assert_array_equal(p.T_wo[:3, :3], np.eye(3))  # the reference camera's frame


def test_bad_environments_are_refused() -> None:
    for bad in ("kitchen", "shelf:", "shelf:attic", "table:high", "shelf:0.1x0.3", "shelf:0.3x2"):
        with pytest.raises(ConfigError):
            Environment.parse(bad)
    with pytest.raises(ConfigError, match="one object per scene"):
        GenerationConfig(environments=("clutter:3",)).validate()


@settings(max_examples=40, deadline=None)
@given(
    height=st.floats(0.3, 1.0, allow_nan=False).map(lambda h: round(h, 3)),
    shelf=st.one_of(
        st.none(),
        st.sampled_from(sorted(SHELVES)),
        st.tuples(st.floats(0.15, 1.0), st.floats(0.25, 0.8)).map(lambda t: f"{t[0]:.3f}x{t[1]:.3f}"),
    ),
    clutter=st.integers(1, 6),
)
def test_an_environment_reads_back_from_its_name(height: float, shelf: str | None, clutter: int) -> None:
    env = Environment.named(height, shelf, clutter)
    assert Environment.parse(env.spec) == env


@settings(max_examples=60, deadline=None)
@given(st.text(max_size=30))
def test_any_text_parses_or_is_refused_with_a_config_error(text: str) -> None:
    try:
        env = Environment.parse(text)
    except ConfigError:
        return
    assert Environment.parse(env.spec) == env


def test_distillation_observations_cycle_through_the_environments() -> None:
    from fpte.cli.distill import observe_objects

    mixed = observe_objects("train", 2, 0, environments=("table", "shelf:tall"))
    plain = observe_objects("train", 2, 0)
    np.testing.assert_array_equal(mixed[0], plain[0])  # scene 0 on the table either way
    assert not np.array_equal(mixed[1], plain[1])  # scene 1 seen in the shelf


def test_an_observation_whose_object_does_not_rest_is_placed_again(monkeypatch: pytest.MonkeyPatch) -> None:
    import fpte.scene.scene as scene_module
    from fpte.cli.distill import observe_objects
    from fpte.errors import SceneError

    real, calls = scene_module.build_scene, []

    def rolls_once(*args: object, **kwargs: object) -> object:
        calls.append(1)
        if len(calls) == 1:
            raise SceneError("objects not at rest where placed")
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(scene_module, "build_scene", rolls_once)
    bps = observe_objects("train", 1, 0)
    assert bps.shape[0] == 1 and np.isfinite(bps).all() and len(calls) == 2
    def always_rolls(*args: object, **kwargs: object) -> object:
        raise SceneError("objects not at rest where placed")

    monkeypatch.setattr(scene_module, "build_scene", always_rolls)
    with pytest.raises(SceneError):
        observe_objects("train", 1, 0)

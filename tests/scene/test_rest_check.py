"""A placement reaches the camera only once its object is at rest."""

from __future__ import annotations

import pytest

from fpte.errors import SceneError
from fpte.scene.objects import ObjectSpec
from fpte.scene.objects.object_spec import ObjectPart
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig


def _top_heavy() -> ObjectSpec:
    """A 1 cm thin post with a heavy block overhanging one side at its top: its centre of mass
    lies outside its footprint, so gravity tips it over as soon as it is released."""
    return ObjectSpec(
        name="top_heavy",
        parts=(
            ObjectPart.box((0.005, 0.005, 0.06), (0.0, 0.0, 0.06)),
            ObjectPart.box((0.04, 0.02, 0.01), (0.04, 0.0, 0.125)),
        ),
    ).recentered()


def test_toppling_placement_is_redrawn_then_refused() -> None:
    spec = _top_heavy()
    user = {spec.name: spec}
    with pytest.raises(SceneError, match="not at rest"):  # explicit pose: nothing to redraw
        build_scene(
            SceneConfig(objects=(ObjectPlacement(spec.name, xy=(0.62, 0.0), yaw=0.0),)), user_objects=user
        )
    with pytest.raises(SceneError, match=r"after 6 placement\(s\)"):  # sampled: redrawn, still topples
        build_scene(SceneConfig(objects=(ObjectPlacement(spec.name),)), user_objects=user)


def test_stable_object_is_accepted_at_rest() -> None:
    s = build_scene(SceneConfig(objects=(ObjectPlacement("box_01"),)))
    assert s.placement_redraws == 0
    assert s.rest_tilt_deg[0] < 1.0 and s.rest_speed[0] < 0.01


def test_small_flat_object_is_accepted() -> None:
    """A 2 cm chip, 8 mm thick: its contact jitter turns it at ~0.1 rad/s, which at its own 1 cm
    reach is 1 mm/s (at rest); counted at 10 cm, as before, it read as rolling and was refused."""
    import trimesh

    hull = trimesh.creation.icosphere(subdivisions=1)
    hull.apply_scale([0.01, 0.01, 0.004])
    chip = ObjectSpec(name="chip", parts=(ObjectPart.convex_mesh(hull.convex_hull.vertices),), density=500.0)
    for seed in range(3):
        s = build_scene(
            SceneConfig(objects=(ObjectPlacement("chip"),), seed=seed), user_objects={"chip": chip}
        )
        assert s.placement_redraws == 0 and s.rest_drift[0] < 0.002
        assert s.rest_speed[0] < 0.01

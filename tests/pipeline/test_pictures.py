"""Decision pictures: the colour scale, the markers' geometry, and that markers are drawn."""

from __future__ import annotations

import numpy as np
import pytest

from fpte.errors import FpteError
from fpte.grasp import Grasps
from fpte.pipeline.decision import Decision
from fpte.pipeline.observation import Observation
from fpte.pipeline.pictures import COLLISION_RGBA, decision_overlay, score_rgba
from fpte.scene.render import Overlay


def test_score_colours_run_red_to_green_and_nan_is_grey() -> None:
    c = score_rgba(np.array([0.0, 0.5, 1.0, np.nan]))
    assert c[0, 0] > 0.8 and c[0, 1] < 0.3  # red
    assert c[1, 0] > 0.8 and c[1, 1] > 0.8  # yellow
    assert c[2, 0] < 0.2 and c[2, 1] > 0.8  # green
    assert np.allclose(c[3, :3], 0.6)
    assert np.all(np.diff(c[:3, 1] - c[:3, 0]) > 0)  # greener as the score rises


def _decision(K: int = 5) -> tuple[Observation, Decision]:
    rng = np.random.default_rng(0)
    T = np.tile(np.eye(4), (K, 1, 1))
    T[:, :3, 3] = rng.uniform(-0.1, 0.1, (K, 3))
    ends = T.copy()
    ends[1:3, :3, 3] += 0.03  # two trajectories stopped 5 cm short
    th = np.zeros((K, 16))
    targets, evaluated = Grasps.create(T, th, th), Grasps.create(ends, th, th)
    T_wo = np.eye(4)
    T_wo[:3, 3] = (0.6, 0.0, 0.8)
    obs = Observation(np.zeros((10, 3)), T_wo, np.zeros((10, 3)), np.zeros(4096, np.float32), 0.75)
    free = np.ones(K, bool)
    free[4] = False
    d = Decision(
        strategy="fpte",
        index=2,
        trajectory=None,
        dt=0.02,
        theta_grasp=None,
        score=0.9,
        abstained=False,
        reason="",
        proposals=targets,
        evaluated=evaluated,
        scores=np.linspace(0, 1, K),
        planned=np.ones(K, bool),
        reached=np.array([True, False, False, True, True]),
        collision_free=free,
        plan_calls=1,
    )
    return obs, d


def test_overlay_marks_targets_terminals_and_stopped_short_lines() -> None:
    obs, d = _decision()
    ov = decision_overlay(obs, d)
    K = 5
    assert ov.centers.shape == (2 * K, 3)
    # targets and terminal positions in the world frame
    assert np.allclose(ov.centers[:K], d.proposals.to_world(obs.T_world_object)[:, :3, 3])
    assert np.allclose(ov.centers[K:], d.evaluated.to_world(obs.T_world_object)[:, :3, 3])
    assert ov.radii[K + 2] > ov.radii[K + 1]  # the chosen one is larger
    assert np.allclose(ov.rgba[K + 4], COLLISION_RGBA)  # in collision: black
    assert ov.segments is not None and len(ov.segments) == 2  # only the two that stopped short


def test_overlay_checks_its_shapes() -> None:
    with pytest.raises(FpteError, match="centers"):
        Overlay(np.zeros((3, 3)), np.zeros(2), np.zeros((3, 4)))


def test_markers_are_drawn() -> None:
    from fpte.scene.render import render_rgb
    from fpte.scene.scene import build_scene

    scene = build_scene()
    d = scene.new_data()
    p = scene.object_pose(d)[:3, 3]
    ov = Overlay(p[None] + [0, 0, 0.1], np.array([0.03]), np.array([[1.0, 0.0, 1.0, 1.0]]))
    try:
        plain = render_rgb(scene, d, 160, 120, lookat=tuple(p), view=(0.6, 150, -30))
    except FpteError as exc:  # pragma: no cover - no offscreen GL here
        pytest.skip(str(exc))
    marked = render_rgb(scene, d, 160, 120, lookat=tuple(p), view=(0.6, 150, -30), overlay=ov)
    magenta = (marked[..., 0] > 200) & (marked[..., 1] < 60) & (marked[..., 2] > 200)
    assert (
        magenta.sum() > 20
        and not ((plain[..., 0] > 200) & (plain[..., 1] < 60) & (plain[..., 2] > 200)).any()
    )

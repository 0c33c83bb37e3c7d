"""Pictures of decisions: the cloud with the K targets and the terminal grasps coloured by the
evaluator's score, the executed grasp, and an animation of the chosen trajectory.

Markers: a small grey sphere at each target palm position; a larger sphere at each trajectory's
terminal palm position, coloured from red (score 0) through yellow to green (score 1), black
when the trajectory is in collision; a thin line joins a terminal position to its target when
the trajectory stopped short of it by more than 5 mm.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from fpte.pipeline.decision import Decision
from fpte.pipeline.observation import Observation
from fpte.scene.render import Overlay, make_renderer, render_rgb, save_png

TARGET_RGBA = (0.55, 0.55, 0.6, 0.8)
COLLISION_RGBA = (0.05, 0.05, 0.05, 1.0)
SHORT_OF_TARGET_M = 0.005


def score_rgba(scores: np.ndarray) -> np.ndarray:
    """[K] scores in [0, 1] (NaN: grey) -> [K, 4] colours, red -> yellow -> green."""
    s = np.clip(np.nan_to_num(np.asarray(scores, float), nan=-1.0), -1.0, 1.0)
    r = np.where(s < 0.5, 0.9, 0.9 - 1.6 * (s - 0.5))
    g = np.where(s < 0.5, 0.15 + 1.5 * s, 0.85)
    rgba = np.stack([r, g, np.full_like(s, 0.1), np.ones_like(s)], -1)
    rgba[s < 0] = (0.6, 0.6, 0.6, 1.0)
    return rgba


def decision_overlay(obs: Observation, decision: Decision) -> Overlay:
    """Targets, terminal positions (coloured by score) and the stopped-short lines of a decision."""
    targets = decision.proposals.to_world(obs.T_world_object)[:, :3, 3]
    ends = decision.evaluated.to_world(obs.T_world_object)[:, :3, 3]
    K = len(targets)
    end_rgba = score_rgba(decision.scores)
    end_rgba[~decision.collision_free & decision.path_checked] = COLLISION_RGBA
    centers = np.concatenate([targets, ends])
    radii = np.concatenate([np.full(K, 0.004), np.full(K, 0.007)])
    if decision.index is not None:
        radii[K + decision.index] = 0.012
    rgba = np.concatenate([np.tile(TARGET_RGBA, (K, 1)), end_rgba])
    short = np.linalg.norm(ends - targets, axis=1) > SHORT_OF_TARGET_M
    segs = np.stack([targets[short], ends[short]], 1) if short.any() else None
    seg_rgba = np.tile((0.4, 0.4, 0.45, 0.7), (int(short.sum()), 1)) if short.any() else None
    return Overlay(centers, radii, rgba.astype(float), segs, seg_rgba)


def _closed(decision: Decision, s: float) -> np.ndarray:
    """The chosen trajectory's last waypoint with the hand a fraction ``s`` of the way along the
    cubic closing spline theta_p -> theta_g."""
    assert decision.trajectory is not None and decision.theta_grasp is not None
    q = decision.trajectory[-1].copy()
    H = len(decision.theta_grasp)
    w = 3 * s**2 - 2 * s**3
    q[-H:] = (1 - w) * q[-H:] + w * decision.theta_grasp
    return q


def _look(obs: Observation) -> tuple[float, float, float]:
    c = obs.points_world.mean(0)
    return (float(c[0]), float(c[1]), float(c[2]) + 0.05)


def render_decision(
    scene: object, obs: Observation, decision: Decision, path: str | Path, width: int = 800, height: int = 600
) -> Path:
    """The cloud, the targets and terminal grasps coloured by score; the robot at the chosen
    trajectory's terminal configuration (at its start configuration when nothing is executed)."""
    d = scene.new_data()  # type: ignore[attr-defined]
    if decision.trajectory is not None:
        scene.set_robot_q(d, decision.trajectory[-1])  # type: ignore[attr-defined]
    mujoco.mj_forward(scene.model, d)  # type: ignore[attr-defined]
    img = render_rgb(
        scene,  # type: ignore[arg-type]
        d,
        width,
        height,
        view=(0.75, 150.0, -35.0),
        lookat=_look(obs),
        points=obs.points_world,
        point_radius=0.0025,
        point_rgba=(0.2, 0.45, 0.95, 1.0),
        overlay=decision_overlay(obs, decision),
    )
    save_png(img, path)
    return Path(path)


def render_grasp(
    scene: object, obs: Observation, decision: Decision, path: str | Path, width: int = 640, height: int = 480
) -> Path | None:
    """The executed grasp: the chosen trajectory's terminal configuration with the hand closed
    to theta_g (kinematic; the object where the camera saw it). None when nothing executes."""
    if decision.trajectory is None:
        return None
    d = scene.new_data()  # type: ignore[attr-defined]
    scene.set_robot_q(d, _closed(decision, 1.0))  # type: ignore[attr-defined]
    mujoco.mj_forward(scene.model, d)  # type: ignore[attr-defined]
    img = render_rgb(scene, d, width, height, view=(0.6, 150.0, -25.0), lookat=_look(obs))  # type: ignore[arg-type]
    save_png(img, path)
    return Path(path)


def trajectory_animation(
    scene: object,
    obs: Observation,
    decision: Decision,
    path: str | Path,
    frames: int = 48,
    close_frames: int = 12,
    width: int = 480,
    height: int = 360,
) -> Path | None:
    """An animated GIF of the chosen trajectory (approach waypoints, then the hand closing along
    the cubic spline), drawn kinematically. None when nothing executes."""
    from PIL import Image

    if decision.trajectory is None:
        return None
    traj = decision.trajectory
    idx = np.unique(np.linspace(0, len(traj) - 1, frames).round().astype(int))
    qs = [traj[i] for i in idx] + [_closed(decision, s) for s in np.linspace(0, 1, close_frames)]
    renderer = make_renderer(scene, width, height)  # type: ignore[arg-type]
    d = scene.new_data()  # type: ignore[attr-defined]
    images = []
    try:
        for q in qs:
            scene.set_robot_q(d, q)  # type: ignore[attr-defined]
            mujoco.mj_forward(scene.model, d)  # type: ignore[attr-defined]
            rgb = render_rgb(
                scene,  # type: ignore[arg-type]
                d,
                view=(1.1, 150.0, -25.0),
                lookat=_look(obs),
                renderer=renderer,
            )
            images.append(Image.fromarray(rgb).quantize(colors=128))
    finally:
        renderer.close()
    out = Path(path)
    images[0].save(out, save_all=True, append_images=images[1:] + [images[-1]] * 8, duration=60, loop=0)
    return out

"""The part family of the heuristic: where the cloud is cut, pinches on the true object,
physics, and objects without parts left as they were."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
from grasp_helpers import assert_family_lifts

from fpte.errors import PlanningError
from fpte.grasp import HandKinematics, HeuristicConfig, propose_grasps, propose_grasps_detailed
from fpte.grasp.heuristic import HeuristicProposals
from fpte.grasp.parts import split_parts
from fpte.planning.sdf import geom_signed_distance_world
from fpte.robot import RobotModel
from fpte.scene.camera import DepthCamera
from fpte.scene.pointcloud import object_frame_from_cloud
from fpte.scene.scene import Scene, build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig

TOOLS = ("mallet_01", "hammer_01")  # a train object and a test object, both a head and a handle


def _observed(name: str, robot: RobotModel, yaw: float = 0.4) -> tuple[Scene, np.ndarray, np.ndarray]:
    scene = build_scene(SceneConfig(objects=(ObjectPlacement(name, xy=(0.62, 0.0), yaw=yaw),)), robot=robot)
    pts = DepthCamera(scene).observe(scene.new_data()).points_world
    return scene, pts, object_frame_from_cloud(pts)


@pytest.fixture(scope="module")
def tools(
    robot: RobotModel, hand: HandKinematics
) -> dict[str, tuple[Scene, np.ndarray, np.ndarray, HeuristicProposals]]:
    out = {}
    for name in TOOLS:
        scene, pts, T_wo = _observed(name, robot)
        p = propose_grasps_detailed(
            pts, T_wo, robot, HeuristicConfig(n_grasps=32, seed=0), scene.table_top_z, hand=hand
        )
        out[name] = (scene, pts, T_wo, p)
    return out


def _geom_distances(scene: Scene, x: np.ndarray) -> np.ndarray:
    """Exact signed distances [G, N] of points x [N, 3] to each of the object's geoms."""
    d = scene.new_data()
    mujoco.mj_forward(scene.model, d)
    return np.array([geom_signed_distance_world(scene.model, d, g, x) for g in scene.object_geoms[0]])


def _geom_distance(scene: Scene, x: np.ndarray) -> np.ndarray:
    return _geom_distances(scene, x).min(axis=0)


@pytest.mark.parametrize("name", ("box_01", "cylinder_05", "can_03", "mug_01", "t_handle_01"))
def test_objects_without_parts_are_not_cut(name: str, robot: RobotModel) -> None:
    scene, pts, _ = _observed(name, robot)
    assert split_parts(pts, HeuristicConfig(), scene.table_top_z) is None


@pytest.mark.parametrize("name", TOOLS)
def test_tools_are_cut_into_head_and_handle(name: str, tools) -> None:
    scene, pts, _, _ = tools[name]
    parts = split_parts(pts, HeuristicConfig(), scene.table_top_z)
    assert parts is not None and len(parts.indices) == 2
    idx = np.concatenate(parts.indices)
    assert np.array_equal(np.sort(idx), np.arange(len(pts)))  # a partition of the cloud
    # the cut follows the true parts: each part's points lie on one geom (the head or the
    # handle), and the two parts lie on different geoms
    owner = np.argmin(_geom_distances(scene, pts), axis=0)
    majority = [np.bincount(owner[i], minlength=2).argmax() for i in parts.indices]
    purity = [np.mean(owner[i] == m) for i, m in zip(parts.indices, majority, strict=True)]
    print(f"{name}: parts of {[len(i) for i in parts.indices]} points, purity {np.round(purity, 3)}")
    assert sorted(majority) == [0, 1]
    assert min(purity) >= 0.85


def test_the_whole_object_hull_finds_no_grasp_on_a_hammer(tools, robot: RobotModel) -> None:
    """Without parts, the hull of the cloud and its turned copy (a second head at the handle's
    end) leaves no pinch on a hammer: the family is what makes it graspable."""
    scene, pts, T_wo, _ = tools["hammer_01"]
    with pytest.raises(PlanningError):
        propose_grasps(
            pts, T_wo, robot, HeuristicConfig(n_grasps=16, seed=0, part_grasps=False), scene.table_top_z
        )


@pytest.mark.parametrize("name", TOOLS)
def test_part_pinches_touch_the_true_object(name: str, tools) -> None:
    scene, _, _, p = tools[name]
    assert p.is_part.sum() >= 4
    c = p.contacts_world[p.is_part][p.contact_active[p.is_part]]
    d = _geom_distance(scene, c)
    print(
        f"{name}: {p.is_part.sum()} part pinches, contact distance to the object: max {d.max() * 100:.2f} cm"
    )
    # on the object's surface, within what a single view tells: the unseen back of a part is
    # the seen front turned about the centre of the seen part's bounding box, which lies toward
    # the camera on a lying cylinder, so a pinch may sit up to ~1.5 cm off (the squeeze of
    # theta_g, 1.5 cm past the contacts, closes what is left)
    assert np.all(np.abs(d) < 0.025)


# Under labels v3 (per-pair friction: links and palm 0.3-0.5, a 0.7x margin, 1 g pushes) no
# part pinch of the hammer holds (0 of 13, also without margin and pushes); the mallet's do.
# strict: the day a part pinch of the hammer holds again, this fails and the mark goes.
LIFTING_TOOLS = (
    "mallet_01",
    pytest.param(
        "hammer_01",
        marks=pytest.mark.xfail(strict=True, reason="labels v3: no hammer part pinch holds at v3 friction"),
    ),
)


@pytest.mark.parametrize("name", LIFTING_TOOLS)
def test_part_pinches_lift_in_physics(name: str, tools) -> None:
    """Straight in along the approach axis from 12 cm back, then close and lift: part pinches
    on the true tool hold it through the disturbance phase (no pinch of a hammer existed
    without the family)."""
    scene, _, T_wo, p = tools[name]
    assert_family_lifts(scene, T_wo, p, p.is_part, f"{name} part pinches")


def test_no_parts_no_change(robot: RobotModel) -> None:
    """Where no cut pays, the proposals are bit-identical to those without the family."""
    scene, pts, T_wo = _observed("l_stack_01", robot)
    cfg = HeuristicConfig(n_grasps=8, seed=3, oversample=4)
    on = propose_grasps(pts, T_wo, robot, cfg, scene.table_top_z)
    off = propose_grasps(pts, T_wo, robot, dataclasses.replace(cfg, part_grasps=False), scene.table_top_z)
    np.testing.assert_array_equal(on.to_vector(), off.to_vector())


def test_degenerate_clouds_are_not_cut() -> None:
    """Points on a line or on the table plane span no volume: no part is cut off, no error."""
    t = np.linspace(0, 0.2, 200)
    line = np.stack([0.5 + t, 0.1 * t, 0.65 + 0 * t], 1)
    assert split_parts(line, HeuristicConfig(), table_z=0.6) is None
    rng = np.random.default_rng(0)
    flat = np.column_stack([rng.uniform(0.4, 0.6, 300), rng.uniform(-0.1, 0.1, 300), np.full(300, 0.6)])
    assert split_parts(flat, HeuristicConfig(), table_z=0.6) is None

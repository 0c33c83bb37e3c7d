"""The lift's room in FPTE's choice: only boxes above the cloud count, the room is the script's
replayed lift, and a candidate without room is chosen only when no other is."""

from __future__ import annotations

import numpy as np
import pytest

from fpte.errors import ConfigError
from fpte.pipeline.lift_room_choice import LiftRoomConfig, lift_rooms, overhead_boxes, roomy
from fpte.planning.world_model import WorldModel
from fpte.robot import RobotModel

ROBOT = RobotModel.lbr4_allegro()
BASE = np.eye(4)


def _palm_and_spheres_top(q: np.ndarray) -> tuple[np.ndarray, float]:
    from fpte.robot.kinematics import BatchKinematics

    k = BatchKinematics(ROBOT, BASE).forward(q[None])
    palm, c = k.Ts_world_palm[0, :3, 3], k.spheres_world[0]
    near = np.linalg.norm(c - palm, axis=1) < 0.25  # the hand and wrist, which rise with the palm
    top = float((c[near, 2] + np.asarray(ROBOT.collision_spheres.radii)[near]).max())
    return palm, top


def _world_with_board(z_bottom: float, xy: np.ndarray) -> WorldModel:
    """A table top at z 0..0.02 and a 2 cm board 30 cm square whose bottom is at z_bottom over xy."""
    return WorldModel.from_boxes(
        centers=[[xy[0], xy[1], 0.01], [xy[0], xy[1], z_bottom + 0.01]],
        half_sizes=[[0.5, 0.5, 0.01], [0.15, 0.15, 0.01]],
        names=("table_top", "board"),
    )


def test_only_boxes_above_the_cloud_are_overhead() -> None:
    cloud = np.array([[0.6, 0.0, 0.03], [0.62, 0.01, 0.08]])
    world = _world_with_board(0.3, np.array([0.6, 0.0]))
    lo, hi = overhead_boxes(world, cloud)  # type: ignore[misc]
    assert len(lo) == 1 and lo[0, 2] == pytest.approx(0.3)
    assert overhead_boxes(_world_with_board(0.05, np.array([0.6, 0.0])), cloud) is None  # not above
    assert overhead_boxes(object(), cloud) is None  # a world without boxes


def test_the_room_shrinks_as_the_board_comes_down_and_the_rule_prefers_room() -> None:
    q = ROBOT.q_home.copy()
    palm, top = _palm_and_spheres_top(q)
    cloud = palm + np.array([[0.0, 0.0, -0.12], [0.01, 0.0, -0.10]])  # an object under the hand
    cfg = LiftRoomConfig()
    rooms = []
    for gap in (0.04, 0.07, 0.12):  # the board's bottom this far over the robot's highest sphere
        world = _world_with_board(top + gap, palm[:2])
        boxes = overhead_boxes(world, cloud)
        assert boxes is not None
        rooms.append(float(lift_rooms(ROBOT, BASE, q[None], q[None, 7:], boxes, cloud, cfg)[0]))
    assert rooms[0] < rooms[1] < rooms[2]
    # 4 cm over the hand, the script's 2 cm clearance leaves less than its 3 cm minimum lift
    assert 0.0 < rooms[0] < 0.03 and rooms[2] >= 0.10
    # two candidates, the better-scored one under a low board: the rule prefers the other
    world = _world_with_board(top + 0.04, palm[:2])
    qs = np.stack([q, q])
    prefer = roomy(
        ROBOT, BASE, world, cloud, np.array([0.9, 0.8]), np.array([True, True]), qs, qs[:, 7:],
        LiftRoomConfig(min_room=0.03),
    )  # fmt: skip
    assert prefer is not None and not prefer.any()  # the same hand: neither has 3 cm
    prefer = roomy(
        ROBOT, BASE, world, cloud, np.array([0.9, 0.8]), np.array([True, True]), qs, qs[:, 7:],
        LiftRoomConfig(min_room=0.01),
    )  # fmt: skip
    assert prefer is not None and prefer.all()
    off = roomy(
        ROBOT, BASE, world, cloud, np.ones(2), np.ones(2, bool), qs, qs[:, 7:], LiftRoomConfig(enabled=False)
    )
    assert off is None


def test_choose_takes_the_best_preferred_candidate_or_the_best_when_none_is() -> None:
    from dataclasses import replace

    from fpte.pipeline.strategy import Strategy

    class Plan:
        trajectories = np.zeros((3, 2, ROBOT.n_joints))
        teleported = False

    class S(Strategy):
        name = "test"

        def _decide(self, *a):  # type: ignore[no-untyped-def]
            raise NotImplementedError

    from fpte.grasp import Grasps
    from fpte.pipeline.decision import Decision

    g = Grasps.create(np.tile(np.eye(4), (3, 1, 1)), np.zeros((3, 16)), np.zeros((3, 16)))
    none = Decision(
        strategy="test", index=None, trajectory=None, dt=0.1, theta_grasp=None, score=float("nan"),
        abstained=False, reason="none", proposals=g, evaluated=g, scores=np.array([0.9, 0.7, 0.8]),
        planned=np.ones(3, bool), reached=np.ones(3, bool), collision_free=np.ones(3, bool), plan_calls=1,
        timings={},
    )  # fmt: skip
    s = S.__new__(S)
    s.config = replace(__import__("fpte.pipeline", fromlist=["StrategyConfig"]).StrategyConfig())
    eligible = np.array([True, True, True])
    assert s._choose(none, eligible, Plan(), g).index == 0
    assert s._choose(none, eligible, Plan(), g, prefer=np.array([False, True, True])).index == 2
    assert s._choose(none, eligible, Plan(), g, prefer=np.zeros(3, bool)).index == 0


def test_the_config_is_checked() -> None:
    with pytest.raises(ConfigError):
        LiftRoomConfig(min_room=-0.01)
    with pytest.raises(ConfigError):
        LiftRoomConfig(max_checked=0)


def test_fpte_under_a_low_board_chooses_a_candidate_with_room_and_on_a_table_as_before() -> None:
    """A box in a low shelf, where FPTE's best-scored free candidate has no room to lift (the
    first such placement of a few, for the shipped models): the rule chooses one that has,
    checking all trajectories or best-first alike; without the rule the choice is the one without
    room. On the open table the rule does not run."""
    from dataclasses import replace

    from fpte.bps import BasisPointSet, BpsConfig
    from fpte.pipeline import observe_world
    from fpte.pipeline.components import load_evaluator, make_proposer
    from fpte.pipeline.strategy import StrategyConfig, make_strategy
    from fpte.scene.environment import Environment
    from fpte.scene.scene import build_scene

    ev = load_evaluator("evaluator")
    proposer = make_proposer("diffusion_d8", ROBOT, ev, 2)
    basis = BasisPointSet.from_config(BpsConfig())
    cfg = StrategyConfig(k=64, check_paths="all")
    off_cfg = replace(cfg, lift_room=LiftRoomConfig(enabled=False))

    def decide(env: Environment, seed: int):  # type: ignore[no-untyped-def]
        scene = build_scene(env.scene_config(["box_v01"], "box_v01", seed), robot=ROBOT)
        obs, world = observe_world(scene, scene.new_data(), basis, rng=np.random.default_rng(seed))
        args = (obs, world, scene.start, scene.T_world_base)
        off = make_strategy("fpte", proposer, ev, ROBOT, config=off_cfg).decide(*args, seed=0)
        return scene, obs, world, args, off

    # the open table: the rule does not run and changes nothing
    scene, obs, world, args, off = decide(Environment.named(), 4)
    d = make_strategy("fpte", proposer, ev, ROBOT, config=cfg).decide(*args, seed=0)
    assert "lift_room_s" not in d.timings and off.index == d.index
    def room_of(dec) -> float:  # type: ignore[no-untyped-def]  # the chosen grasp's lift room
        end, theta = dec.trajectory[-1][None], np.asarray(dec.theta_grasp)[None]
        rooms = lift_rooms(ROBOT, scene.T_world_base, end, theta, boxes, obs.points_world, LiftRoomConfig())
        return float(rooms[0])

    # the low shelf: the first placement whose best-scored candidate has no room
    shelf = Environment.named(shelf="0.24x0.40")
    for seed in (4, 0, 1, 2, 3, 5, 6, 7, 8, 9):
        scene, obs, world, args, off = decide(shelf, seed)
        boxes = overhead_boxes(world, obs.points_world)
        assert boxes is not None and off.index is not None
        if room_of(off) < 0.03:
            break
    else:
        pytest.fail("no placement of the ten whose best-scored candidate lacks room to lift")
    d = make_strategy("fpte", proposer, ev, ROBOT, config=cfg).decide(*args, seed=0)
    best_first = make_strategy("fpte", proposer, ev, ROBOT, config=replace(cfg, check_paths="best-first"))
    assert best_first.decide(*args, seed=0).index == d.index
    assert "lift_room_s" in d.timings and d.index is not None
    assert d.scores[off.index] >= d.scores[d.index]  # without the rule: the best-scored
    assert off.index != d.index and room_of(d) >= 0.03

"""Saved decisions survive save -> load (synthetic decisions by default; a real decision with
heuristic proposals, fabrics and a fresh evaluator in the slow suite); files of another format or
version are refused with DecisionFileError."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from fpte.errors import DecisionFileError, FpteError
from fpte.grasp.frames import compose
from fpte.pipeline.decision_file import FORMAT, VERSION, load_decision_file, save_decision_file
from fpte.pipeline.example_decision import ExampleDecision, run_example_decision
from fpte.robot import BatchKinematics, RobotModel

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "viewer"))
from decisions import SCENE, synthetic_decisions, write_synthetic  # noqa: E402

K = 6


@pytest.fixture(scope="module")
def example() -> ExampleDecision:
    return run_example_decision("box_01", k=K, planner="fabrics", seed=0, execute=True, n_points=256)


@pytest.fixture(scope="module")
def saved(example: ExampleDecision, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return save_decision_file(
        tmp_path_factory.mktemp("dec") / "d.npz",
        example.decisions,
        example.observation,
        example.scene,
        T_world_base=example.T_world_base,
        q_start=example.q_start,
        outcomes=example.outcomes,
        meta=example.meta,
    )


@pytest.fixture(scope="module")
def synthetic(robot: RobotModel, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_synthetic(tmp_path_factory.mktemp("syn") / "s.npz", robot, 9)


def test_synthetic_round_trip(robot: RobotModel, synthetic: Path) -> None:
    decisions, obs = synthetic_decisions(robot, 9)
    f = load_decision_file(synthetic)
    assert list(f.strategies) == ["fpte", "traditional"] and f.meta == {"synthetic": True}
    for name, dec in decisions.items():
        s = f.strategies[name]
        assert s.k == 9 and s.index == dec.index and s.reason == dec.reason
        np.testing.assert_allclose(
            s.target_T_world_palm, compose(obs.T_world_object, dec.proposals.Ts_object_hand)
        )
        np.testing.assert_array_equal(s.scores, dec.scores)
        np.testing.assert_array_equal(s.planned, dec.planned)
    fp = f.strategies["fpte"]
    np.testing.assert_allclose(
        fp.terminal_T_world_palm, compose(obs.T_world_object, decisions["fpte"].evaluated.Ts_object_hand)
    )
    np.testing.assert_array_equal(fp.terminal_theta_hand, decisions["fpte"].evaluated.thetas_pre)
    assert fp.success is True and f.strategies["traditional"].success is None
    assert f.scene.obstacles[0].name == "wall" and f.scene.obstacles[0].yaw == pytest.approx(0.2)
    np.testing.assert_array_equal(f.scene.object_faces, SCENE["object_mesh"]["faces"])  # type: ignore[index]


@pytest.mark.slow
def test_round_trip_keeps_the_decisions(example: ExampleDecision, saved: Path) -> None:
    f = load_decision_file(saved)
    assert f.version == VERSION and set(f.strategies) == {"fpte", "traditional"}
    np.testing.assert_array_equal(f.cloud_world, example.observation.points_world)
    np.testing.assert_array_equal(f.q_start, example.q_start)
    T_wo = example.observation.T_world_object
    for name, dec in example.decisions.items():
        s = f.strategies[name]
        assert s.index == dec.index and s.reason == dec.reason and s.plan_calls == dec.plan_calls
        assert s.success == example.outcomes[name]
        assert (s.score == dec.score) or (np.isnan(s.score) and np.isnan(dec.score))
        np.testing.assert_allclose(s.target_T_world_palm, compose(T_wo, dec.proposals.Ts_object_hand))
        np.testing.assert_array_equal(s.target_theta_grasp, dec.proposals.thetas_grasp)
        np.testing.assert_array_equal(s.scores, dec.scores)
        for key in ("planned", "reached", "collision_free"):
            np.testing.assert_array_equal(getattr(s, key), getattr(dec, key))
        if dec.trajectory is None:
            assert s.trajectory is None
        else:
            np.testing.assert_array_equal(s.trajectory, dec.trajectory)
    assert f.strategies["fpte"].scored_on == "terminal" and f.strategies["traditional"].scored_on == "target"
    assert f.strategies["fpte"].has_terminal.all() and not f.strategies["traditional"].has_terminal.any()
    assert f.scene.object_name == "box_01" and f.scene.object_vertices is not None
    assert f.meta["planner"] == "fabrics"


@pytest.mark.slow
def test_terminal_pose_is_where_the_chosen_trajectory_ends(saved: Path) -> None:
    f = load_decision_file(saved)
    s = f.strategies["fpte"]
    if s.index is None or s.trajectory is None:
        pytest.skip("fpte chose nothing on this scene")
    robot = RobotModel.lbr4_allegro()
    T_wp = BatchKinematics(robot, f.T_world_base).forward(s.trajectory[-1:]).Ts_world_palm[0]
    np.testing.assert_allclose(s.terminal_T_world_palm[s.index], T_wp, atol=1e-6)
    np.testing.assert_allclose(s.terminal_theta_hand[s.index], s.trajectory[-1, robot.n_arm :], atol=1e-9)


@pytest.mark.slow
def test_object_mesh_is_where_the_camera_saw_it(saved: Path) -> None:
    f = load_decision_file(saved)
    v = f.scene.object_vertices
    assert v is not None
    lo, hi = v.min(0) - 0.01, v.max(0) + 0.01
    assert np.all((f.cloud_world >= lo) & (f.cloud_world <= hi))
    assert f.scene.table.center[2] + f.scene.table.half_size[2] == pytest.approx(0.6)


def _rewrite_header(src: Path, dst: Path, **changes: object) -> Path:
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    h = json.loads(str(arrays["header"]))
    h.update(changes)
    arrays["header"] = np.array(json.dumps(h))
    np.savez(dst, **arrays)  # type: ignore[arg-type]
    return dst


def test_other_formats_and_versions_are_refused(synthetic: Path, tmp_path: Path) -> None:
    saved = synthetic
    with pytest.raises(DecisionFileError, match=f"version {VERSION + 1}"):
        load_decision_file(_rewrite_header(saved, tmp_path / "next.npz", version=VERSION + 1))
    with pytest.raises(DecisionFileError, match="format"):
        load_decision_file(_rewrite_header(saved, tmp_path / "other.npz", format="something-else"))
    with pytest.raises(DecisionFileError, match="no strategy"):
        load_decision_file(_rewrite_header(saved, tmp_path / "none.npz", strategies=[]))
    np.savez(tmp_path / "plain.npz", a=np.zeros(3))
    with pytest.raises(DecisionFileError, match="no header"):
        load_decision_file(tmp_path / "plain.npz")
    (tmp_path / "text.npz").write_text("not a zip file")
    with pytest.raises(DecisionFileError, match="not an fpte decision file"):
        load_decision_file(tmp_path / "text.npz")
    with pytest.raises(FpteError, match="no such file"):
        load_decision_file(tmp_path / "missing.npz")
    assert FORMAT == "fpte-decision"


def test_version_1_files_read_as_every_planned_path_checked(synthetic: Path, tmp_path: Path) -> None:
    """Version 1 had no ``checked``: every planned trajectory's flag was known."""
    with np.load(synthetic) as z:
        arrays = {k: z[k] for k in z.files if not k.endswith("/checked")}
    h = json.loads(str(arrays["header"]))
    h["version"] = 1
    arrays["header"] = np.array(json.dumps(h))
    np.savez(tmp_path / "v1.npz", **arrays)  # type: ignore[arg-type]
    old, new = load_decision_file(tmp_path / "v1.npz"), load_decision_file(synthetic)
    for name, s in old.strategies.items():
        np.testing.assert_array_equal(s.checked, s.planned)
        np.testing.assert_array_equal(s.collision_free, new.strategies[name].collision_free)


def test_unchecked_paths_round_trip(robot: RobotModel, tmp_path: Path) -> None:
    """A best-first decision's unchecked trajectories stay unchecked in the file, and a
    ``checked`` outside the planned ones is refused."""
    from dataclasses import replace

    decisions, obs = synthetic_decisions(robot, 4)
    dec = decisions["fpte"]
    K = len(dec.proposals)
    checked = np.zeros(K, dtype=bool)
    checked[:2] = True
    dec = replace(dec, checked=checked, collision_free=dec.collision_free & checked)
    kw = dict(T_world_base=np.eye(4), q_start=robot.q_home)
    f = load_decision_file(save_decision_file(tmp_path / "b.npz", {"fpte": dec}, obs, SCENE, **kw))  # type: ignore[arg-type]
    np.testing.assert_array_equal(f.strategies["fpte"].checked, checked & dec.planned)
    with np.load(tmp_path / "b.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["strategy/fpte/planned"] = np.zeros(K, dtype=bool)
    np.savez(tmp_path / "bad.npz", **arrays)  # type: ignore[arg-type]
    with pytest.raises(DecisionFileError, match="checked"):
        load_decision_file(tmp_path / "bad.npz")


def test_writer_validates(robot: RobotModel, tmp_path: Path) -> None:
    decisions, obs = synthetic_decisions(robot, 4)
    kw = dict(T_world_base=np.eye(4), q_start=robot.q_home)
    scene, dec = SCENE, decisions["fpte"]
    with pytest.raises(DecisionFileError, match="two decisions"):
        save_decision_file(tmp_path / "a.npz", [dec, dec], obs, scene, **kw)  # type: ignore[arg-type]
    with pytest.raises(DecisionFileError, match="no decision"):
        save_decision_file(tmp_path / "a.npz", [dec], obs, scene, outcomes={"greedy": True}, **kw)  # type: ignore[arg-type]
    with pytest.raises(DecisionFileError, match="strategy name"):
        save_decision_file(tmp_path / "a.npz", {"bad name/": dec}, obs, scene, **kw)  # type: ignore[arg-type]
    with pytest.raises(DecisionFileError, match="table"):
        save_decision_file(tmp_path / "a.npz", [dec], obs, {"obstacles": []}, **kw)  # type: ignore[arg-type]
    out = save_decision_file(tmp_path / "named", {"plan-all-reached": dec}, obs, scene, **kw)  # type: ignore[arg-type]
    assert out.suffix == ".npz" and list(load_decision_file(out).strategies) == ["plan-all-reached"]

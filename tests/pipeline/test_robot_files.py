"""`fpte grasp` and its files: the same cloud read from every format, obstacles and joints,
a command planned from files alone (cloud of a simulated scene), and each bad input a clear
`FpteError`."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import trimesh

from fpte.bps import BasisPointSet, BpsConfig
from fpte.cli.main import main
from fpte.errors import (
    ConfigError,
    DataError,
    FpteError,
    ModelError,
    NonFiniteError,
    PerceptionError,
)
from fpte.grasp.frames import quat_wxyz_to_matrix
from fpte.models import make_model, save_model
from fpte.pipeline import observe_scene
from fpte.pipeline.robot_files import read_cloud, read_joints, read_obstacles
from fpte.robot import RobotModel
from fpte.scene.scene import build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict:
    d = tmp_path_factory.mktemp("robot")
    robot = RobotModel.lbr4_allegro()
    scfg = SceneConfig(objects=(ObjectPlacement("box_01"),), seed=0)
    scene = build_scene(scfg, robot=robot)
    basis = BasisPointSet.from_config(BpsConfig())
    obs = observe_scene(scene, scene.new_data(), basis, n_points=512, rng=np.random.default_rng(0))
    cloud = obs.points_world
    np.save(d / "cloud.npy", cloud)
    t = scfg.table
    obstacles = {
        "table": {"height": t.height, "center_xy": list(t.center_xy), "size_xy": list(t.size_xy),
                  "thickness": t.thickness},
        "boxes": [{"center": [0.9, 0.3, 0.8], "size": [0.1, 0.2, 0.3],
                   "quat_wxyz": [0.92388, 0, 0, 0.382683]}],
        "T_world_base": scene.T_world_base.tolist(),
    }  # fmt: skip
    (d / "obstacles.json").write_text(json.dumps(obstacles))
    (d / "joints.json").write_text(json.dumps({"q": robot.q_home.tolist()}))
    torch.manual_seed(0)
    ev = save_model(make_model("evaluator", width=16, blocks=1, bps_blocks=1), d / "ev.safetensors")
    return {"dir": d, "robot": robot, "cloud": cloud, "obstacles": obstacles, "ev": ev, "scene": scene}


def test_every_cloud_format_reads_the_same_points(files: dict) -> None:
    d, cloud = files["dir"], files["cloud"]
    with_nan = np.vstack([cloud, np.full((3, 3), np.nan)])
    np.savetxt(d / "c.csv", with_nan, delimiter=",", header="x,y,z", comments="", fmt="%.17g")
    np.savetxt(d / "c.xyz", cloud, fmt="%.17g")
    trimesh.PointCloud(cloud).export(d / "c.ply")
    np.testing.assert_array_equal(read_cloud(d / "cloud.npy"), cloud)
    np.testing.assert_array_equal(read_cloud(d / "c.csv"), cloud)  # header skipped, NaN rows dropped
    np.testing.assert_array_equal(read_cloud(d / "c.xyz"), cloud)
    np.testing.assert_allclose(read_cloud(d / "c.ply"), cloud, atol=1e-6)  # float32 in the file
    with pytest.raises(PerceptionError, match="unsupported extension"):
        (d / "c.pcd").write_text("x")
        read_cloud(d / "c.pcd")
    with pytest.raises(DataError, match="does not exist"):
        read_cloud(d / "missing.npy")


def test_obstacles_and_joints(files: dict) -> None:
    d, robot, o = files["dir"], files["robot"], files["obstacles"]
    obs = read_obstacles(d / "obstacles.json")
    t = o["table"]
    assert obs.table_z == t["height"] and len(obs.box_centers) == 2
    np.testing.assert_allclose(obs.box_centers[0], [0.9, 0.3, 0.8])
    np.testing.assert_allclose(obs.box_half_sizes[0], [0.05, 0.1, 0.15])
    np.testing.assert_allclose(obs.box_rotations[0], quat_wxyz_to_matrix(o["boxes"][0]["quat_wxyz"]))
    # the table is a box whose top is at its height
    assert obs.box_centers[1, 2] + obs.box_half_sizes[1, 2] == pytest.approx(t["height"])
    np.testing.assert_allclose(obs.box_half_sizes[1, :2], np.array(t["size_xy"]) / 2)
    np.testing.assert_array_equal(obs.T_world_base, files["scene"].T_world_base)
    np.testing.assert_array_equal(read_joints(d / "joints.json", robot), robot.q_home)
    named = d / "named.json"
    named.write_text(json.dumps({"joints": dict(zip(robot.joint_names, robot.q_home.tolist(), strict=True))}))
    np.testing.assert_array_equal(read_joints(named, robot), robot.q_home)
    np.save(d / "q.npy", robot.q_home)
    np.testing.assert_array_equal(read_joints(d / "q.npy", robot), robot.q_home)
    far = d / "far.json"
    far.write_text(json.dumps([10.0] * robot.n_joints))
    np.testing.assert_array_equal(read_joints(far, robot), 10.0)  # the limits are the gate's
    short = d / "short.json"
    short.write_text(json.dumps([0.0] * 7))
    with pytest.raises(FpteError, match="expected shape"):
        read_joints(short, robot)


def _argv(files: dict, **over: str) -> list[str]:
    d = files["dir"]
    a = {"cloud": str(d / "cloud.npy"), "obstacles": str(d / "obstacles.json"),
         "joints": str(d / "joints.json"), "out": str(d / "cmd.json"), "generator": "heuristic",
         "evaluator": str(files["ev"]),
         "planner": "fabrics", "k": "8"}  # fmt: skip
    a.update(over)
    return ["grasp"] + [x for k, v in a.items() for x in (f"--{k}", v)]


def test_grasp_from_files(files: dict) -> None:
    robot, d = files["robot"], files["dir"]
    assert main(_argv(files)) == 0
    cmd = json.loads((d / "cmd.json").read_text())
    approach, closing = np.array(cmd["approach"]), np.array(cmd["closing"])
    assert (
        approach.shape[1] == robot.n_joints
        and cmd["dt"] > 0
        and cmd["joint_names"] == list(robot.joint_names)
    )
    np.testing.assert_allclose(approach[0], robot.q_home, atol=1e-9)  # starts where the robot is
    np.testing.assert_allclose(closing[-1], cmd["theta_grasp"], atol=1e-12)  # closes onto theta_g
    assert closing.shape[1] == robot.n_hand and 0.0 <= cmd["score"] <= 1.0
    assert cmd["collision_free"] >= 1 and cmd["candidates"] == 8 and 0 <= cmd["index"] < 8
    assert cmd["stiffness_gain"] > 0 and cmd["lift_height"] > 0


def test_grasp_with_the_unseen_side_filled(files: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    """--occluded-depth with --camera-pos: the world the strategy plans in holds the object's
    spheres behind the seen cloud (every fill point inside one), which the world without it
    lacks, and a command is written."""
    from fpte.pipeline.fpte_strategy import FpteStrategy
    from fpte.pipeline.observation import occluded_fill

    cam = np.asarray(files["scene"].config.camera.pos, dtype=float)  # where the cloud was seen from
    fill = occluded_fill(files["cloud"], cam, 0.04, table_z=files["obstacles"]["table"]["height"])
    worlds: list = []
    real = FpteStrategy.decide

    def keep(self, obs, world, *a, **kw):  # type: ignore[no-untyped-def]
        worlds.append(world)
        return real(self, obs, world, *a, **kw)

    monkeypatch.setattr(FpteStrategy, "decide", keep)
    for depth in ("0", "0.04"):
        assert main(_argv(files, **{"occluded-depth": depth, "camera-pos": ",".join(map(str, cam))})) == 0
    assert json.loads((files["dir"] / "cmd.json").read_text())["approach"]

    def uncovered(world) -> int:  # type: ignore[no-untyped-def]  # fill points in no object sphere
        c, r = world.object_spheres_centers, world.object_spheres_radii
        d = np.linalg.norm(fill[:, None] - c[None], axis=-1) - r[None]
        return int((d.min(axis=1) > 0).sum())

    bare, filled = worlds
    assert uncovered(filled) == 0 and uncovered(bare) > len(fill) // 4
    assert len(filled.object_spheres_centers) > len(bare.object_spheres_centers)


def test_nothing_to_execute_leaves_no_command_and_its_own_status(
    files: dict, capsys: pytest.CaptureFixture[str]
) -> None:
    """Abstention (nothing scores 1.0) exits 3, not bad input's 2, and an older command in
    --out is gone: a robot loop reading it must not run a stale trajectory."""
    out = files["dir"] / "cmd.json"
    out.write_text('{"approach": "an older command"}')
    assert main(_argv(files, **{"abstain-below": "1.0"})) == 3
    assert not out.exists()
    assert "no grasp to execute: best score" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("over", "error", "match"),
    [
        ({"generator": "cvea"}, ModelError, "not a shipped"),
        ({"evaluator": "evaluater"}, ModelError, "not a shipped"),
        ({"evaluator": "diffusion"}, ModelError, "where an evaluator was asked for"),
        ({"planner": "rtt"}, ConfigError, "unknown planner"),
        ({"obstacles": "NAN"}, NonFiniteError, "NaN"),
        ({"occluded-depth": "0.03"}, ConfigError, "needs --camera-pos"),
        ({"occluded-depth": "nan", "camera-pos": "1.2,0,1.1"}, ConfigError, "must be in"),
        ({"occluded-depth": "-0.01", "camera-pos": "1.2,0,1.1"}, ConfigError, "must be in"),
    ],
)
def test_bad_input_is_a_clear_error(
    files: dict, over: dict, error: type, match: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from fpte.cli.grasp import run_grasp_cmd
    from fpte.cli.main import build_parser

    d = files["dir"]
    np.save(d / "few.npy", files["cloud"][:5])
    bad = json.loads(json.dumps(files["obstacles"]))
    bad["boxes"][0]["center"][1] = float("nan")
    (d / "nan.json").write_text(json.dumps(bad))  # json writes NaN, as many tools do
    over = {k: {"FEW": str(d / "few.npy"), "NAN": str(d / "nan.json")}.get(v, v) for k, v in over.items()}
    args = build_parser().parse_args(_argv(files, **over))
    with pytest.raises(error, match=match):
        run_grasp_cmd(args)
    assert main(_argv(files, **over)) == 2
    assert "fpte grasp: error:" in capsys.readouterr().err


def test_grasp_from_a_labelled_scene_cloud(files: dict, capsys: pytest.CaptureFixture[str]) -> None:
    """A labelled scene cloud (target 0, a neighbour 1) stands in for --cloud: the same target
    is planned, the neighbour is an obstacle, and an unlabelled one without --cloud is refused."""
    from fpte.pipeline.robot_files import read_cloud

    d = files["dir"]
    target = read_cloud(d / "cloud.npy")
    rng = np.random.default_rng(0)
    neighbour = target.mean(0) + [0.0, 0.25, 0.0] + rng.uniform(-0.03, 0.03, (300, 3))
    pts = np.vstack([target, neighbour])
    labels = np.r_[np.zeros(len(target)), np.ones(len(neighbour))].astype(np.int64)
    np.savez(d / "scene.npz", points=pts, labels=labels)
    argv = _argv(files)
    i = argv.index("--cloud")
    without_cloud = argv[:i] + argv[i + 2 :]
    assert main([*without_cloud, "--scene-cloud", str(d / "scene.npz")]) == 0
    cmd = json.loads((d / "cmd.json").read_text())
    assert cmd["collision_free"] >= 1 and np.array(cmd["approach"]).shape[1] == files["robot"].n_joints
    np.savez(d / "unlabelled.npz", points=pts)
    assert main([*without_cloud, "--scene-cloud", str(d / "unlabelled.npz")]) == 2
    assert "labelled --scene-cloud" in capsys.readouterr().err
    assert not (d / "cmd.json").exists()

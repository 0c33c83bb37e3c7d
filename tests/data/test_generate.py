"""Data generation jobs: determinism, resume after SIGKILL, Ray, label replay, bad input."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fpte.data import SCHEMA_VERSION, open_dataset
from fpte.data.generate import GenerationConfig, SceneGenerator, run_job, scene_seed
from fpte.errors import ConfigError, DataError, SchemaVersionError

CFG = GenerationConfig(objects="train", n_scenes=3, grasps_per_scene=6, planner="teleport", seed=6)
FIELDS = ("scene_id", "attempt_index", "label", "position_error", "target_T_object_hand", "object_rise")


def _attempts(path: Path) -> dict[str, np.ndarray]:
    att = open_dataset(path).attempts(list(FIELDS))
    order = np.lexsort((att["attempt_index"], att["scene_id"]))
    return {k: np.asarray(att[k])[order] for k in FIELDS}


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "ds"
    rep = run_job(CFG, out, workers=1, progress=False)
    assert rep.scenes_done == CFG.n_scenes and 0 < rep.attempts <= CFG.n_scenes * CFG.grasps_per_scene
    sc = open_dataset(out).scenes(["n_distinct_proposals", "n_attempts"])
    np.testing.assert_array_equal(sc["n_distinct_proposals"], sc["n_attempts"])  # no copies stored
    assert rep.attempts == int(sc["n_attempts"].sum())
    return out


def test_scene_seed_is_stable() -> None:
    assert scene_seed(0, 1) == scene_seed(0, 1)
    assert scene_seed(0, 1) != scene_seed(0, 2) != scene_seed(1, 1)


def test_same_seed_same_records_any_worker_count(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "two"
    run_job(CFG, out, workers=2, progress=False)
    a, b = _attempts(reference), _attempts(out)
    for k in FIELDS:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert len(open_dataset(out).info().to_json()) > 0


def test_stored_labels_replay_from_their_seeds(reference: Path) -> None:
    att = _attempts(reference)
    assert att["label"].any() and not att["label"].all()  # successes and failures both replayed
    gen = SceneGenerator(CFG)
    for sid in np.unique(att["scene_id"]):
        _, replay, _ = gen.run(int(sid))
        stored = att["label"][att["scene_id"] == sid]
        assert [bool(r.label) for r in replay] == stored.tolist()


def test_resume_after_sigkill(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "fpte.cli.main",
        "datagen",
        "--objects",
        "train",
        "--scenes",
        str(CFG.n_scenes),
        "--grasps-per-scene",
        str(CFG.grasps_per_scene),
        "--planner",
        CFG.planner,
        "--seed",
        str(CFG.seed),
        "--out",
        str(out),
        "--workers",
        "1",
        "--no-progress",
    ]
    env = dict(os.environ)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    try:
        while time.time() < deadline:  # wait for the first committed scene, then kill -9
            if out.exists() and any(out.glob("shard-*.zarr")):
                try:
                    if len(open_dataset(out).scenes(["scene_id"])["scene_id"]) >= 1:
                        break
                except DataError:
                    pass
            time.sleep(0.2)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    partial = len(open_dataset(out).scenes(["scene_id"])["scene_id"])
    assert 1 <= partial <= CFG.n_scenes
    done = subprocess.run(cmd + ["--json", str(tmp_path / "r.json")], env=env, capture_output=True)
    assert done.returncode == 0, done.stderr.decode()[-2000:]
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["scenes_skipped"] == partial and rep["scenes_done"] == CFG.n_scenes - partial
    a, b = _attempts(reference), _attempts(out)
    for k in FIELDS:  # no attempt lost, none duplicated, identical records
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.ray
def test_ray_local_matches_process_pool(reference: Path, tmp_path: Path) -> None:
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    run_job(CFG, out, workers=2, ray_address="local", progress=False)
    a, b = _attempts(reference), _attempts(out)
    for k in FIELDS:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_bad_input(tmp_path: Path, reference: Path) -> None:
    with pytest.raises(ConfigError, match="unknown object set"):
        run_job(GenerationConfig(objects="kitchen"), tmp_path / "x", progress=False)
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(DataError, match="not writable|cannot create"):
        run_job(CFG, blocker / "ds", progress=False)
    # a shard of another schema version: refused, and nothing in it is touched
    import shutil

    other = tmp_path / "other"
    shutil.copytree(reference, other)
    shard = next(other.glob("shard-*.zarr"))
    meta_file = shard / "zarr.json"
    doc = json.loads(meta_file.read_text())
    doc["attributes"]["schema_version"] = 999
    meta_file.write_text(json.dumps(doc))
    before = {p: p.read_bytes() for p in other.rglob("*") if p.is_file()}
    with pytest.raises(SchemaVersionError):
        run_job(CFG, other, progress=False)
    after = {p: p.read_bytes() for p in other.rglob("*") if p.is_file()}
    assert before == after


def test_resume_with_other_settings_is_refused(reference: Path, tmp_path: Path) -> None:
    """A job directory remembers its settings: resuming it with another seed, K or planner
    would mix two datasets and is refused without touching it; more scenes is allowed."""
    import shutil
    from dataclasses import replace

    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    for change in ({"seed": 7}, {"grasps_per_scene": 8}, {"planner": "fabrics"}):
        with pytest.raises(ConfigError, match=next(iter(change))):
            run_job(replace(CFG, **change), out, progress=False)
    assert before == {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    rep = run_job(replace(CFG, n_scenes=CFG.n_scenes), out, progress=False)
    assert rep.scenes_done == 0 and rep.scenes_skipped == CFG.n_scenes


def test_a_placement_touching_the_start_state_is_redrawn(monkeypatch: pytest.MonkeyPatch) -> None:
    """A placement the planner refuses to plan from (an object within its margin of the
    robot's start state: PlanningError) redraws the scene (deterministically) instead of
    ending the job. The first plan of each run is refused here."""
    from fpte.errors import PlanningError
    from fpte.planning.planner import Planner

    gen = SceneGenerator(GenerationConfig(objects="test", seed=1, grasps_per_scene=2, planner="teleport"))
    calls: list[int] = []
    orig = Planner.plan

    def plan(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        calls.append(1)
        if len(calls) % 2 == 1:
            raise PlanningError("start state is in collision (simulated)")
        return orig(self, *args, **kwargs)

    monkeypatch.setattr(Planner, "plan", plan)
    scene, attempts, _ = gen.run(60)
    again, _, _ = gen.run(60)
    assert len(calls) == 4  # one refused and one accepted plan per run
    assert 1 <= len(attempts) <= 2 and scene.object_name == again.object_name
    np.testing.assert_array_equal(scene.cloud, again.cloud)


def test_a_placement_the_camera_barely_sees_is_redrawn(monkeypatch: pytest.MonkeyPatch) -> None:
    """A cloud too small to use (PerceptionError) redraws the scene from the same generator
    instead of ending the job, and the redraw is deterministic."""
    from fpte.errors import PerceptionError
    from fpte.scene.camera import DepthCamera

    gen = SceneGenerator(replace_n(CFG, 1))
    plain, _, _ = gen.run(0)
    orig = DepthCamera.observe
    calls: list[int] = []

    def observe(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        calls.append(1)
        if len(calls) % 2 == 1:  # the first draw of each run sees nothing
            raise PerceptionError("the object is out of view (test)")
        return orig(self, *args, **kwargs)

    monkeypatch.setattr(DepthCamera, "observe", observe)
    scene, attempts, _ = gen.run(0)
    first_run = len(calls)
    again, _, _ = gen.run(0)
    # each run refuses its first view and redraws (the same number of draws both times)
    assert first_run >= 2 and len(calls) == 2 * first_run and len(attempts) == CFG.grasps_per_scene
    np.testing.assert_array_equal(scene.cloud, again.cloud)
    assert scene.object_name == again.object_name
    assert not np.array_equal(scene.cloud, plain.cloud)  # a second draw, not the first scene


def test_replay_reproduces_a_dataset_and_reports_what_differs(reference: Path, tmp_path: Path) -> None:
    """`replay_dataset` recomputes committed scenes bit for bit; a dataset whose recorded job
    differs from what made its rows (here: another seed) is reported field by field."""
    import shutil

    from fpte.data.replay import job_config, replay_dataset

    assert job_config(reference) == replace_n(CFG, 1)
    rep = replay_dataset(reference, n_scenes=2)
    assert rep.exact and rep.label_flips == 0
    sc = open_dataset(reference).scenes(["scene_id", "n_attempts"])
    in_ds = dict(zip(sc["scene_id"].tolist(), sc["n_attempts"].tolist(), strict=True))
    assert len(rep.scene_ids) == 2 and rep.n_attempts == sum(in_ds[i] for i in rep.scene_ids) > 0

    other = tmp_path / "other"
    shutil.copytree(reference, other)
    job = other / "generation.json"
    job.write_text(job.read_text().replace('"seed": 6', '"seed": 7'))
    rep = replay_dataset(other, scene_ids=[0])
    assert not rep.exact
    assert {("scenes", "seed"), ("attempts", "seed")} <= {(m.table, m.field) for m in rep.mismatches}

    from fpte.cli.main import main

    assert main(["data", "replay", str(reference), "--ids", "1", "--json", str(tmp_path / "r.json")]) == 0
    assert json.loads((tmp_path / "r.json").read_text())["exact"] is True
    assert main(["data", "replay", str(other), "--ids", "0"]) == 1  # differs: exit 1
    with pytest.raises(DataError, match="not committed"):
        replay_dataset(reference, scene_ids=[CFG.n_scenes + 5])
    job.unlink()
    with pytest.raises(DataError, match="generation.json is missing"):
        replay_dataset(other)


def replace_n(cfg: GenerationConfig, n: int) -> GenerationConfig:
    from dataclasses import replace

    return replace(cfg, n_scenes=n)


def test_datagen_from_a_mesh_directory_and_info(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`fpte datagen --mesh-dir` draws the directory's meshes (loaded lazily); `fpte data info
    --json` reports the schema version, the mesh split and family, and the stored randomization ranges."""
    import trimesh

    from fpte.cli.main import main

    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.box((0.05, 0.06, 0.09)).export(meshes / "carton.obj")
    out, info = tmp_path / "ds", tmp_path / "info.json"
    args = ["datagen", "--mesh-dir", str(meshes), "--scenes", "1", "--grasps-per-scene", "3"]
    assert main([*args, "--scale-range", "0.5", "--out", str(out)]) != 0
    assert "--scale-range takes LO,HI" in capsys.readouterr().err
    args += ["--scale-range", "0.5,0.5"]
    assert main([*args, "--planner", "teleport", "--out", str(out), "--no-progress"]) == 0
    from fpte.data.dataset import open_dataset

    np.testing.assert_allclose(open_dataset(out).scenes(["object_scale"])["object_scale"], [0.5])
    assert main(["data", "info", str(out), "--json", str(info)]) == 0
    d = json.loads(info.read_text())
    assert d["schema_version"] == SCHEMA_VERSION and d["scenes"] == 1
    assert set(d["per_split"]) == {"mesh"} and set(d["per_family"]) == {"carton"}
    lo, hi = d["randomization_observed"]["object_mass"]
    assert 0.03 - 1e-6 <= lo <= hi <= 0.5 + 1e-6  # stored as float32
    assert d["randomization_config"]["mass_range"] == [0.03, 0.5]
    with pytest.raises(ConfigError, match="mesh_dir"):
        GenerationConfig(objects="mesh").validate()


def test_the_cli_resumes_a_job_with_all_of_its_own_settings(tmp_path: Path) -> None:
    """`fpte datagen` on an existing job takes every setting no flag gives from the job file: an
    old job (no hand self check, another fabrics step) resumes from the command line without flags, and
    --mass-range and --pinch-grasps are recorded."""
    import dataclasses

    from fpte._version import version_stamp
    from fpte.cli.main import main
    from fpte.data.generate import JOB_FILE, _job_identity
    from fpte.data.replay import job_config

    out = tmp_path / "job"
    out.mkdir()
    old = dataclasses.replace(CFG, n_scenes=1, hand_self_check=False, fabrics_dt=0.02, planner="teleport")
    (out / JOB_FILE).write_text(json.dumps({**_job_identity(old), **version_stamp()}))
    args = ["datagen", "--objects", "train", "--scenes", "1", "--grasps-per-scene", str(CFG.grasps_per_scene)]
    args += ["--seed", str(CFG.seed), "--planner", "teleport", "--no-progress"]
    assert main([*args, "--out", str(out)]) == 0
    got = job_config(out)
    assert (
        not got.hand_self_check
        and got.fabrics_dt == 0.02
        and len(open_dataset(out).scenes(["scene_id"])["scene_id"]) == 1
    )
    new = tmp_path / "new"
    assert main([*args, "--out", str(new), "--mass-range", "0.002,0.03", "--pinch-grasps", "on"]) == 0
    cfg = job_config(new)
    assert cfg.randomization.mass_range == (0.002, 0.03) and cfg.pinch_grasps
    assert main([*args, "--out", str(new)]) == 0  # a resume without the flags keeps them


def test_a_job_file_of_another_version_is_refused_with_the_version_to_check_out(tmp_path: Path) -> None:
    """Old data replays with the version that made it: a generation.json without a version
    (written before versions were stamped) or of another major.minor is refused, naming it."""
    from fpte._version import package_version
    from fpte.data.generate import JOB_FILE, _check_same_job, _job_identity, config_from_json
    from fpte.data.replay import job_config
    from fpte.errors import ConfigError

    cfg = replace_n(CFG, 1)
    d = _job_identity(cfg)
    (tmp_path / JOB_FILE).write_text(json.dumps(d))  # no fpte_version: before 0.20.0
    with pytest.raises(ConfigError, match="v0.19.0"):
        job_config(tmp_path)
    with pytest.raises(ConfigError, match="before fpte 0.20.0"):
        _check_same_job(tmp_path, cfg)
    with pytest.raises(ConfigError, match="fpte 0.7.1"):
        config_from_json({**d, "fpte_version": "0.7.1"})
    here = {**d, "fpte_version": package_version(), "fpte_commit": "abc"}
    assert config_from_json(here) == cfg  # this version's file reads back exactly
    (tmp_path / JOB_FILE).write_text(json.dumps(here))
    _check_same_job(tmp_path, cfg)  # the same job of this version: accepted
    with pytest.raises(ConfigError, match="library_version"):
        _check_same_job(tmp_path, dataclasses.replace(cfg, library_version=2))


def test_the_job_fixes_the_fabrics_step() -> None:
    """A job's planner takes the job's fabrics dt, and a zero step is refused."""
    from fpte.data.generate import SceneGenerator
    from fpte.planning.fabrics import FabricsConfig

    for dt in (0.02, FabricsConfig().dt):
        gen = SceneGenerator(dataclasses.replace(replace_n(CFG, 1), planner="fabrics", fabrics_dt=dt))
        planner = gen.planner_for(np.eye(4))
        assert planner.config.dt == dt  # type: ignore[attr-defined]
    with pytest.raises(ConfigError):
        dataclasses.replace(CFG, fabrics_dt=0.0).validate()


def test_teleport_jobs_place_the_robot_at_the_goal() -> None:
    """A teleport job starts physics at each plan's last waypoint (the robot is placed at its
    IK goal)."""
    import dataclasses

    gen = SceneGenerator(dataclasses.replace(CFG, n_scenes=1, grasps_per_scene=4))
    prep = gen.prepare(0)
    assert prep.plan.teleported and prep.start is not None
    np.testing.assert_array_equal(prep.start, np.full(len(prep.plan), prep.plan.trajectories.shape[1] - 1))

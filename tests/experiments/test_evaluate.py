"""`fpte eval`: McNemar's exact test, the JSON it writes, failed scenes kept as rows, mesh
directories no other test uses (small runs: teleport planner, small untrained models)."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from scipy.stats import binomtest

from fpte.cli.main import main
from fpte.errors import ConfigError, FpteError, MeshError, ModelError
from fpte.experiments.compare import wilson
from fpte.experiments.evaluate import (
    EvalConfig,
    camera_vector_names,
    episode_camera,
    mcnemar_exact,
    run_eval,
    target_order,
)
from fpte.models import make_model, save_model
from fpte.scene.randomization import CAMERA_NOISE_SIZE, CameraNoise, RandomizationConfig

ROW_KEYS = {
    "scene",
    "object",
    "strategy",
    "executed",
    "success",
    "score",
    "reached",
    "plan_calls",
    "decide_s",
}
SUMMARY_KEYS = {"episodes", "successes", "success_rate", "ci95", "executed", "mean_score_executed"}


def test_mcnemar_exact_by_hand_and_against_scipy() -> None:
    assert mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(5, 0) == pytest.approx(2 / 32)  # 2 * 0.5^5
    assert mcnemar_exact(1, 6) == pytest.approx(2 * (1 + 7) / 128)  # 2 * (C(7,0) + C(7,1)) / 2^7
    assert mcnemar_exact(3, 3) == 1.0  # capped at 1
    assert mcnemar_exact(2, 9) == mcnemar_exact(9, 2)
    for a in range(0, 15, 2):
        for b in range(0, 20, 3):
            if a + b:
                want = binomtest(min(a, b), a + b, 0.5).pvalue
                assert mcnemar_exact(a, b) == pytest.approx(want, rel=1e-12)
    with pytest.raises(ConfigError):
        mcnemar_exact(-1, 2)


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("models")
    torch.manual_seed(0)
    ev = save_model(make_model("evaluator", width=16, blocks=1, bps_blocks=1), d / "ev.safetensors")
    gen = save_model(make_model("cvae", width=16, blocks=1, bps_blocks=1), d / "gen.safetensors")
    return {"ev": ev, "gen": gen}


def _check_report(rep: dict, strategies: list[str], n_scenes: int) -> None:
    assert list(rep["summary"]) == strategies
    assert len(rep["rows"]) == n_scenes * len(strategies)
    for r in rep["rows"]:
        assert ROW_KEYS <= set(r) and "error" in r
        assert r["success"] <= r["executed"]
    for s in strategies:
        v, rows = rep["summary"][s], [r for r in rep["rows"] if r["strategy"] == s]
        assert SUMMARY_KEYS <= set(v)
        assert sorted(r["scene"] for r in rows) == list(range(n_scenes))  # paired: every scene, once
        ok = sum(r["success"] for r in rows)
        assert (v["episodes"], v["successes"], v["executed"]) == (
            len(rows),
            ok,
            sum(r["executed"] for r in rows),
        )
        assert v["success_rate"] == ok / len(rows) and v["ci95"] == list(wilson(ok, len(rows)))
        scores = [r["score"] for r in rows if r["executed"]]
        assert v["mean_score_executed"] == (pytest.approx(np.mean(scores)) if scores else None)
    for t in rep["mcnemar"]:
        a = {r["scene"]: r["success"] for r in rep["rows"] if r["strategy"] == t["a"]}
        b = {r["scene"]: r["success"] for r in rep["rows"] if r["strategy"] == t["b"]}
        n10 = sum(a[s] and not b[s] for s in a)
        n01 = sum(b[s] and not a[s] for s in a)
        assert (t["a_only"], t["b_only"]) == (n10, n01)
        assert t["p_value"] == mcnemar_exact(n10, n01) == rep["summary"][t["a"]]["mcnemar_p"][t["b"]]


def test_cli_eval_writes_the_json(models: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "eval.json"
    strategies = ["fpte", "traditional", "plan-all-reached"]
    argv = ["eval", "--objects", "box_01", "--scenes", "1", "--generator", str(models["gen"]),
            "--evaluator", str(models["ev"]), "--planner", "teleport", "--strategies", ",".join(strategies),
            "--k", "4", "--no-progress", "--json", str(out),
            "--save-decisions", str(tmp_path / "dec")]  # fmt: skip
    assert main(argv) == 0
    rep = json.loads(out.read_text())
    _check_report(rep, strategies, 1)
    from fpte.pipeline.decision_file import load_decision_file

    saved = load_decision_file(tmp_path / "dec" / "scene_00000.npz")
    assert set(saved.strategies) == set(strategies)
    for r in rep["rows"]:  # the file holds what the rows say
        rec = saved.strategies[r["strategy"]]
        assert (rec.index is not None) == r["executed"]
    assert {r["object"] for r in rep["rows"]} == {"box_01"}
    assert all(r["plan_calls"] == 1 for r in rep["rows"] if r["strategy"] != "traditional")
    assert len(rep["mcnemar"]) == 3
    # the episode's drawn camera, the same for every strategy, recorded in each row
    want = episode_camera(rep["rows"][0]["scene_seed"]).to_vector()
    assert len(rep["camera_fields"]) == len(want) == CAMERA_NOISE_SIZE
    for r in rep["rows"]:
        np.testing.assert_allclose(r["camera"], want, atol=1e-6)
    assert CameraNoise.from_vector(rep["rows"][0]["camera"]) != CameraNoise()


def test_each_episode_draws_its_camera_from_its_seed() -> None:
    a, b = episode_camera(11), episode_camera(12)
    assert a == episode_camera(11) and a != b  # seeded, and one per episode
    assert episode_camera(11, "nominal") == CameraNoise()
    draws = np.stack([episode_camera(s).to_vector() for s in range(200)])
    i = {n: j for j, n in enumerate(camera_vector_names())}
    t = draws[
        :, [i["calibration_translation_x"], i["calibration_translation_y"], i["calibration_translation_z"]]
    ]
    rms = float(np.sqrt((t**2).sum(axis=1).mean()))
    assert 0.004 < rms < 0.006  # the data generator's 5 mm RMS hand-eye error
    lo, hi = RandomizationConfig().flying_pixel_range
    assert lo <= draws[:, i["flying_pixel_prob"]].min() and draws[:, i["flying_pixel_prob"]].max() <= hi
    with pytest.raises(ConfigError):
        episode_camera(1, "perfect")
    with pytest.raises(ConfigError):
        EvalConfig(camera="perfect")


def _noisy(mesh: trimesh.Trimesh, rng: np.random.Generator, sigma: float = 0.0007) -> trimesh.Trimesh:
    m = mesh.copy()
    m.vertices = m.vertices + rng.normal(0.0, sigma, m.vertices.shape)
    return m


def test_eval_on_a_directory_of_meshes(models: dict[str, Path], tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    d = tmp_path / "meshes"
    d.mkdir()
    _noisy(trimesh.creation.box(extents=(0.05, 0.06, 0.08)), rng).export(d / "brick.obj")
    _noisy(trimesh.creation.icosphere(subdivisions=2, radius=0.035), rng).export(d / "pebble.ply")
    open_box = trimesh.creation.box(extents=(0.055, 0.055, 0.07))
    open_box.update_faces(np.arange(len(open_box.faces)) != 0)  # one face removed: not watertight
    open_box.remove_unreferenced_vertices()
    assert not open_box.is_watertight
    _noisy(open_box, rng).export(d / "tray.stl")
    (d / "notes.txt").write_text("not a mesh")
    cfg = EvalConfig(objects=str(d), n_scenes=3, generator="heuristic", evaluator=str(models["ev"]),
                     planner="teleport", strategies=("fpte",), k=4)  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the open box's hull fallback
        rep = run_eval(cfg)
    assert rep.objects == target_order(["brick", "pebble", "tray"], cfg.seed)
    assert sorted(rep.objects) == ["brick", "pebble", "tray"]
    assert [r.object_name for r in rep.rows] == rep.objects  # scenes cycle the objects in that order
    assert [r.error for r in rep.rows] == ["", "", ""]  # every mesh was placed, seen and decided on
    assert all(r.decide_s > 0 and r.plan_calls == 1 for r in rep.rows)
    _check_report(rep.to_dict(), ["fpte"], 3)


def test_a_mesh_directory_takes_the_users_density(tmp_path: Path) -> None:
    """`EvalConfig.mesh_density` (`fpte eval --density`) sets a mesh's mass as density x volume;
    a density that is not a positive number is refused."""
    from fpte.experiments.evaluate import resolve_objects

    d = tmp_path / "meshes"
    d.mkdir()
    trimesh.creation.box(extents=(0.05, 0.06, 0.08)).export(d / "brick.obj")
    masses = {}
    for rho in (500.0, 100.0):
        names, specs = resolve_objects(str(d), density=rho)
        assert names == ["brick"] and specs is not None
        masses[rho] = specs["brick"].explicit_mass
    assert masses[500.0] == pytest.approx(500.0 * 0.05 * 0.06 * 0.08, rel=1e-6)
    assert masses[100.0] == pytest.approx(masses[500.0] / 5.0, rel=1e-6)
    for bad in (0.0, -3.0, float("nan")):
        with pytest.raises(ConfigError, match="mesh_density"):
            EvalConfig(objects=str(d), mesh_density=bad)
    assert main(["eval", "--objects", str(d), "--scenes", "1", "--density", "-1"]) == 2


def test_a_failing_scene_is_a_failed_row_for_every_strategy(models: dict[str, Path], tmp_path: Path) -> None:
    d = tmp_path / "big"
    d.mkdir()
    trimesh.creation.box(extents=(0.95, 0.95, 0.1)).export(d / "slab.stl")  # larger than the table
    cfg = EvalConfig(objects=str(d), n_scenes=2, generator="heuristic", evaluator=str(models["ev"]),
                     planner="teleport", strategies=("fpte", "traditional"), k=4)  # fmt: skip
    rep = run_eval(cfg)
    assert len(rep.rows) == 4 and all("SceneError" in r.error and not r.success for r in rep.rows)
    s = rep.summary()
    assert s["fpte"].episodes == s["traditional"].episodes == 2 and s["fpte"].successes == 0
    _check_report(rep.to_dict(), ["fpte", "traditional"], 2)


def test_a_mesh_directorys_targets_spread_over_its_kinds() -> None:
    """Sorted file names group a directory by kind; with fewer scenes than meshes the scenes'
    targets still come from every kind, drawn from the seed, and the same seed gives the same order."""
    names = sorted(f"{kind}_{i:02d}" for kind in ("ball", "blob", "flat", "mug", "torus") for i in range(9))
    for seed in range(20):
        order = target_order(names, seed)
        assert sorted(order) == names and order == target_order(names, seed)
        kinds = {n.split("_")[0] for n in order[:25]}
        assert len(kinds) >= 4  # the sorted order's first 25 hold three kinds
    assert target_order(names, 0) != target_order(names, 1)


def test_a_mesh_study_of_the_sorted_order_is_not_resumed(tmp_path: Path) -> None:
    """A report job on a mesh directory written before the seeded target order (0.26.0 and
    earlier) is refused rather than resumed with scenes that now have other targets."""
    import json

    from fpte.experiments.report import ReportConfig, _check_same_job, _job_identity

    d = tmp_path / "meshes"
    d.mkdir()
    cfg = ReportConfig(scenes_per_cell=1, generators=("heuristic",), planners=("teleport",),
                       objects=str(d), k=4, studies=("main",))  # fmt: skip
    ident = _job_identity(cfg)
    assert ident["target_order"] == "seeded"
    old = tmp_path / "old"
    old.mkdir()
    (old / "config.json").write_text(json.dumps({**{k: v for k, v in ident.items() if k != "target_order"},
                                                 "scenes_per_cell": 1}))  # fmt: skip
    with pytest.raises(ConfigError, match="target_order"):
        _check_same_job(old, cfg)
    _check_same_job(tmp_path / "new", cfg)
    _check_same_job(tmp_path / "new", cfg)  # the same job resumes
    assert "target_order" not in _job_identity(ReportConfig(objects="test"))  # built-in sets keep their order


def test_a_broken_mesh_fails_its_scenes_and_the_others_run(models: dict[str, Path], tmp_path: Path) -> None:
    d = tmp_path / "mixed"
    d.mkdir()
    trimesh.creation.box(extents=(0.05, 0.06, 0.08)).export(d / "brick.obj")
    (d / "broken.ply").write_text("ply\nformat nonsense\n")
    cfg = EvalConfig(objects=str(d), n_scenes=2, generator="heuristic", evaluator=str(models["ev"]),
                     planner="teleport", strategies=("fpte", "traditional"), k=4)  # fmt: skip
    with pytest.warns(UserWarning, match="broken.ply"):
        rep = run_eval(cfg)
    rows = {(r.object_name, r.strategy): r for r in rep.rows}
    assert len(rows) == 4 and sorted(rep.objects) == ["brick", "broken"]
    assert all(rows[("broken", s)].error.startswith("MeshError") for s in ("fpte", "traditional"))
    assert rows[("brick", "fpte")].error == "" and rows[("brick", "fpte")].plan_calls == 1
    assert rep.summary()["fpte"].episodes == 2  # the failed scene counts, it is not dropped
    (d / "brick.obj").unlink()
    with pytest.raises(MeshError, match="no mesh in .* could be loaded"):
        run_eval(cfg)


def test_bad_names_fail_before_any_scene(models: dict[str, Path], tmp_path: Path) -> None:
    ev = str(models["ev"])
    with pytest.raises(ModelError, match="not a shipped"):
        run_eval(EvalConfig(objects="box_01", n_scenes=1, generator="cvea", evaluator=ev))
    with pytest.raises(ModelError, match="does not exist"):
        run_eval(
            EvalConfig(objects="box_01", n_scenes=1, generator="heuristic", evaluator="nope.safetensors")
        )
    with pytest.raises(ModelError, match="generator was asked for"):
        run_eval(EvalConfig(objects="box_01", n_scenes=1, generator=ev, evaluator=ev))
    with pytest.raises(ConfigError, match="unknown planner 'rtt'"):
        run_eval(EvalConfig(objects="box_01", n_scenes=1, generator="heuristic", evaluator=ev, planner="rtt"))
    with pytest.raises(ConfigError, match="unknown strategies"):
        run_eval(
            EvalConfig(objects="box_01", n_scenes=1, generator="heuristic", evaluator=ev, strategies=("x",))
        )
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "readme.md").write_text("no meshes here")
    with pytest.raises(MeshError, match="holds no"):
        run_eval(EvalConfig(objects=str(empty), n_scenes=1, generator="heuristic", evaluator=ev))
    with pytest.raises(FpteError, match="not a directory"):
        run_eval(
            EvalConfig(objects=str(tmp_path / "missing"), n_scenes=1, generator="heuristic", evaluator=ev)
        )
    argv = ["eval", "--objects", "box_01", "--scenes", "1", "--evaluator", ev, "--generator", "cvea"]
    assert main(argv) == 2  # a clear message and exit 2, no traceback


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["pool", "ray"])
def test_workers_and_ray_give_the_same_rows(models: dict[str, Path], backend: str) -> None:
    if backend == "ray":
        pytest.importorskip("ray")
    ev = str(models["ev"])
    cfg = EvalConfig(objects="box_01,cylinder_01", n_scenes=2, generator="heuristic", evaluator=ev,
                     planner="teleport", strategies=("fpte", "plan-all-reached"), k=4)  # fmt: skip
    one = run_eval(cfg)
    two = run_eval(cfg, workers=2, ray_address="local" if backend == "ray" else None)

    def key(rep):  # type: ignore[no-untyped-def]
        return [
            (r.scene, r.strategy, r.object_name, r.executed, r.success, repr(r.score), r.plan_calls)
            for r in rep.rows
        ]

    assert key(one) == key(two)


def test_names_resolve_to_shipped_weights(models: dict[str, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    """The defaults (the distilled diffusion, the evaluator) load from the shipped-weights folder."""
    import shutil

    import fpte.models.pretrained as pretrained
    from fpte.models import GraspEvaluator
    from fpte.pipeline import GeneratorProposer
    from fpte.pipeline.components import load_evaluator, make_proposer
    from fpte.robot import RobotModel

    shipped = models["ev"].parent / "shipped"
    shipped.mkdir(exist_ok=True)
    shutil.copy(models["gen"], shipped / f"{EvalConfig().generator}.safetensors")
    shutil.copy(models["ev"], shipped / "evaluator.safetensors")
    monkeypatch.setattr(pretrained, "PRETRAINED_DIR", shipped)
    prop = make_proposer(EvalConfig().generator, RobotModel.lbr4_allegro())
    ev = load_evaluator(EvalConfig().evaluator)
    assert isinstance(prop, GeneratorProposer) and prop.name == "cvae"  # the file copied there
    assert isinstance(ev, GraspEvaluator)
    from fpte.models import load_model

    ref = load_model(models["ev"])
    for (k, a), (_, b) in zip(ev.state_dict().items(), ref.state_dict().items(), strict=True):
        assert torch.equal(a, b), k
    assert EvalConfig().generator == "diffusion_d8"
    # the shipped models of the kind asked for: the generator, not the evaluator
    with pytest.raises(
        ModelError, match=rf"shipped generator \(shipped: {EvalConfig().generator}, or 'heuristic'"
    ):
        make_proposer("mdn", RobotModel.lbr4_allegro())
    with pytest.raises(ModelError, match=r"shipped evaluator \(shipped: evaluator\)"):
        load_evaluator("evaluatr")


def test_a_start_state_touching_the_object_redraws_the_placement(
    models: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Like the data engine, `fpte eval` redraws a placement from which no strategy can plan
    (the observed object touches the robot at its start); only when every redraw fails is the
    scene a failed row, for every strategy."""
    import fpte.pipeline.side_by_side as sbs_mod
    from fpte.errors import StartStateError

    real = sbs_mod.run_side_by_side
    seeds: list[int] = []

    def first_touches(scene, strategies, basis, n_points, seed, *a, **kw):  # type: ignore[no-untyped-def]
        seeds.append(seed)
        if len(seeds) == 1:
            raise StartStateError("start state is in collision (simulated)")
        return real(scene, strategies, basis, n_points, seed, *a, **kw)

    cfg = EvalConfig(objects="box_01", n_scenes=1, generator="heuristic", evaluator=str(models["ev"]),
                     planner="teleport", strategies=("fpte", "traditional"), k=4)  # fmt: skip
    monkeypatch.setattr(sbs_mod, "run_side_by_side", first_touches)
    rep = run_eval(cfg)
    assert len(seeds) == 2 and seeds[0] != seeds[1]
    assert [r.error for r in rep.rows] == ["", ""] and {r.scene_seed for r in rep.rows} == {seeds[1]}

    def always_touches(*a, **kw):  # type: ignore[no-untyped-def]
        seeds.append(0)
        raise StartStateError("start state is in collision (simulated)")

    seeds.clear()
    monkeypatch.setattr(sbs_mod, "run_side_by_side", always_touches)
    rep = run_eval(cfg)
    assert len(seeds) == 5  # the first placement and four redraws
    assert len(rep.rows) == 2 and all("StartStateError" in r.error and not r.success for r in rep.rows)

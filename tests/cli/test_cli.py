"""The thin CLI: the demo grasps in physics, errors come back as exit code 2 with a message."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fpte.cli.main import main


@pytest.fixture(scope="module")
def small_models(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, str]:
    """A freshly initialised cvae and evaluator saved as model files (the demo's mechanics do
    not depend on the weights)."""
    from fpte.models import make_model, save_model

    d = tmp_path_factory.mktemp("models")
    small = {"width": 32, "blocks": 1, "bps_blocks": 1}
    gen = save_model(make_model("cvae", None, **small), d / "cvae.safetensors")
    ev = save_model(make_model("evaluator", None, **small), d / "ev.safetensors")
    return str(gen), str(ev)


def test_demo_runs_both_pipelines_on_the_same_proposals(
    tmp_path: Path, small_models: tuple[str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    gen, ev = small_models
    out = tmp_path / "demo.json"
    args = ["demo", "--generator", gen, "--evaluator", ev, "--k", "8", "--planner", "teleport"]
    saved = tmp_path / "decision.npz"
    assert main([*args, "--out", str(tmp_path / "pics"), "--json", str(out), "--save", str(saved)]) == 0
    res = json.loads(out.read_text())
    from fpte.pipeline.decision_file import load_decision_file

    f = load_decision_file(saved)
    assert set(f.strategies) == {"fpte", "traditional"}
    assert res["same_proposals"] is True
    for name in ("fpte", "traditional"):
        o = res[name]
        assert o["k"] == 8 and 0 <= o["reached"] <= o["collision_free"] <= 8
        if o["executed"]:
            assert 0.0 <= o["score"] <= 1.0 and o["chosen"] is not None
            assert isinstance(o["success"], bool)
        else:
            assert o["success"] is False and o["reason"]
    assert res["fpte"]["plan_calls"] == 1
    assert res["traditional"]["plan_calls"] <= 3
    text = capsys.readouterr().out
    assert "fpte" in text and "traditional" in text and "collision-free" in text
    pics = res["pictures"]
    assert (tmp_path / "pics" / "fpte_decision.png").stat().st_size > 1000
    if res["fpte"]["executed"]:
        gif = Path(pics["fpte_trajectory"])
        from PIL import Image

        with Image.open(gif) as im:
            assert im.n_frames > 10


def test_demo_without_shipped_weights_or_with_bad_names_says_so(
    capsys: pytest.CaptureFixture[str], small_models: tuple[str, str]
) -> None:
    gen, ev = small_models
    assert main(["demo", "--generator", "no_such_model", "--evaluator", ev, "--no-render"]) == 2
    assert "unknown generator 'no_such_model'" in capsys.readouterr().err
    assert main(["demo", "--generator", ev, "--evaluator", ev, "--no-render"]) == 2
    assert "a generator was asked for" in capsys.readouterr().err
    assert main(["demo", "--generator", gen, "--evaluator", ev, "--strategies", "nope", "--no-render"]) == 2
    assert "unknown strategies" in capsys.readouterr().err


def test_scene_pictures_and_list(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scene", "--list"]) == 0
    text = capsys.readouterr().out
    assert "train (1056; largest extent" in text and "val (" in text and "test (" in text and "mug_01" in text
    import trimesh

    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.box((0.05, 0.06, 0.09)).export(meshes / "carton.obj")
    assert main(["scene", "--list", "--mesh-dir", str(meshes)]) == 0
    out = capsys.readouterr().out
    assert "mesh carton: 9.0 cm (5.0 x 6.0 x 9.0), solid 270.0 cm^3 (hull 270.0), 135 g" in out  # 500 kg/m^3
    assert "solid by watertight, collision hull (1 pieces)" in out
    (meshes / "junk.stl").write_bytes(b"not a mesh at all")  # one bad file hides nothing
    assert main(["scene", "--list", "--mesh-dir", str(meshes), "--json", str(tmp_path / "list.json")]) == 0
    out = capsys.readouterr().out
    assert "mesh carton: 9.0 cm" in out and "mesh junk: refused: " in out and "1 of 2 meshes loaded" in out
    listed = {m["name"]: m for m in json.loads((tmp_path / "list.json").read_text())["meshes"]}
    assert listed["carton"]["solid_method"] == "watertight" and listed["junk"]["error"]
    (meshes / "junk.stl").unlink()
    try:
        code = main(["scene", "--out", str(tmp_path), "--objects", "can_01"])
    except Exception as exc:  # pragma: no cover - no offscreen GL here
        pytest.skip(f"no offscreen rendering: {exc}")
    assert code == 0
    for name in ("scene.png", "scene_with_cloud.png", "camera_depth.png"):
        assert (tmp_path / name).stat().st_size > 1000
    capsys.readouterr()
    assert main(["scene", "--out", str(tmp_path / "m"), "--mesh-dir", str(meshes)]) == 0
    assert "scene: carton," in capsys.readouterr().out  # the directory's mesh, not box_01


def test_bad_input_exits_2_with_a_message(
    capsys: pytest.CaptureFixture[str], small_models: tuple[str, str]
) -> None:
    gen, ev = small_models
    argv = ["demo", "--object", "no_such_object", "--generator", gen, "--evaluator", ev, "--no-render"]
    assert main(argv) == 2
    assert "no built-in object" in capsys.readouterr().err


def test_bench_datagen_reports_throughput_beside_the_step_bound(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    args = ["bench", "datagen", "--scenes", "1", "--grasps-per-scene", "2", "--workers", "1"]
    assert (
        main(
            [
                *args,
                "--planner",
                "teleport",
                "--steady-scenes",
                "1",
                "--steady-rounds",
                "1",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    (row,) = json.loads(out.read_text())["rows"]
    assert row["attempts"] == 2 and row["steps_per_attempt"] > 0
    assert 0 < row["fraction_of_bound"] < 1  # nothing beats the physics it runs
    assert 0 < row["physics_share_of_scene_time"] < 1
    assert row["mj_step_us_in_attempts"] > 0
    (steady,) = json.loads(out.read_text())["steady"]  # one worker process, past its warm-up scene
    assert steady["workers"] == 1 and steady["attempts"] == 2 and steady["attempts_per_s"] > 0


def test_bench_decision_config_rejects_bad_values() -> None:
    from fpte.errors import ConfigError
    from fpte.experiments.decision_bench import DecisionBenchConfig

    assert DecisionBenchConfig().proposers == ("cvae", "diffusion", "mdn", "heuristic")
    for kw in ({"ks": ()}, {"ks": (0,)}, {"proposers": ("nope",)}, {"repeat": 0}, {"models": "trained"}):
        with pytest.raises(ConfigError):
            DecisionBenchConfig(**kw)  # type: ignore[arg-type]


def test_bench_decision_times_every_stage(tmp_path: Path) -> None:
    out = tmp_path / "decision.json"
    args = ["bench", "decision", "--k", "1,2", "--proposers", "mdn", "--planner", "teleport"]
    assert main([*args, "--models", "fresh", "--sample-k", "8", "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["weights"] == {"mdn": "fresh", "evaluator": "fresh"}
    assert [(r["proposer"], r["k"]) for r in rep["rows"]] == [("mdn", 1), ("mdn", 2)]
    for r in rep["rows"]:
        parts = r["propose_s"] + r["plan_s"] + r["evaluate_s"] + r["check_s"] + r["choose_s"]
        assert abs(parts - r["decision_s"]) < 1e-9 and min(r["propose_s"], r["plan_s"], r["choose_s"]) >= 0
        assert 0.0 <= r["collision_free_rate"] <= 1.0 and 1 <= r["checked"] <= r["k"]
        assert r["check_paths"] == "best-first" and r["check_s"] > 0
    assert rep["sample_ms"]["mdn"] > 0 and rep["evaluate_sample_ms"] > 0
    # every model trained (the shipped files): the evaluator is still timed
    import fpte

    shipped = Path(fpte.__file__).parent / "assets" / "models"
    w = [
        "--weights",
        f"mdn={shipped / 'mdn.safetensors'}",
        "--weights",
        f"evaluator={shipped / 'evaluator.safetensors'}",
    ]
    assert main([*args, "--k", "1", "--sample-k", "8", *w, "--models", "fresh", "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert set(rep["weights"].values()) != {"fresh"} and rep["evaluate_sample_ms"] > 0
    # without --weights the bench runs the shipped models (diffusion: the default generator)
    args[args.index("mdn")] = "diffusion,mdn"
    assert main([*args, "--k", "1", "--sample-k", "0", "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert {m: Path(f).name for m, f in rep["weights"].items()} == {
        "diffusion": "diffusion_d8.safetensors",
        "mdn": "mdn.safetensors",
        "evaluator": "evaluator.safetensors",
    }


def test_models_teach_trains_a_student_on_the_evaluators_best_teacher_samples(tmp_path: Path) -> None:
    """`fpte models teach` with the shipped teacher and evaluator: a warm-started student file
    whose card says what taught it, whose weights moved; bad students are refused."""
    import torch

    from fpte.models import load_pretrained, model_info
    from fpte.models.weights import load_model

    out = tmp_path / "m.safetensors"
    # four observations of 16 samples: the calibrated evaluator scores few of them >= 0.5, and
    # the test is of the mechanics, so the bar is lowered
    small = ["--observations", "4", "--val-observations", "2", "--samples", "16", "--keep", "4"]
    small += ["--min-score", "0.1"]
    assert main(["models", "teach", "mdn", "--out", str(out), *small, "--epochs", "1", "--lr", "1e-3"]) == 0
    card = model_info(out)["info"]
    assert card["taught"]["teacher"] == "diffusion_d8" and card["taught"]["observations"] == 4
    assert 0 < card["train_attempts"] <= 16 and card["init"]["file"].endswith("mdn.safetensors")
    assert card["command"].startswith("fpte models teach mdn")
    student, shipped = load_model(out, kind="generator"), load_pretrained("mdn")
    moved = [not torch.equal(a, b) for a, b in zip(student.parameters(), shipped.parameters(), strict=True)]
    assert any(moved)
    assert main(["models", "teach", "evaluator", "--out", str(tmp_path / "e.safetensors"), *small]) == 2
    assert main(["models", "teach", "nosuch", "--out", str(tmp_path / "n.safetensors"), *small]) == 2


def test_models_distill_writes_a_student_and_refuses_other_models(tmp_path: Path) -> None:
    """`fpte models distill` on an (untrained, full-size) diffusion file: a student file that
    samples in its own steps and carries its card; the student teaches a student of fewer steps
    (progressive distillation) on its own grid; a cvae, or a student asked for as many steps as
    it takes, is refused."""
    from fpte.models import make_model, model_info, save_model
    from fpte.models.diffusion import DiffusionGenerator
    from fpte.models.weights import load_model

    teacher = save_model(make_model("diffusion"), tmp_path / "t.safetensors", info={"status": "untrained"})
    out = tmp_path / "s.safetensors"
    args = ["--observations", "2", "--student-steps", "4", "--passes", "1", "--steps-per-pass", "2"]
    assert main(["models", "distill", str(teacher), "--out", str(out), *args]) == 0
    student = load_model(out, kind="generator")
    assert isinstance(student, DiffusionGenerator) and student.sampling.steps == 4
    card = model_info(out)["info"]
    assert card["status"].startswith("distilled to 4 DDIM steps from: untrained")
    assert card["distilled"]["observations"] == 2
    assert card["distilled"]["command"].startswith("fpte models distill")
    cvae = save_model(make_model("cvae"), tmp_path / "c.safetensors")
    assert main(["models", "distill", str(cvae), "--out", str(tmp_path / "x.safetensors"), *args]) == 2
    assert main(["models", "distill", str(out), "--out", str(tmp_path / "y.safetensors"), *args]) == 2
    args2 = [a if a != "4" else "2" for a in args]
    out2 = tmp_path / "s2.safetensors"
    assert main(["models", "distill", str(out), "--out", str(out2), *args2]) == 0
    student2 = load_model(out2, kind="generator")
    assert isinstance(student2, DiffusionGenerator) and student2.sampling.steps == 2
    assert student2.config.distilled_steps == 2 and student2.sampling.order == 1
    card2 = model_info(out2)["info"]
    assert card2["distilled"]["teacher_steps"] == 4 and card2["distilled"]["student_steps"] == 2
    assert card2["distilled_from"]["distilled"]["student_steps"] == 4
    assert card2["status"].startswith("distilled to 2 DDIM steps from: distilled to 4")

"""FPTE in the loop: a job whose proposals are partly the learned generator's, ranked by the
evaluator, and whose attempts carry the evaluator's scores; its model files pinned by hash."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fpte.data import open_dataset
from fpte.data.generate import GenerationConfig, SceneGenerator, run_job, with_model_hashes
from fpte.errors import ConfigError
from fpte.models.pretrained import pretrained_path

CFG = GenerationConfig(
    objects="train",
    n_scenes=2,
    grasps_per_scene=6,
    planner="teleport",
    seed=11,
    learned_proposals=3,
    generator="cvae",
    oversample=4,
)


def test_learned_proposals_are_the_evaluators_best_of_the_generators_samples() -> None:
    gen = SceneGenerator(with_model_hashes(CFG))
    p = gen.prepare(0)
    src = np.asarray(p.source)
    n_h = int((src == 0).sum())
    assert (src == 1).sum() == CFG.learned_proposals and np.all(src[:n_h] == 0)  # heuristic first
    learned = p.grasps[np.arange(n_h, len(p.grasps))]
    scores = gen.evaluator.score(p.bps, learned)
    assert np.all(np.diff(scores) <= 1e-6)  # best first
    scene, attempts, _ = gen.label(p)
    assert [a.proposal_source for a in attempts] == list(src)
    for a in attempts:
        assert 0.0 <= a.target_score <= 1.0 and 0.0 <= a.result_score <= 1.0
    np.testing.assert_allclose([a.target_score for a in attempts[n_h:]], scores, rtol=1e-5, atol=1e-6)
    # the scene record holds the camera the scene was observed through
    np.testing.assert_allclose(scene.camera_noise, p.rand.camera.to_vector())
    assert np.any(scene.camera_noise != 0)


def test_a_job_stores_sources_and_scores_and_refuses_changed_weights(tmp_path: Path) -> None:
    ev = tmp_path / "evaluator.safetensors"
    shutil.copy(pretrained_path("evaluator"), ev)
    cfg = replace(CFG, n_scenes=1, evaluator=str(ev))
    run_job(cfg, tmp_path / "job", progress=False)
    ds = open_dataset(tmp_path / "job")
    att = ds.attempts()
    assert set(np.unique(att["proposal_source"]).tolist()) == {0, 1}
    by_source = ds.info().per_source  # `fpte data info`: attempts and positives by source
    assert set(by_source) == {"heuristic", "learned"}
    for i, name in enumerate(("heuristic", "learned")):
        m = att["proposal_source"] == i
        assert (by_source[name].attempts, by_source[name].positives) == (m.sum(), att["label"][m].sum())
    assert np.all((att["result_score"] >= 0) & (att["result_score"] <= 1))
    assert np.any(ds.scenes()["camera_noise"] != 0)  # the scene's camera draw is stored
    with open(ev, "r+b") as f:  # the evaluator file changes under the job
        f.seek(-8, 2)
        f.write(b"\x00" * 8)
    with pytest.raises(ConfigError, match="not the file the job was created with"):
        run_job(replace(cfg, n_scenes=2), tmp_path / "job", progress=False)


def test_learned_proposals_must_leave_the_heuristic_a_share() -> None:
    with pytest.raises(ConfigError, match="learned_proposals"):
        replace(CFG, learned_proposals=6).validate()
    with pytest.raises(ConfigError, match="oversample"):
        replace(CFG, oversample=0).validate()


def test_a_scene_without_a_plannable_draw_is_left_out_and_the_job_goes_on(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from fpte.data import generate
    from fpte.errors import PlanningError

    orig = generate.SceneGenerator.run

    def run(self, scene_id):  # type: ignore[no-untyped-def]
        if scene_id == 0:
            raise PlanningError("no observable object with plannable grasp proposals (test)")
        return orig(self, scene_id)

    monkeypatch.setattr(generate.SceneGenerator, "run", run)
    cfg = replace(CFG, n_scenes=2, learned_proposals=0)
    with pytest.warns(UserWarning, match="scene 0: .*left out"):
        rep = run_job(cfg, tmp_path / "job", progress=False)
    assert rep.scenes_failed == (0,) and rep.scenes_done == 1
    assert set(open_dataset(tmp_path / "job").scenes()["scene_id"].tolist()) == {1}


def test_learned_proposals_fill_a_scene_the_heuristic_finds_nothing_on(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from fpte.errors import PlanningError
    from fpte.grasp import heuristic

    def nothing(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise PlanningError("no heuristic grasp passed the checks (test)")

    monkeypatch.setattr(heuristic, "propose_grasps_detailed", nothing)
    gen = SceneGenerator(with_model_hashes(CFG))
    p = gen.prepare(0)
    assert len(p.grasps) == CFG.learned_proposals and np.all(np.asarray(p.source) == 1)


def test_decision_candidates_are_the_best_scored_free_trajectories_of_fptes_decision() -> None:
    cfg = replace(CFG, learned_from="decision", decision_k=8, learned_proposals=3)
    gen = SceneGenerator(with_model_hashes(cfg))
    plans: list[tuple[object, object]] = []
    scored: list[tuple[object, np.ndarray]] = []
    ev, score, planner_for = gen.evaluator, gen.evaluator.score, gen.planner_for

    class Spy:
        def __init__(self, planner: object) -> None:
            self.planner = planner

        def plan(self, q, targets, world, **kw):  # type: ignore[no-untyped-def]
            plans.append((targets, self.planner.plan(q, targets, world, **kw)))  # type: ignore[attr-defined]
            return plans[-1][1]

    def score_spy(bps, grasps):  # type: ignore[no-untyped-def]
        scored.append((grasps, score(bps, grasps)))
        return scored[-1][1]

    gen.planner_for = lambda T: Spy(planner_for(T))  # type: ignore[method-assign,assignment]
    ev.score = score_spy  # type: ignore[method-assign]
    p = gen.prepare(0)
    assert len(plans) == 2 and len(plans[0][0]) == cfg.decision_k  # the decision, then the attempts
    src = np.asarray(p.source)
    n_h, n_d = int((src == 0).sum()), int((src == 2).sum())
    assert np.all(src[n_h:] == 2) and 1 <= n_d <= cfg.learned_proposals
    # the decision's terminal grasps are the evaluator's second call (after the samples)
    (targets, dplan), (terminal, t_scores) = plans[0], scored[1]
    assert len(terminal) == cfg.decision_k  # type: ignore[arg-type]
    free = np.asarray(dplan.collision_free)  # type: ignore[attr-defined]
    best = np.argsort(-np.where(free, t_scores, -np.inf), kind="stable")[:n_d]
    assert free[best].all() and n_d == min(cfg.learned_proposals, int(free.sum()))
    kept_world = p.grasps[np.arange(n_h, len(src))].to_world(p.T_wo)
    np.testing.assert_allclose(kept_world, targets.Ts_world_palm[best], atol=1e-9)  # type: ignore[attr-defined]
    np.testing.assert_allclose(  # the terminal grasp closes to its proposal's theta_g
        terminal.thetas_grasp[best],
        p.grasps.thetas_grasp[n_h:],
        atol=1e-12,  # type: ignore[attr-defined]
    )
    _, attempts, _ = gen.label(p)
    assert [a.proposal_source for a in attempts] == list(src)


def test_decision_mode_checks_its_settings() -> None:
    with pytest.raises(ConfigError, match="learned_from"):
        replace(CFG, learned_from="oracle").validate()
    with pytest.raises(ConfigError, match="decision_k"):
        replace(CFG, learned_from="decision", decision_k=2).validate()
    with pytest.raises(ConfigError, match="learned_proposals > 0"):
        replace(CFG, learned_from="decision", learned_proposals=0).validate()


def test_a_job_file_without_the_decision_settings_resumes_as_a_proposals_job(tmp_path: Path) -> None:
    import json

    from fpte.data.generate import JOB_FILE

    cfg = replace(CFG, n_scenes=1, learned_proposals=0)
    run_job(cfg, tmp_path / "job", progress=False)
    path = tmp_path / "job" / JOB_FILE
    doc = json.loads(path.read_text())
    for key in ("learned_from", "decision_k"):  # a job file written before these settings
        del doc[key]
    path.write_text(json.dumps(doc))
    rep = run_job(replace(cfg, n_scenes=2), tmp_path / "job", progress=False)
    assert rep.scenes_skipped == 1 and rep.scenes_done == 1
    with pytest.raises(ConfigError, match="oversample"):  # other settings are another job
        run_job(replace(cfg, n_scenes=3, oversample=2), tmp_path / "job", progress=False)

"""Temperature scaling, ECE and reliability bins against their definitions; half-precision model
files and model cards round-trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from fpte.errors import ConfigError, DataError
from fpte.models import GraspEvaluator, TrainingData, load_model, make_model, model_info, save_model
from fpte.models.calibration import (
    expected_calibration_error,
    fit_temperature,
    plot_reliability,
    reliability_bins,
)
from fpte.models.model_card import data_fingerprint, heldout_metrics, update_card

SMALL = {"n_bps": 32, "width": 24, "blocks": 1, "bps_blocks": 1}
D = 9 + 2 * 16


def test_ece_matches_brute_force_definition() -> None:
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 1, 500)
    y = rng.uniform(0, 1, 500) < p**2  # overconfident in the middle
    n_bins = 10
    ece = 0.0
    for b in range(n_bins):
        lo, hi = b / n_bins, (b + 1) / n_bins
        m = (p >= lo) & ((p < hi) if b < n_bins - 1 else (p <= hi))
        if m.any():
            ece += m.sum() / len(p) * abs(p[m].mean() - y[m].mean())
    assert expected_calibration_error(p, y, n_bins) == pytest.approx(ece, abs=1e-12)
    bins = reliability_bins(p, y, n_bins)
    assert bins.counts.sum() == 500 and len(bins.edges) == n_bins + 1


def test_perfectly_calibrated_scores_have_small_ece_and_bad_input_is_refused() -> None:
    rng = np.random.default_rng(1)
    p = rng.uniform(0, 1, 200_000)
    y = rng.uniform(0, 1, p.shape) < p
    assert expected_calibration_error(p, y) < 0.01
    assert expected_calibration_error(np.full(1000, 0.9), np.zeros(1000, bool)) == pytest.approx(0.9)
    with pytest.raises(DataError):
        reliability_bins([1.5], [True])
    with pytest.raises(ConfigError):
        reliability_bins([0.5], [True], n_bins=0)


def _data(n_scenes: int = 40, per_scene: int = 25, seed: int = 0) -> TrainingData:
    g = torch.Generator().manual_seed(seed)
    bps = torch.rand(n_scenes, 1, 32, generator=g) * 0.2
    scene_row = torch.arange(n_scenes).repeat_interleave(per_scene)
    grasps = torch.randn(len(scene_row), D, generator=g)
    labels = (torch.rand(len(scene_row), generator=g) < 0.4).float()
    return TrainingData(bps, scene_row, grasps, labels)


def _overconfident(n_scenes: int = 80, per_scene: int = 50) -> tuple[TrainingData, GraspEvaluator]:
    """Labels drawn from known log-odds z ~ N(0, 1.5^2), and an evaluator whose logits are 5 z:
    right in ranking, five times too confident."""
    data = _data(n_scenes, per_scene)
    g = torch.Generator().manual_seed(3)
    z = 1.5 * torch.randn(len(data), generator=g)
    labels = (torch.rand(len(data), generator=g) < torch.sigmoid(z)).float()
    data = TrainingData(data.bps, data.scene_row, data.grasps, labels)
    torch.manual_seed(0)
    ev = make_model("evaluator", **SMALL)
    assert isinstance(ev, GraspEvaluator)
    ev.fit_normalizers(data.bps[:, 0], data.grasps)
    lookup = {tuple(r.tolist()): float(5.0 * s) for r, s in zip(data.grasps[:, :3], z, strict=True)}

    def raw(bps: torch.Tensor, grasps: torch.Tensor) -> torch.Tensor:
        return torch.tensor([lookup[tuple(r.tolist())] for r in grasps[:, :3]])

    ev.raw_logits = raw  # type: ignore[method-assign]
    return data, ev


def test_fit_temperature_undoes_a_known_overconfidence() -> None:
    """Logits 5x the true log-odds: the fitted temperature is near 5, and NLL and ECE fall."""
    data, ev = _overconfident()
    res = fit_temperature(ev, data)
    assert 4.0 < res.temperature < 6.2
    assert res.nll_after < res.nll_before
    assert res.ece_after < res.ece_before
    assert float(ev.temperature) == pytest.approx(res.temperature)
    # the calibrated probabilities are the raw ones at logit / T
    bps, g, _ = data.batch(torch.arange(5))
    expect = torch.sigmoid(ev.raw_logits(bps, g) / res.temperature)
    assert torch.allclose(ev.predict(bps, g), expect, atol=1e-6)


def test_fit_temperature_needs_both_outcomes() -> None:
    data = _data()
    one_class = TrainingData(data.bps, data.scene_row, data.grasps, torch.ones_like(data.labels))
    ev = make_model("evaluator", **SMALL)
    assert isinstance(ev, GraspEvaluator)
    with pytest.raises(DataError, match="both"):
        fit_temperature(ev, one_class)
    with pytest.raises(ConfigError):
        ev.set_temperature(0.0)


@pytest.mark.parametrize("name", ["evaluator", "cvae"])
def test_half_storage_round_trip_and_card(tmp_path: Path, name: str) -> None:
    """float16 matrices: about half the bytes, outputs within float16 rounding, the card kept
    and extended by update_card."""
    torch.manual_seed(0)
    m = make_model(name, **SMALL)
    data = _data()
    m.fit_normalizers(data.bps[:, 0], data.grasps)
    if isinstance(m, GraspEvaluator):
        m.set_temperature(2.5)
    full = save_model(m, tmp_path / "full.safetensors", info={"status": "x"})
    half = save_model(m, tmp_path / "half.safetensors", info={"status": "x"}, half=True)
    assert half.stat().st_size < 0.7 * full.stat().st_size
    a, b = load_model(full), load_model(half)
    bps, g, _ = data.batch(torch.arange(8))
    if isinstance(a, GraspEvaluator) and isinstance(b, GraspEvaluator):
        assert float(b.temperature) == 2.5
        assert torch.allclose(a.predict(bps, g), b.predict(bps, g), atol=5e-3)
        assert not torch.equal(a.head.stem.weight, b.head.stem.weight)  # really rounded
    update_card(half, {"test": {"ap": 0.5}})
    info = model_info(half)["info"]
    assert info == {"status": "x", "test": {"ap": 0.5}}
    assert half.stat().st_size < 0.7 * full.stat().st_size  # storage kept


def test_heldout_metrics_and_fingerprint(tmp_path: Path) -> None:
    data = _data()
    f1, f2 = data_fingerprint(data), data_fingerprint(_data(seed=1))
    assert f1["attempts"] == len(data) and f1["sha256"] != f2["sha256"]
    assert f1 == data_fingerprint(_data())
    m = make_model("evaluator", **SMALL)
    m.fit_normalizers(data.bps[:, 0], data.grasps)
    path = save_model(m, tmp_path / "ev.safetensors")
    out = heldout_metrics(path, data)
    assert 0.0 <= out["ece"] <= 1.0 and 0.0 <= out["ap"] <= 1.0
    assert sum(out["reliability"]["counts"]) == len(data)
    bins = reliability_bins(np.linspace(0, 1, 50), np.arange(50) % 2 == 0)
    png = plot_reliability({"test": bins}, tmp_path / "rel.png")
    assert png.stat().st_size > 1000


def test_choice_calibration_reads_the_top_of_each_scene() -> None:
    """Three scenes; the top of each is found whatever the order of the rows, and coverage and
    precision at the threshold count only those tops (hand-computed)."""
    from fpte.models.calibration import choice_calibration

    p = np.array([0.2, 0.95, 0.5, 0.91, 0.3, 0.6, 0.7, 0.1])
    y = np.array([1, 0, 1, 1, 0, 1, 0, 1])
    scene = np.array([7, 7, 3, 3, 3, 9, 9, 9])
    c = choice_calibration(p, y, scene, threshold=0.9)
    # tops: scene 7 -> 0.95 (fail), scene 3 -> 0.91 (success), scene 9 -> 0.7 (fail)
    assert c.scenes == 3
    assert c.top_mean_score == pytest.approx((0.95 + 0.91 + 0.7) / 3)
    assert c.top_success_rate == pytest.approx(1 / 3)
    assert c.coverage == pytest.approx(2 / 3) and c.precision == pytest.approx(0.5)
    perm = np.random.default_rng(0).permutation(len(p))
    assert choice_calibration(p[perm], y[perm], scene[perm], 0.9) == c
    assert np.isnan(choice_calibration(p, y, scene, threshold=1.0).precision)
    with pytest.raises(DataError):
        choice_calibration(p, y, scene[:-1])
    with pytest.raises(ConfigError):
        choice_calibration(p, y, scene, threshold=1.5)


def test_fit_choice_temperature_recovers_a_known_underconfidence() -> None:
    """Chosen grasps whose true success odds are the scores' log-odds times 2 (an
    under-confident evaluator at the choice): the fitted choice temperature is near 0.5."""
    from fpte.models.calibration import fit_choice_temperature

    rng = np.random.default_rng(0)
    z = rng.normal(1.0, 1.5, size=4000)
    scores = 1 / (1 + np.exp(-z))
    y = rng.random(4000) < 1 / (1 + np.exp(-2.0 * z))
    t = fit_choice_temperature(scores, y)
    assert 0.44 < t < 0.57
    with pytest.raises(DataError, match="both outcomes"):
        fit_choice_temperature(scores[:50], np.ones(50, bool))


def test_choice_temperature_maps_scores_monotonically_and_round_trips(tmp_path: Path) -> None:
    """`score` is predict's probability at logit / choice temperature: the same ranking, the
    chosen scores moved; saved and loaded with the file; a file without it loads with 1."""
    from fpte.grasp import Grasps

    torch.manual_seed(0)
    ev = make_model("evaluator", **SMALL)
    assert isinstance(ev, GraspEvaluator)
    data = _data()
    ev.fit_normalizers(data.bps[:, 0], data.grasps)
    bps = data.bps[0, 0].numpy()
    g = Grasps.from_vector(data.grasps[:32].numpy(), ev.config.n_hand)
    base = ev.score(bps, g)
    ev.set_choice_temperature(0.5)
    sharp = ev.score(bps, g)
    np.testing.assert_array_equal(np.argsort(base), np.argsort(sharp))
    z = np.log(base / (1 - base))
    np.testing.assert_allclose(sharp, 1 / (1 + np.exp(-z / 0.5)), rtol=1e-9)
    path = save_model(ev, tmp_path / "ev.safetensors")
    back = load_model(path)
    assert isinstance(back, GraspEvaluator) and float(back.choice_temperature) == 0.5
    # a file written before the buffer existed: the buffer is left out, the default is 1
    from safetensors.torch import load_file, save_file

    from fpte.models.weights import read_header

    tensors = load_file(str(path))
    del tensors["choice_temperature"]
    old = tmp_path / "old.safetensors"
    save_file(tensors, str(old), metadata=read_header(path))
    legacy = load_model(old)
    assert isinstance(legacy, GraspEvaluator) and float(legacy.choice_temperature) == 1.0
    with pytest.raises(ConfigError):
        ev.set_choice_temperature(float("nan"))

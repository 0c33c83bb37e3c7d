"""Every registered model: shapes, gradients, save -> load -> identical outputs, bad input."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from fpte.errors import ConfigError, ModelError, NonFiniteError, ShapeError
from fpte.models import (
    GraspEvaluator,
    GraspGenerator,
    available_models,
    load_model,
    make_model,
    model_info,
    save_model,
)

SMALL = {"n_bps": 32, "width": 24, "blocks": 1, "bps_blocks": 1}
D = 9 + 2 * 16


def _batch(B: int = 6, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    y = (torch.rand(B, generator=g) > 0.5).float()
    y[0], y[1] = 1.0, 0.0
    return torch.rand(B, 32, generator=g) * 0.2, torch.randn(B, D, generator=g), y


def test_registry_lists_all_kinds() -> None:
    assert set(available_models("generator")) == {"cvae", "diffusion", "mdn"}
    assert available_models("evaluator") == ["evaluator"]
    with pytest.raises(ConfigError, match="unknown model 'gan'"):
        make_model("gan")


@pytest.mark.parametrize("name", available_models())
def test_loss_is_finite_and_reaches_every_parameter(name: str) -> None:
    torch.manual_seed(0)
    m = make_model(name, **SMALL)
    bps, g, y = _batch()
    m.fit_normalizers(bps, g)
    out = m.loss(bps, g, y)
    assert torch.isfinite(out["loss"])
    out["loss"].backward()
    no_grad = [n for n, p in m.named_parameters() if p.grad is None or not torch.any(p.grad != 0)]
    assert not no_grad, f"{name}: parameters without gradient: {no_grad}"


@pytest.mark.parametrize("name", available_models())
def test_outputs_shapes_and_bad_input(name: str) -> None:
    m = make_model(name, **SMALL)
    bps, g, y = _batch()
    if isinstance(m, GraspGenerator):
        assert m.sample(bps[:3], 5).shape == (3, 5, D)
        with pytest.raises(ConfigError):
            m.sample(bps, 0)
    else:
        assert isinstance(m, GraspEvaluator)
        p = m.predict(bps, g)
        assert p.shape == (6,) and bool(((p > 0) & (p < 1)).all())
        with pytest.raises(ShapeError):
            m.predict(bps[:3], g)
        with pytest.raises(ConfigError, match="labels"):
            m.loss(bps, g)
    with pytest.raises(ShapeError, match=r"\(B, 32\)"):
        m.loss(torch.rand(6, 31), g, y)
    with pytest.raises(ShapeError, match=r"\(B, 41\)"):
        m.loss(bps, g[:, :40], y)
    bad = bps.clone()
    bad[2, 3] = float("nan")
    with pytest.raises(NonFiniteError):
        m.loss(bad, g, y)


@pytest.mark.parametrize("name", available_models())
def test_save_load_round_trip_gives_identical_outputs(name: str, tmp_path: Path) -> None:
    torch.manual_seed(1)
    m = make_model(name, **SMALL)
    bps, g, y = _batch()
    m.fit_normalizers(bps, g)  # buffers must travel too
    path = save_model(m, tmp_path / f"{name}.safetensors", info={"note": "test"})
    back = load_model(path)
    assert type(back) is type(m) and back.config == m.config
    assert model_info(path)["info"] == {"note": "test"}
    for k, v in m.state_dict().items():
        assert torch.equal(v, back.state_dict()[k]), k
    if isinstance(m, GraspGenerator):
        a = m.sample(bps, 4, torch.Generator().manual_seed(3))
        b = back.sample(bps, 4, torch.Generator().manual_seed(3))
    else:
        a, b = m.predict(bps, g), back.predict(bps, g)
    assert torch.equal(a, b)


def test_model_file_errors(tmp_path: Path) -> None:
    m = make_model("cvae", **SMALL)
    good = save_model(m, tmp_path / "cvae.safetensors")
    with pytest.raises(ModelError, match="no such model file"):
        load_model(tmp_path / "missing.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a safetensors file at all")
    with pytest.raises(ModelError, match="not a readable safetensors"):
        load_model(junk)
    cut = tmp_path / "cut.safetensors"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(ModelError):
        load_model(cut)
    with pytest.raises(ModelError, match="where an evaluator was asked for"):
        load_model(good, kind="evaluator")
    with pytest.raises(ModelError, match=".safetensors"):
        save_model(m, tmp_path / "cvae.pt")
    # a file whose header config does not fit its tensors
    from safetensors.torch import load_file, save_file

    tensors = load_file(str(good))
    from safetensors import safe_open

    with safe_open(str(good), framework="pt") as f:
        meta = dict(f.metadata())
    meta["fpte_config"] = meta["fpte_config"].replace('"width": 24', '"width": 25')
    odd = tmp_path / "odd.safetensors"
    save_file(tensors, str(odd), metadata=meta)
    with pytest.raises(ModelError, match="shapes differ"):
        load_model(odd)
    assert good.exists() and load_model(good).config == m.config  # nothing lost


def test_configs_reject_bad_values() -> None:
    from fpte.models import CvaeConfig, DiffusionConfig, EvaluatorConfig, MdnConfig

    for cls, field, value in [
        (CvaeConfig, "latent", 0),
        (DiffusionConfig, "steps", 1),
        (MdnConfig, "components", 0),
        (EvaluatorConfig, "hard_negatives", -1.0),
        (CvaeConfig, "width", 0),
        (CvaeConfig, "dropout", 1.0),
    ]:
        with pytest.raises(ConfigError):
            cls(**{field: value})
    with pytest.raises(ConfigError, match="unknown fields"):
        CvaeConfig.from_dict({**dataclasses.asdict(CvaeConfig()), "depth": 3})

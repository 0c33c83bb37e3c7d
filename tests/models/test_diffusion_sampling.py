"""Diffusion sampling: DDIM (few deterministic steps) and the original DDPM chain both turn
N(0, I) into the data distribution when the noise predictor is exact (Gaussian data, where the
optimal eps(x_t, t) is known in closed form); DDIM calls the denoiser ``steps`` times and
depends on its seed only through the starting noise."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fpte.errors import ConfigError
from fpte.models import make_model
from fpte.models.diffusion import DiffusionGenerator, DiffusionSampling, ddim_timesteps

MU, SIGMA = 0.8, 0.5  # standardized data: N(MU, SIGMA^2) per coordinate


def _exact(model: DiffusionGenerator, calls: list[int]) -> None:
    ab_all = model.alpha_bar

    def eps(ctx: object, x: torch.Tensor, t: int) -> torch.Tensor:
        calls.append(1)
        ab = ab_all[t]
        return (1 - ab).sqrt() * (x - ab.sqrt() * MU) / (ab * SIGMA**2 + 1 - ab)

    model._step_eps = eps  # type: ignore[method-assign]


@pytest.mark.parametrize(
    ("method", "steps", "order", "std_tol"),
    [("ddim", 8, 2, 0.02), ("ddim", 20, 2, 0.01), ("ddim", 20, 1, 0.04), ("ddpm", 8, 2, 0.03)],
)
def test_samples_follow_the_data_with_an_exact_noise_predictor(
    method: str, steps: int, order: int, std_tol: float
) -> None:
    model = make_model("diffusion", width=32, bps_blocks=0, blocks=0, n_bps=8)
    assert isinstance(model, DiffusionGenerator)
    model.sampling = DiffusionSampling(method, steps, order)  # type: ignore[arg-type]
    calls: list[int] = []
    _exact(model, calls)
    g = torch.Generator().manual_seed(0)
    x = model._sample_normalized(torch.zeros(1, 32), 4000, g).reshape(-1).numpy()
    T = model.config.steps
    assert len(calls) == (len(ddim_timesteps(T, steps)) - 1 if method == "ddim" else T)
    assert abs(x.mean() - MU) < 0.02
    assert abs(x.std() - SIGMA) < std_tol


def test_ddim_is_deterministic_given_the_seed_and_ddpm_stays_available() -> None:
    model = make_model("diffusion", width=32, bps_blocks=1, blocks=1, n_bps=8)
    assert isinstance(model, DiffusionGenerator)
    assert model.sampling == DiffusionSampling("ddim", 32, 2, "auto")  # the default: few steps
    bps = torch.linspace(0.0, 1.0, 8)[None]

    def draw(seed: int) -> np.ndarray:
        return model.sample(bps, 16, torch.Generator().manual_seed(seed)).numpy()

    a, b, c = draw(3), draw(3), draw(4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    model.sampling = DiffusionSampling("ddpm")
    assert not np.allclose(a, draw(3))
    assert "sampling" not in model.config.to_dict()  # the weights file's config is unchanged


def test_ddim_timesteps_and_validation() -> None:
    assert ddim_timesteps(100, 4) == [100, 56, 25, 6, 0]
    for T, n in ((100, 8), (100, 1), (7, 3), (3, 10)):
        ts = ddim_timesteps(T, n)
        assert ts[0] == T and ts[-1] == 0 and all(a > b for a, b in zip(ts, ts[1:], strict=False))
        assert len(ts) <= min(n, T) + 1
    with pytest.raises(ConfigError):
        DiffusionSampling("euler")  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        DiffusionSampling("ddim", 0)
    with pytest.raises(ConfigError):
        DiffusionSampling("ddim", 8, 3)


def test_a_sampling_step_equals_the_denoiser_on_the_concatenated_input() -> None:
    """The per-step shortcut (features and time through the stem once) is the same function."""
    torch.manual_seed(0)
    model = make_model("diffusion", width=32, bps_blocks=1, blocks=2, n_bps=8)
    assert isinstance(model, DiffusionGenerator)
    model.sampling = DiffusionSampling(precision="float32")
    features, x = torch.randn(3, 32), torch.randn(3 * 5, model.config.grasp_dim)
    with torch.no_grad():
        ctx = model._step_context(features, 5)
        for t in (1, 37, 100):
            f = features[:, None].expand(3, 5, 32).reshape(15, 32)
            full = model._eps(f, x, torch.full((15,), t))
            torch.testing.assert_close(model._step_eps(ctx, x, t), full, rtol=1e-5, atol=1e-5)


def test_bfloat16_sampling_stays_close_to_float32() -> None:
    """bf16 matrix products round to ~3 significant digits: the samples move, but little."""
    torch.manual_seed(0)
    model = make_model("diffusion", width=64, bps_blocks=1, blocks=2, n_bps=8)
    assert isinstance(model, DiffusionGenerator)
    bps = torch.linspace(0.0, 1.0, 8)[None]

    def draw(precision: str) -> torch.Tensor:
        model.sampling = DiffusionSampling(precision=precision)  # type: ignore[arg-type]
        return model._sample_normalized(model.encode_bps(bps), 64, torch.Generator().manual_seed(1))

    a, b = draw("float32"), draw("bfloat16")
    assert a.dtype == b.dtype == torch.float32
    assert not torch.equal(a, b)
    assert (a - b).abs().mean() < 0.05 * a.abs().mean()
    with pytest.raises(ConfigError):
        DiffusionSampling(precision="half")  # type: ignore[arg-type]


def test_the_mixed_precision_trunk_is_the_denoiser_after_its_stem() -> None:
    """`MixedTrunk` re-arranges the denoiser (pre-cast, transposed weights; float32 sums): in
    float32 it is the same function, in bfloat16 it differs by the products' rounding only, and
    it refuses a training-mode model whose dropout would change the function."""
    torch.manual_seed(0)
    model = make_model("diffusion", width=64, bps_blocks=1, blocks=3, n_bps=8)
    assert isinstance(model, DiffusionGenerator)
    d = model.denoiser
    h = torch.randn(40, 64)
    with torch.no_grad():
        ref = d.trunk(h)
        torch.testing.assert_close(d.mixed_trunk(torch.float32)(h), ref, rtol=1e-5, atol=1e-5)
        bf = d.mixed_trunk(torch.bfloat16)(h)
    assert bf.dtype == torch.float32
    assert 0 < (bf - ref).abs().max() < 0.05 * ref.abs().max()
    dropped = make_model("diffusion", width=64, bps_blocks=1, blocks=1, n_bps=8, dropout=0.1)
    assert isinstance(dropped, DiffusionGenerator)
    with pytest.raises(ValueError, match="eval mode"):
        dropped.denoiser.mixed_trunk(torch.bfloat16)
    dropped.eval()
    dropped.denoiser.mixed_trunk(torch.bfloat16)  # eval mode: dropout is the identity

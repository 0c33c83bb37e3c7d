"""One denoising step of the shipped diffusion generator, three ways, and whole samples.

The step after the stem (residual blocks, norm, head) on ``K`` rows: in float32, under
``torch.autocast`` (bfloat16, the sampler before 0.12.0) and as `MixedTrunk` (products
in bfloat16 from pre-cast weights, the rest float32, the sampler now); then
``DiffusionGenerator.sample`` at K for each precision setting. Minimum of ``--repeat`` calls
after two warm-ups, one process, same inputs.

    python benchmarks/bench_diffusion_step.py [--k 512] [--threads 2] [--repeat 30]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch

from fpte.models.diffusion import DiffusionGenerator, DiffusionSampling
from fpte.models.pretrained import load_pretrained


def best_ms(f: Callable[[], object], repeat: int) -> float:
    f()
    f()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return 1e3 * min(ts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--k", type=int, default=512)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=30)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = load_pretrained("diffusion").eval()
    assert isinstance(model, DiffusionGenerator)
    d = model.denoiser
    g = torch.Generator().manual_seed(0)
    h = torch.randn(args.k, model.config.width, generator=g)
    bps = torch.rand(1, model.config.n_bps, generator=g) * 0.1
    with torch.inference_mode():
        ref = d.trunk(h)
        mixed = d.mixed_trunk(torch.bfloat16)
        rows = {"float32": best_ms(lambda: d.trunk(h), args.repeat)}
        with torch.autocast("cpu", dtype=torch.bfloat16):
            rows["autocast bf16"] = best_ms(lambda: d.trunk(h), args.repeat)
            dev_auto = (d.trunk(h).float() - ref).abs().max().item()
        rows["MixedTrunk bf16"] = best_ms(lambda: mixed(h), args.repeat)
        dev_mixed = (mixed(h) - ref).abs().max().item()
        print(f"one step after the stem, {args.k} rows, {args.threads} threads (ms):")
        for name, ms in rows.items():
            print(f"  {name:16s} {ms:7.3f}")
        print(f"  max deviation from float32: autocast {dev_auto:.4f}, MixedTrunk {dev_mixed:.4f}")
        print(f"sample K = {args.k}, {model.sampling.steps} DDIM steps (ms):")
        for precision in ("float32", "bfloat16"):
            model.sampling = DiffusionSampling(precision=precision)  # type: ignore[arg-type]
            ms = best_ms(lambda: model.sample(bps, args.k), max(3, args.repeat // 5))
            print(f"  {precision:16s} {ms:7.2f}")


if __name__ == "__main__":
    main()

"""Write / read throughput of the grasp dataset shards (not part of the test suite).

    python benchmarks/bench_data_io.py --attempts 100000 --json out.json

Synthetic records with the real dimensions (P=4096 BPS, N=2048 cloud, H=16, 32 attempts/scene).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "data"))
from data_records import make_scene  # noqa: E402

from fpte.bps import BpsConfig  # noqa: E402
from fpte.data import (  # noqa: E402
    DatasetMeta,
    GraspDataset,
    GraspIterableDataset,
    ShardWriter,
    open_dataset,
)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--attempts", type=int, default=100_000)
    ap.add_argument("--per-scene", type=int, default=32)
    ap.add_argument("--commit-every", type=int, nargs="+", default=[1, 32])
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    meta = DatasetMeta("lbr4_allegro", BpsConfig(4096, 0.15, 0), 2048, 16, 23)
    n_scenes = args.attempts // args.per_scene
    protos = [make_scene(i, args.per_scene, meta) for i in range(8)]
    results: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for ce in args.commit_every:
            d = Path(tmp) / f"ds-{ce}"
            t = time.perf_counter()
            with ShardWriter(d, 0, meta, commit_every=ce) as w:
                for s in range(n_scenes):
                    sc, at = protos[s % len(protos)]
                    w.append_scene(
                        dataclasses.replace(sc, scene_id=s),
                        [dataclasses.replace(a, scene_id=s) for a in at],
                    )
            dt = time.perf_counter() - t
            results[f"write_attempts_per_s_commit_every_{ce}"] = n_scenes * args.per_scene / dt
            size = sum(f.stat().st_size for f in d.rglob("*") if f.is_file())
            results[f"bytes_on_disk_commit_every_{ce}"] = size
            print(f"write commit_every={ce}: {dt:.1f} s, {size / 1e6:.0f} MB", flush=True)
        d = Path(tmp) / f"ds-{args.commit_every[0]}"
        n = n_scenes * args.per_scene
        t = time.perf_counter()
        open_dataset(d)
        results["open_dataset_s"] = time.perf_counter() - t
        t = time.perf_counter()
        open_dataset(d).verify()
        results["verify_attempts_per_s"] = n / (time.perf_counter() - t)
        t = time.perf_counter()
        ds = GraspDataset(d)
        results["map_load_attempts_per_s"] = n / (time.perf_counter() - t)
        loader = torch.utils.data.DataLoader(ds, batch_size=512, shuffle=True)
        t = time.perf_counter()
        for _ in loader:
            pass
        results["map_dataloader_batch512_attempts_per_s"] = n / (time.perf_counter() - t)
        it = GraspIterableDataset(d)
        t = time.perf_counter()
        for _ in it:
            pass
        results["iterable_samples_per_s"] = n / (time.perf_counter() - t)
        loader = torch.utils.data.DataLoader(it, batch_size=512)
        t = time.perf_counter()
        for _ in loader:
            pass
        results["iterable_dataloader_batch512_attempts_per_s"] = n / (time.perf_counter() - t)
    for k, v in results.items():
        print(f"{k}: {v:,.1f}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    _ = np


if __name__ == "__main__":
    main()

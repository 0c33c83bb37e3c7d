"""Datasets across shards: integrity, statistics, torch datasets (map-style and streaming)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from data_records import META, OBJECTS, make_scene
from torch.utils.data import DataLoader

from fpte.bps import BpsConfig
from fpte.data import (
    SCHEMA_VERSION,
    GraspDataset,
    GraspIterableDataset,
    ShardWriter,
    open_dataset,
)
from fpte.errors import ConfigError, DataError
from fpte.grasp import Grasps

# shard 0: scenes 0..5, shard 1: scenes 6..10 (scene 8 without attempts)
N_ATTEMPTS = {s: (0 if s == 8 else 3 + s % 4) for s in range(11)}
SHARDS = {0: list(range(6)), 1: list(range(6, 11))}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("ds")
    recs = {}
    for k, ids in SHARDS.items():
        with ShardWriter(root, k, META) as w:
            for s in ids:
                recs[s] = make_scene(s, N_ATTEMPTS[s])
                w.append_scene(*recs[s])
    return root, recs


def _all_attempts(recs: dict) -> list:
    return [(recs[s][0], a) for s in sorted(recs) for a in recs[s][1]]


def test_open_counts_and_verify(dataset: tuple[Path, dict]) -> None:
    root, recs = dataset
    r = open_dataset(root)
    assert len(r.shards) == 2
    assert r.n_scenes == 11 and r.n_attempts == sum(N_ATTEMPTS.values())
    assert sorted(r.scenes(["scene_id"])["scene_id"].tolist()) == list(range(11))
    assert r.object_names == tuple(sorted(OBJECTS))
    r.verify()
    got = [(s.scene_id, len(a)) for s, a in r.records()]
    assert got == [(s, N_ATTEMPTS[s]) for s in range(11)]


def test_info_counts_and_positive_rate_per_object(dataset: tuple[Path, dict]) -> None:
    root, recs = dataset
    info = open_dataset(root).info()
    atts = _all_attempts(recs)
    pos = sum(a.label for _, a in atts)
    assert (info.shards, info.scenes, info.attempts, info.positives) == (2, 11, len(atts), pos)
    assert info.positive_rate == pytest.approx(pos / len(atts))
    assert info.schema_version == SCHEMA_VERSION and info.meta == META.to_attrs()
    for name in OBJECTS:
        mine = [a for s, a in atts if s.object_name == name]
        st = info.per_object[name]
        assert st.scenes == sum(recs[s][0].object_name == name for s in recs)
        assert st.attempts == len(mine)
        assert st.positives == sum(a.label for a in mine)
        assert st.positive_rate == pytest.approx(st.positives / st.attempts)
    fab = [a for _, a in atts if a.planner == "fabrics"]
    assert info.per_planner["fabrics"].attempts == len(fab)
    doc = json.loads(info.to_json())
    assert doc["attempts"] == len(atts) and doc["per_object"]["mug"]["attempts"] > 0


def test_duplicate_scene_ids_across_shards(tmp_path: Path) -> None:
    for k in (0, 1):
        with ShardWriter(tmp_path, k, META) as w:
            w.append_scene(*make_scene(10 + k, 2))
            w.append_scene(*make_scene(5, 2))
    with pytest.raises(DataError, match=r"scene ids \[5\].*shard-0000.*shard-0001"):
        open_dataset(tmp_path)


def test_meta_mismatch_across_shards(tmp_path: Path) -> None:
    other = dataclasses.replace(META, bps=BpsConfig(n_points=64, radius=0.15, seed=1))
    with ShardWriter(tmp_path, 0, META) as w:
        w.append_scene(*make_scene(0, 2))
    with ShardWriter(tmp_path, 1, other) as w:
        w.append_scene(*make_scene(1, 2, other))
    with pytest.raises(DataError, match=r"shard-0001.*metadata differs.*seed"):
        open_dataset(tmp_path)


def test_empty_or_missing_dir(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no shards"):
        open_dataset(tmp_path)
    with pytest.raises(DataError, match="does not exist"):
        open_dataset(tmp_path / "nope")


def _expected(recs: dict, grasp: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    atts = _all_attempts(recs)
    f32 = lambda x: np.asarray(x, dtype=np.float32).astype(np.float64)  # noqa: E731
    if grasp == "result":
        g = Grasps.create(
            [f32(a.result_T_object_hand) for _, a in atts],
            [f32(a.result_theta_pre) for _, a in atts],
            [f32(a.target_theta_grasp) for _, a in atts],
        )
    else:
        g = Grasps.create(
            [f32(a.target_T_object_hand) for _, a in atts],
            [f32(a.target_theta_pre) for _, a in atts],
            [f32(a.target_theta_grasp) for _, a in atts],
        )
    bps = np.stack([np.float32(s.bps) for s, _ in atts])
    label = np.array([a.label for _, a in atts], dtype=np.float32)
    return bps, g.to_vector(), label


@pytest.mark.parametrize("grasp", ["result", "target"])
def test_map_dataset_matches_records(dataset: tuple[Path, dict], grasp: str) -> None:
    root, recs = dataset
    ds = GraspDataset(root, grasp=grasp)  # type: ignore[arg-type]
    bps, vec, label = _expected(recs, grasp)
    assert len(ds) == len(label)
    h = META.n_hand_joints
    for i in range(len(ds)):
        s = ds[i]
        assert s.bps.shape == (64,) and s.grasp.shape == (9 + 2 * h,) and s.label.shape == ()
        assert s.bps.dtype == s.grasp.dtype == s.label.dtype == torch.float32
        np.testing.assert_array_equal(s.bps.numpy(), bps[i])
        np.testing.assert_allclose(s.grasp.numpy(), vec[i], atol=1e-6)
        assert float(s.label) == label[i]
    batch = next(iter(DataLoader(ds, batch_size=5)))
    assert batch.bps.shape == (5, 64) and batch.grasp.shape == (5, 9 + 2 * h)
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_result_and_target_vectors_differ(dataset: tuple[Path, dict]) -> None:
    root, _ = dataset
    a, b = GraspDataset(root), GraspDataset(root, grasp="target")
    h = META.n_hand_joints
    assert not torch.equal(a.grasps[:, : 9 + h], b.grasps[:, : 9 + h])
    assert torch.equal(a.grasps[:, 9 + h :], b.grasps[:, 9 + h :])  # same theta_g
    with pytest.raises(ConfigError, match="grasp must be"):
        GraspDataset(root, grasp="terminal")  # type: ignore[arg-type]


def test_filters_and_splits(dataset: tuple[Path, dict]) -> None:
    root, recs = dataset
    r = open_dataset(root)
    ds = GraspDataset(root, objects=["mug"])
    mug = [a for s, a in _all_attempts(recs) if s.object_name == "mug"]
    assert len(ds) == len(mug)
    assert ds.labels.tolist() == [float(a.label) for a in mug]
    train, val = r.split_scene_ids(0.3, seed=1)
    assert train | val == set(range(11)) and not train & val and len(val) == 3
    assert len(GraspDataset(root, scene_ids=train)) + len(GraspDataset(root, scene_ids=val)) == len(
        GraspDataset(root)
    )
    tr, va = r.split_scene_ids(0.34, seed=0, by="object")
    objs = lambda ids: {recs[s][0].object_name for s in ids}  # noqa: E731
    assert len(objs(va)) == 1 and not objs(tr) & objs(va)
    assert r.split_scene_ids(0.3, seed=1) == (train, val)  # deterministic
    with pytest.raises(ConfigError, match="not in the dataset"):
        GraspDataset(root, objects=["banana"])


def _rows(samples: list) -> np.ndarray:
    """Each sample as one row (bps, grasp, label), sorted, to compare multisets."""
    rows = np.stack([np.concatenate([s.bps.numpy(), s.grasp.numpy(), [s.label.item()]]) for s in samples])
    return rows[np.lexsort(rows.T[::-1])]


def test_iterable_single_process_matches_map(dataset: tuple[Path, dict]) -> None:
    root, _ = dataset
    mp = GraspDataset(root)
    it = GraspIterableDataset(root, block_size=4)
    samples = list(it)
    assert len(it) == len(mp) == len(samples)
    np.testing.assert_array_equal(_rows(samples), _rows([mp[i] for i in range(len(mp))]))
    # unshuffled: the same order as the map-style dataset
    assert torch.equal(torch.stack([s.grasp for s in samples]), mp.grasps)
    filt = GraspIterableDataset(root, objects=["box"], block_size=5)
    assert len(list(filt)) == len(filt) == len(GraspDataset(root, objects=["box"]))


def test_iterable_two_workers_each_attempt_exactly_once(dataset: tuple[Path, dict]) -> None:
    root, _ = dataset
    mp = GraspDataset(root)
    want = _rows([mp[i] for i in range(len(mp))])
    it = GraspIterableDataset(root, block_size=3, shuffle=True, seed=4)
    orders = []
    for epoch in (0, 1):
        it.set_epoch(epoch)
        loader = DataLoader(it, batch_size=4, num_workers=2)
        batches = list(loader)
        got = [type(mp[0])(b.bps[j], b.grasp[j], b.label[j]) for b in batches for j in range(len(b.label))]
        assert len(got) == len(mp)
        np.testing.assert_array_equal(_rows(got), want)
        orders.append(torch.cat([b.grasp for b in batches]))
    assert not torch.equal(orders[0], orders[1])  # the epoch changes the shuffle


def test_paper_filter_drops_attempts_with_unintended_contact(dataset: tuple[Path, dict]) -> None:
    root, recs = dataset
    pairs = _all_attempts(recs)
    clean = [(sc, a) for sc, a in pairs if not a.unintended_contact]
    assert 0 < len(clean) < len(pairs)  # the synthetic data has some of each
    ds = GraspDataset(root, drop_unintended_contact=True)
    assert len(ds) == len(clean)
    assert [float(ds[i].label) for i in range(len(ds))] == [float(a.label) for _, a in clean]
    for i, (sc, _) in enumerate(clean):
        np.testing.assert_array_equal(ds[i].bps.numpy(), sc.bps.astype(np.float32))
    assert len(GraspDataset(root)) == len(pairs)  # off by default

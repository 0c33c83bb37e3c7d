"""Training tensors from a dataset directory, cloud augmentation, and `fpte train` end to end."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parents[1] / "data"))
from data_records import META, write_dataset  # noqa: E402

from fpte.bps import BasisPointSet  # noqa: E402
from fpte.cli.main import main  # noqa: E402
from fpte.data import GraspDataset  # noqa: E402
from fpte.errors import DataError  # noqa: E402
from fpte.models import AugmentConfig, TrainingData, load_model, model_info  # noqa: E402


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("train_ds"), 8, 12, p_label=0.5)


def test_tensors_match_the_dataset(dataset: Path) -> None:
    td = TrainingData.from_dataset(dataset)
    ds = GraspDataset(dataset)
    assert len(td) == len(ds) and td.bps.shape == (8, 1, META.bps.n_points)
    for i in (0, 17, len(ds) - 1):
        b, g, y = td.batch(torch.tensor([i]))
        s = ds[i]
        assert torch.equal(b[0], s.bps) and torch.equal(g[0], s.grasp) and float(y[0]) == float(s.label)
    pos = td.positives()
    assert len(pos) == int(td.labels.sum()) and bool((pos.labels == 1).all())


def test_augmented_variants_are_perturbed_encodings_of_the_stored_cloud(dataset: Path) -> None:
    aug = AugmentConfig(variants=2, noise_std=0.001, dropout=0.25, seed=3)
    td = TrainingData.from_dataset(dataset, augment=aug)
    assert td.bps.shape == (8, 3, META.bps.n_points)
    plain = TrainingData.from_dataset(dataset)
    assert torch.equal(td.bps[:, 0], plain.bps[:, 0])
    ds = GraspDataset(dataset)
    clouds = ds.reader.scenes(["cloud"])["cloud"]
    basis = BasisPointSet.from_config(META.bps)
    clean = basis.encode_batch(list(clouds), workers=1)
    for v in (1, 2):
        d = td.bps[:, v].numpy() - clean
        assert np.abs(d).max() > 1e-4  # perturbed
        assert np.median(np.abs(d)) < 0.02  # but still the same object
        # thinning a cloud never brings a basis point closer (up to the jitter)
        assert np.quantile(d, 0.05) > -3 * aug.noise_std
    assert not torch.equal(td.bps[:, 1], td.bps[:, 2])
    again = TrainingData.from_dataset(dataset, augment=aug)
    assert torch.equal(again.bps, td.bps)  # seeded


def test_concat_appends_scenes_and_keeps_every_attempt_on_its_own_scene(
    dataset: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    other = write_dataset(tmp_path_factory.mktemp("train_ds2"), 5, 7, p_label=0.3)
    a, b = TrainingData.from_dataset(dataset), TrainingData.from_dataset(other)
    both = TrainingData.concat([a, b])
    assert both.n_scenes == 13 and len(both) == len(a) + len(b)
    for i in (0, len(a) - 1, len(a), len(both) - 1):
        part, j = (a, i) if i < len(a) else (b, i - len(a))
        got, want = both.batch(torch.tensor([i])), part.batch(torch.tensor([j]))
        assert all(torch.equal(x, y) for x, y in zip(got, want, strict=True))
    with pytest.raises(DataError, match="parts differ"):
        TrainingData.concat([a, TrainingData(b.bps[:, :, :5], b.scene_row, b.grasps, b.labels)])
    with pytest.raises(DataError, match="no parts"):
        TrainingData.concat([])


def test_bad_training_data(dataset: Path, tmp_path: Path) -> None:
    with pytest.raises(DataError):
        TrainingData.from_dataset(tmp_path / "nothing")
    td = TrainingData.from_dataset(dataset)
    with pytest.raises(DataError, match="inconsistent shapes"):
        TrainingData(td.bps, td.scene_row[:-1], td.grasps, td.labels)
    with pytest.raises(DataError, match="outside bps"):
        TrainingData(td.bps, td.scene_row + 8, td.grasps, td.labels)


@pytest.mark.parametrize("name", ["evaluator", "mdn"])
def test_cli_train_writes_a_loadable_model_and_report(dataset: Path, tmp_path: Path, name: str) -> None:
    out, rep = tmp_path / f"{name}.safetensors", tmp_path / f"{name}.json"
    argv = [
        "train",
        name,
        "--data",
        str(dataset),
        "--data",  # twice: the two parts are concatenated
        str(dataset),
        "--val",
        str(dataset),
        "--out",
        str(out),
        "--epochs",
        "2",
        "--batch-size",
        "16",
        "--width",
        "16",
        "--blocks",
        "1",
        "--no-progress",
        "--json",
        str(rep),
        "--set",
        "dropout=0.25",
    ]
    if name == "mdn":
        argv += ["--set", "components=3"]
    assert main(argv) == 0
    m = load_model(out)
    assert m.name == name and m.config.n_bps == META.bps.n_points and m.config.dropout == 0.25
    if name == "mdn":
        assert dataclasses.asdict(m.config)["components"] == 3
    report = json.loads(rep.read_text())
    assert len(report["history"]) == 2 and report["best_epoch"] in (0, 1)
    assert model_info(out)["info"]["train_scenes"] == report["train_scenes"] == 16
    if name == "evaluator":
        assert 0.0 <= report["best_val"]["ap"] <= 1.0
    else:
        qj = tmp_path / "q.json"
        assert (
            main(["models", "quality", str(out), "--data", str(dataset), "--k", "8", "--json", str(qj)]) == 0
        )
        q = json.loads(qj.read_text())
        assert q["scenes"] > 0 and 0.0 <= q["precision"] <= 1.0 and 0.0 <= q["coverage"] <= 1.0
    assert main(["train", "gan", "--data", str(dataset), "--out", str(tmp_path / "x.safetensors")]) == 2
    for bad in ("nope=1", "dropout", "blocks=two"):
        x = tmp_path / "bad.safetensors"
        assert main(["train", name, "--data", str(dataset), "--out", str(x), "--set", bad]) == 2
        assert not x.exists()


@pytest.mark.parametrize("name", ["evaluator", "cvae"])
def test_cli_train_init_warm_starts_from_a_model_file(dataset: Path, tmp_path: Path, name: str) -> None:
    """`--init` continues from a file: the input statistics are the file's (not refitted), the
    architecture is the file's, training moves the weights, and the card names the source.
    A file of another model, or an architecture flag beside it, is refused and writes nothing."""
    first, second = tmp_path / "first.safetensors", tmp_path / "second.safetensors"
    base = ["--data", str(dataset), "--val", str(dataset), "--batch-size", "16", "--no-progress"]
    arch = ["--width", "16", "--blocks", "1"]
    assert main(["train", name, *base, *arch, "--epochs", "1", "--out", str(first)]) == 0
    m0 = load_model(first)
    # a marker in the input statistics: refitting on the data would overwrite it
    mean = m0.bps_norm.mean.clone()
    m0.bps_norm.mean.add_(0.125)
    from fpte.models import save_model

    save_model(m0, first, info=model_info(first)["info"])
    assert main(["train", name, *base, "--epochs", "1", "--init", str(first), "--out", str(second)]) == 0
    m1 = load_model(second)
    assert m1.config == m0.config
    assert torch.allclose(m1.bps_norm.mean, mean + 0.125)
    moved = [
        k
        for k, v in m0.state_dict().items()
        if v.dtype.is_floating_point and not torch.equal(v, m1.state_dict()[k])
    ]
    assert any(k.endswith("weight") for k in moved)
    card = model_info(second)["info"]
    assert card["init"]["file"] == str(first) and card["init"]["epochs"] == 1
    other = "mdn" if name == "cvae" else "cvae"
    bad = tmp_path / "bad.safetensors"
    assert main(["train", other, *base, "--epochs", "1", "--init", str(first), "--out", str(bad)]) == 2
    assert main(["train", name, *base, *arch, "--epochs", "1", "--init", str(first), "--out", str(bad)]) == 2
    assert not bad.exists()

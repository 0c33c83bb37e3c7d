"""Model cards: what a model file was trained on and how it scores, kept in its header.

A card is the ``fpte_info`` JSON of a model file (see `weights.py`). Training writes the command,
the data (directory, counts and a content hash of each split) and the epochs; `test_card`
adds the metrics on a split that no training or selection step saw.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fpte._jsonsafe import finite_json
from fpte.models.calibration import reliability_bins
from fpte.models.evaluator import GraspEvaluator
from fpte.models.generator import GraspGenerator
from fpte.models.metrics import classification_report
from fpte.models.training_data import TrainingData
from fpte.models.weights import load_model, model_info, save_model


def data_fingerprint(data: TrainingData) -> dict[str, Any]:
    """Counts and a sha256 over the tensors a model sees (stored BPS, grasps, labels): two
    datasets with the same fingerprint train the same model."""
    h = hashlib.sha256()
    for t in (data.bps[:, 0], data.scene_row, data.grasps, data.labels):
        h.update(np.ascontiguousarray(t.numpy()).tobytes())
    return {
        "attempts": len(data),
        "scenes": data.n_scenes,
        "positives": int((data.labels > 0.5).sum()),
        "sha256": h.hexdigest()[:16],
    }


def update_card(path: str | os.PathLike[str], extra: dict[str, Any]) -> Path:
    """Merge ``extra`` into the card of the model file at ``path`` (rewritten atomically, its
    storage kept)."""
    info = model_info(path)
    model = load_model(path)
    half = _storage(path) == "float16-matrices"
    card = dict(info["info"]) | finite_json(extra)
    return save_model(model, path, info=card, half=half)


def _storage(path: str | os.PathLike[str]) -> str:
    from fpte.models.weights import read_header

    return read_header(path).get("fpte_storage", "float32")


@torch.no_grad()
def heldout_metrics(
    path: str | os.PathLike[str], data: TrainingData, k: int = 64, scenes: int = 200, seed: int = 0
) -> dict[str, Any]:
    """Metrics of a model file on a held-out split: the evaluator's AP / AUC / accuracy /
    Brier / ECE (and its reliability bins); a generator's validation loss on the positives and
    its sample precision and coverage against the split's successes."""
    from fpte.models.calibration import choice_calibration, expected_calibration_error
    from fpte.models.quality import sample_quality
    from fpte.models.train import evaluate

    model = load_model(path)
    loss, metrics = evaluate(model, data)
    out: dict[str, Any] = {"loss": loss, "fingerprint": data_fingerprint(data)}
    if isinstance(model, GraspEvaluator):
        probs = []
        for a in range(0, len(data), 4096):
            idx = torch.arange(a, min(a + 4096, len(data)))
            bps, g, _ = data.batch(idx)
            probs.append(model.predict(bps, g).numpy())
        p = np.concatenate(probs)
        y = data.labels.numpy() > 0.5
        out |= classification_report(p, y)
        out["ece"] = expected_calibration_error(p, y)
        out["reliability"] = reliability_bins(p, y).to_dict()
        out["temperature"] = float(model.temperature)
        out["choice"] = choice_calibration(p, y, data.scene_row.numpy()).to_dict()
    elif isinstance(model, GraspGenerator):
        q = sample_quality(model, data, k, scenes, None, 0.02, 20.0, seed)
        out |= {"precision": q.precision, "coverage": q.coverage, "k": k, "scenes": q.scenes}
    return finite_json(out)

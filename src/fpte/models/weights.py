"""Model files: safetensors with the model's name, kind and config in the header.

A file holds every parameter and buffer (input statistics included) plus string metadata.
Tensors are float32, or, in a file written with ``half=True`` (the shipped weights), the weight
matrices (tensors of two or more dimensions) are float16 and everything else float32; loading
casts them back to float32 (header ``fpte_storage``: ``float32`` or ``float16-matrices``). The
metadata: ``fpte_format`` (this module's format version), ``fpte_model`` (registry
name), ``fpte_kind``, ``fpte_config`` (JSON of the config dataclass), ``fpte_version``, ``fpte_commit`` and
free-form ``fpte_info`` (JSON: what it was trained on, its validation numbers).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save_file

from fpte.errors import ConfigError, ModelError
from fpte.models.base import GraspModel, ModelKind, model_class

FORMAT_VERSION = 1


def save_model(
    model: GraspModel,
    path: str | os.PathLike[str],
    info: dict[str, Any] | None = None,
    half: bool = False,
) -> Path:
    """Write ``model`` to ``path`` atomically (a temporary file, then a rename). ``half`` stores
    the weight matrices as float16 (half the size; outputs change by about 1e-3)."""
    from fpte._version import __version__, git_commit

    out = Path(path)
    if out.suffix != ".safetensors":
        raise ModelError(f"{out}: a model file must end in .safetensors")
    if not model.name:
        raise ModelError(f"{type(model).__name__} is not a registered model")
    meta = {
        "fpte_format": str(FORMAT_VERSION),
        "fpte_model": model.name,
        "fpte_kind": model.kind,
        "fpte_config": json.dumps(model.config.to_dict(), sort_keys=True),
        "fpte_version": __version__,
        "fpte_commit": git_commit() or "",  # empty where fpte runs from no git checkout
        "fpte_info": json.dumps(info or {}, sort_keys=True),
        "fpte_storage": "float16-matrices" if half else "float32",
    }

    def stored(v: torch.Tensor) -> torch.Tensor:
        dtype = torch.float16 if half and v.ndim >= 2 and v.is_floating_point() else torch.float32
        return v.detach().to("cpu", dtype).contiguous()

    tensors = {k: stored(v) for k, v in model.state_dict().items()}
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=out.name, suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        save_file(tensors, tmp, metadata=meta)
        os.chmod(tmp, 0o644)  # mkstemp makes it private; a model file is for everyone to read
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out


def read_header(path: str | os.PathLike[str]) -> dict[str, str]:
    """The metadata of a model file (no tensors loaded)."""
    p = Path(path)
    if not p.is_file():
        raise ModelError(f"{p}: no such model file")
    try:
        with safe_open(str(p), framework="pt") as f:
            meta = f.metadata() or {}
    except (SafetensorError, OSError, ValueError, MemoryError) as exc:
        raise ModelError(
            f"{p}: not a readable safetensors file ({' '.join(str(exc).split())[:200]})"
        ) from exc
    missing = [k for k in ("fpte_format", "fpte_model", "fpte_kind", "fpte_config") if k not in meta]
    if missing:
        raise ModelError(f"{p}: not an fpte model file (header lacks {missing})")
    if meta["fpte_format"] != str(FORMAT_VERSION):
        raise ModelError(f"{p}: model file format {meta['fpte_format']}, this fpte reads {FORMAT_VERSION}")
    return dict(meta)


def model_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """``{"model", "kind", "config", "fpte_version", "fpte_commit", "info"}`` of a model file."""
    meta = read_header(path)
    try:
        return {
            "model": meta["fpte_model"],
            "kind": meta["fpte_kind"],
            "config": json.loads(meta["fpte_config"]),
            "fpte_version": meta.get("fpte_version", ""),
            "fpte_commit": meta.get("fpte_commit", ""),  # empty in files written before 0.20
            "info": json.loads(meta.get("fpte_info", "{}")),
        }
    except (ValueError, RecursionError) as exc:  # JSONDecodeError
        raise ModelError(f"{path}: corrupt model header ({exc})") from exc


# buffers a model gained after files of it were shipped: absent from such a file, they take
# their default (the evaluator's choice temperature: 1, i.e. none)
OPTIONAL_BUFFERS = ("choice_temperature",)


def load_model(
    path: str | os.PathLike[str], kind: ModelKind | None = None, device: str | torch.device = "cpu"
) -> GraspModel:
    """Rebuild the model a file describes and load its tensors (strict: every tensor present,
    none extra, shapes equal). ``kind`` asks for a generator or an evaluator. Returned in eval mode."""
    p = Path(path)
    head = model_info(p)
    if kind is not None and head["kind"] != kind:
        raise ModelError(
            f"{p}: holds {_article(str(head['kind']))} {head['kind']} ({head['model']!r}), "
            f"where {_article(kind)} {kind} was asked for"
        )
    cls, cfg = _checked_config(p, head)
    model = _build(p, cls, cfg)
    try:
        with safe_open(str(p), framework="pt", device="cpu") as f:
            state = {k: f.get_tensor(k).to(torch.float32) for k in f.keys()}  # noqa: SIM118
    except (SafetensorError, OSError, ValueError, RuntimeError, MemoryError) as exc:
        raise ModelError(f"{p}: corrupt tensor data ({exc})") from exc
    expected = model.state_dict()
    for k in OPTIONAL_BUFFERS:  # buffers added after a file was written keep their defaults
        if k in expected and k not in state:
            state[k] = expected[k].clone()
    missing, extra = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    if missing or extra:
        raise ModelError(
            f"{p}: tensors do not match a {head['model']!r} model (missing {missing[:5]}, extra {extra[:5]})"
        )
    bad = [k for k, v in expected.items() if tuple(v.shape) != tuple(state[k].shape)]
    if bad:
        raise ModelError(f"{p}: tensor shapes differ from the config's for {bad[:5]}")
    nonfinite = [k for k, v in state.items() if not bool(torch.isfinite(v).all())]
    if nonfinite:
        raise ModelError(f"{p}: non-finite values in {nonfinite[:5]}")
    model.load_state_dict(state)
    return model.to(device).eval()


MAX_CONFIG_INT = 1 << 20  # any integer of a model config (widths, counts, steps)
MAX_PARAMETERS = 50_000_000  # numbers in one model (the shipped ones hold about 2.3 million)


def _checked_config(p: Path, head: dict[str, Any]) -> tuple[type[GraspModel], Any]:
    """The model class and its config from a file's header, every value checked for its type and
    bounds before anything is built (a config of ``width: 1e7`` must not allocate 164 GB)."""
    import dataclasses
    import math

    try:
        cls = model_class(head["model"])
    except (ConfigError, KeyError, TypeError) as exc:
        raise ModelError(f"{p}: names no known model ({exc})") from exc
    d = head["config"]
    if not isinstance(d, dict):
        raise ModelError(f"{p}: its config is {type(d).__name__}, not a JSON object")
    fields = {f.name: f for f in dataclasses.fields(cls.config_cls)}
    unknown = sorted(set(d) - set(fields))
    if unknown:
        raise ModelError(f"{p}: config has unknown fields {unknown[:5]}")
    for name, v in d.items():
        f = fields[name]
        default = f.default if f.default is not dataclasses.MISSING else None
        bad = None
        if isinstance(default, bool):
            bad = None if isinstance(v, bool) else "true or false"
        elif isinstance(default, int):
            ok = isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= MAX_CONFIG_INT
            bad = None if ok else f"an integer in 0..{MAX_CONFIG_INT:,}"
        elif isinstance(default, float):
            ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and abs(v) <= 1e6
            bad = None if ok else "a finite number of at most 1e6 in size"
        elif isinstance(default, str):
            bad = None if isinstance(v, str) else "a string"
        if bad is not None:
            raise ModelError(f"{p}: config {name} = {v!r} must be {bad}; the file is damaged or not fpte's")
    try:
        cfg = cls.config_cls.from_dict(d)
        with torch.device("meta"):  # shapes without memory: count the numbers before allocating them
            n = sum(t.numel() for t in cls(cfg).state_dict().values())
    except (ConfigError, TypeError, ValueError, RuntimeError) as exc:
        raise ModelError(f"{p}: cannot rebuild its model ({' '.join(str(exc).split())[:200]})") from exc
    if n > MAX_PARAMETERS:
        raise ModelError(f"{p}: its config asks for {n:,} numbers, more than {MAX_PARAMETERS:,}; refused")
    return cls, cfg


def _build(p: Path, cls: type[GraspModel], cfg: Any) -> GraspModel:
    try:
        return cls(cfg)
    except (ConfigError, TypeError, ValueError, RuntimeError) as exc:
        raise ModelError(f"{p}: cannot rebuild its model ({' '.join(str(exc).split())[:200]})") from exc


def _article(word: str) -> str:
    return "an" if word[:1].lower() in "aeiou" else "a"

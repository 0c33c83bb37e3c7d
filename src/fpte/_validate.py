"""Checks applied where arrays enter a public function."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from fpte.errors import NonFiniteError, ShapeError


def as_array(
    x: npt.ArrayLike,
    shape: Sequence[int | None],
    name: str,
    *,
    dtype: type = np.float64,
    finite: bool = True,
) -> np.ndarray:
    """Return ``x`` as an array of ``shape`` (``None`` = any size) or raise a clear error.

    A leading ``...`` is not supported on purpose: callers state every dimension they accept.
    """
    try:
        arr: np.ndarray = np.asarray(x, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name}: cannot convert to a {dtype.__name__} array ({exc})") from exc
    if arr.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(arr.shape, shape, strict=True)
    ):
        want_s = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ShapeError(f"{name}: expected shape {want_s}, got {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise NonFiniteError(f"{name}: {bad} of {arr.size} values are NaN or infinite")
    return arr


def check_config_numbers(cfg: object, positive: Sequence[str] = (), nonnegative: Sequence[str] = ()) -> None:
    """Raise ConfigError unless the named fields of a config are finite and > 0 / >= 0."""
    from fpte.errors import ConfigError

    cls = type(cfg).__name__
    for name in positive:
        v = getattr(cfg, name)
        if not (np.isfinite(v) and v > 0):
            raise ConfigError(f"{cls}.{name} must be finite and > 0, got {v}")
    for name in nonnegative:
        v = getattr(cfg, name)
        if not (np.isfinite(v) and v >= 0):
            raise ConfigError(f"{cls}.{name} must be finite and >= 0, got {v}")


def config_overrides(config_cls: type, items: Sequence[str], option: str = "--set") -> dict[str, Any]:
    """``["dropout=0.1", ...]`` (a command line's ``option KEY=VALUE`` items) -> typed overrides
    of a config dataclass's fields; ConfigError for an unknown key, a field that is not a
    number, flag or string, or a value of the wrong type."""
    from fpte.errors import ConfigError

    fields = {f.name: f for f in dataclasses.fields(config_cls)}
    scalar = {k: f for k, f in fields.items() if type(f.default) in (bool, int, float, str)}
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or key not in scalar:
            known = ", ".join(sorted(scalar))
            raise ConfigError(f"{option} {item!r}: expected KEY=VALUE with KEY one of {known}")
        kind: type = type(scalar[key].default)
        try:
            if kind is bool:
                if text.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                out[key] = text.lower() in ("true", "1")
            else:
                out[key] = kind(text)
        except ValueError:
            raise ConfigError(f"{option} {item!r}: {key} takes a {kind.__name__}") from None
    return out

"""JSON without NaN or infinity (not JSON): non-finite floats become null."""

from __future__ import annotations

import math
from typing import Any


def finite_json(x: Any) -> Any:
    """A copy of nested dicts / lists / tuples with every non-finite float replaced by None."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: finite_json(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [finite_json(v) for v in x]
    return x

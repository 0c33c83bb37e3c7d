"""Small helpers shared by the CLI commands."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from fpte.errors import DataError


def _default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o)}")


def write_json(path: str | Path | None, payload: Any) -> None:
    if path is None:
        return
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(payload, indent=2, default=_default) + "\n")
    except OSError as exc:
        raise DataError(f"cannot write JSON to {p}: {exc}") from exc


def add_mesh_pose_argument(p: argparse.ArgumentParser, default: str | None = "auto") -> None:
    """``--mesh-pose``: how a user's mesh stands on the table (`load_mesh_object`'s rest_pose)."""
    from fpte.scene.objects.rest_pose import REST_POSES

    p.add_argument(
        "--mesh-pose",
        default=default,
        choices=REST_POSES,
        help="how a mesh stands on the table: auto (as given when it stands, else on its most "
        "stable face), as_given or stable" + ("" if default else " (default: the job's, else auto)"),
    )

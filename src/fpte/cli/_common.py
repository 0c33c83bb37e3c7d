"""Small helpers shared by the CLI commands."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import tempfile
from collections.abc import Callable, Mapping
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
    """Write ``payload`` atomically: a temporary file beside ``path``, then a rename, so that a
    reader sees the old file or the whole new one, never a part."""
    if path is None:
        return
    p = Path(path)
    if p.is_dir():
        raise DataError(f"cannot write JSON to {p}: it is a directory; name a file")
    text = json.dumps(payload, indent=2, default=_default) + "\n"
    tmp: str | None = None
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, p)
    except OSError as exc:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        raise DataError(f"cannot write JSON to {p}: {exc}") from exc


def check_outputs_spare_inputs(
    outputs: Mapping[str, str | Path | None], inputs: Mapping[str, str | Path | None]
) -> None:
    """`ConfigError` when an output path names an input (resolved paths, and the same file
    through a link) or a directory: writing it would destroy what is read."""
    from fpte.errors import ConfigError

    for oname, out in outputs.items():
        if out is None:
            continue
        o = Path(out)
        if o.is_dir():
            raise ConfigError(f"{oname} {str(o)!r} is a directory; name a file")
        for iname, inp in inputs.items():
            if inp is None:
                continue
            i = Path(inp)
            same = o.resolve() == i.resolve()
            if not same and o.exists() and i.exists():
                with contextlib.suppress(OSError):
                    same = os.path.samefile(o, i)
            if same:
                raise ConfigError(
                    f"{oname} {str(o)!r} is the {iname} file; writing it would destroy the input"
                )


# -- bounded numbers on the command line: one rule for every command ---------------------------

MAX_SEED = 2**32 - 1  # seeds are integers 0..2^32-1 in every command (numpy's legacy range)
MAX_K = 1024  # grasp targets per decision
MAX_SCENES = 1_000_000  # scenes in one run or job


def bounded_int(lo: int, hi: int, what: str) -> Callable[[str], int]:
    """An argparse ``type``: an integer in [lo, hi], else a one-line error naming the bounds."""

    def parse(text: str) -> int:
        try:
            v = int(text.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be an integer, got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{what} must be in {lo}..{hi:,}, got {v:,}")
        return v

    parse.__name__ = what  # argparse names the type in its messages
    return parse


seed_int = bounded_int(0, MAX_SEED, "a seed")
k_int = bounded_int(1, MAX_K, "K (grasp targets)")
scenes_int = bounded_int(1, MAX_SCENES, "a scene count")


def int_list(text: str) -> list[int]:
    """An argparse ``type``: comma-separated integers >= 0 (scene ids)."""
    try:
        out = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not out or min(out) < 0:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers >= 0, got {text!r}")
    return out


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

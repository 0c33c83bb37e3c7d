"""The `fpte` command: one thin sub-command per verb; the logic lives in the library."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from fpte.errors import FpteError


def build_parser() -> argparse.ArgumentParser:
    from fpte.cli import bench, demo, scene

    p = argparse.ArgumentParser(prog="fpte", description="First Plan, Then Evaluate — grasping in MuJoCo")
    sub = p.add_subparsers(dest="command", required=True)
    demo.add_parser(sub)
    scene.add_parser(sub)
    bench.add_parser(sub)
    from fpte.cli import eval as eval_cmd
    from fpte.cli import experiment, grasp, train

    train.add_parser(sub)
    experiment.add_parser(sub)
    eval_cmd.add_parser(sub)
    grasp.add_parser(sub)
    try:
        from fpte.cli import data  # noqa: F401

        data.add_parser(sub)
    except ImportError:
        pass
    from fpte.cli import view, warmup

    view.add_parser(sub)
    warmup.add_parser(sub)
    return p


def _one_line(message: Warning | str, category: type[Warning], *_: object, **__: object) -> str:
    """A warning as one line, without the library's source line under it."""
    return f"fpte: warning: {message}\n"


def main(argv: Sequence[str] | None = None) -> int:
    import warnings

    warnings.formatwarning = _one_line  # type: ignore[assignment]
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # the command line, for model cards
    try:
        return int(args.func(args) or 0)
    except FpteError as exc:
        print(f"fpte {args.command}: error: {exc}", file=sys.stderr)
        return int(getattr(exc, "exit_code", 2))  # the safety gate's checks have their own


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
